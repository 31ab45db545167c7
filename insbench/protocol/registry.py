"""The method registry: methods are found by name through the entry-point group
``insbench.methods`` of installed packages, or registered for this process only::

    [project.entry-points."insbench.methods"]
    my-method = "my_package.module:MyMethod"
"""

import inspect
from functools import cache
from importlib.metadata import entry_points

from ..validation import InputError, require_name

ENTRY_POINT_GROUP = "insbench.methods"
# A cross-trained method's training draw d > 0 runs under the name "<method>@<d>"
# (insbench.harness.config: a suite's training_draws); draw 0 is the method's own name.
DRAW_MARK = "@"

_registered = {}


def register_method(name, factory):
    """Register a method factory under name for this process only (notebooks, tests with
    ``jobs=1``); it runs in this process, not in a method process of its own
    (insbench.protocol.sandbox). Worker processes and Dask workers do not see it: for
    parallel suites, register the method through the ``insbench.methods`` entry point of an
    installed package."""
    require_name("method", name)
    if name in _installed():
        raise InputError(
            f"method = {name!r}: already registered by {_origin(name)}; "
            "register yours under another name"
        )
    _registered[name] = factory


@cache
def _installed():
    """{name: [entry points]} of the installed methods. Read once per process: scanning every
    distribution's metadata costs ~20 ms, and a suite looks methods up thousands of times."""
    out = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.value not in (e.value for e in out.get(ep.name, [])):
            out.setdefault(ep.name, []).append(ep)
    return out


def _origin(name):
    """'package (module:object)' of each entry point registered under name."""
    return " and ".join(
        f"{ep.dist.name if ep.dist else 'an unknown package'} ({ep.value})"
        for ep in _installed()[name]
    )


def split_draw(name):
    """(method, draw) of a run's method name: 'convnet-deep-ekf@2' -> ('convnet-deep-ekf', 2),
    a method's own name -> (name, 0)."""
    method, mark, draw = name.partition(DRAW_MARK)
    return (method, int(draw)) if mark and draw.isdigit() else (name, 0)


def drawn_name(method, draw):
    """The name a method's training draw runs under (the inverse of split_draw)."""
    return f"{method}{DRAW_MARK}{int(draw)}" if draw else method


def method_module(name):
    """The module a method's code comes from ('my_package.module'), without importing it."""
    name = split_draw(name)[0]
    if name in _registered:
        return getattr(_registered[name], "__module__", None)
    return _installed()[name][0].module if name in _installed() else None


@cache
def _load(name):
    eps = _installed()[name]
    if len(eps) > 1:
        raise InputError(
            f"method = {name!r}: registered by two packages, {_origin(name)}; "
            "one would silently replace the other: uninstall one, or register "
            "the plugin's method under another name"
        )
    require_name("method", name)
    return eps[0].load()


def is_local(name):
    """Whether name is registered for this process only (``register_method``)."""
    return split_draw(name)[0] in _registered


def available_methods():
    """Names of every registered method, sorted."""
    return sorted(set(_installed()) | set(_registered))


def method_class(name):
    """The factory registered under name (a training draw's: its method's)."""
    name = split_draw(name)[0]
    if name in _registered:
        return _registered[name]
    if name in _installed():
        return _load(name)
    registered = ", ".join(available_methods())
    raise InputError(f"method = {name!r}: not registered; registered methods are {registered}")


def make_method(name, random_state=0, n_threads=1, **params):
    """Instantiate a registered method; random_state and n_threads go to factories that take
    them (learned methods), params are the method's own."""
    factory = method_class(name)
    accepted = inspect.signature(factory).parameters
    extra = {}
    if "random_state" in accepted:
        extra["random_state"] = random_state
    if "n_threads" in accepted:
        extra["n_threads"] = n_threads
    unknown = set(params) - set(accepted)
    if unknown:
        raise InputError(
            f"method {name!r}: unknown parameter(s) {sorted(unknown)}; "
            f"it takes {sorted(p for p in accepted if p not in ('random_state', 'n_threads'))}"
        )
    return factory(**params, **extra)

"""Checks a method against the Method API, as scikit-learn's ``check_estimator`` does for
estimators: for plugin authors, and run by the test suite on every shipped method.

    import insbench as ib
    from insbench.testing import check_method
    ib.register_method("my-method", MyMethod)  # or installed through the entry point
    check_method("my-method", window=16)        # raises MethodCheckError on the first defect

What is checked, in the order a defect would bite a suite:

- the parameters: every ``__init__`` parameter is a keyword with a default, stored under its
  own name, JSON-ready (results are keyed on it), and ``type(m)(**m.get_config())`` rebuilds
  the same configuration;
- the declarations: ``role`` one of the report's roles, ``protocols`` known ones,
  ``family`` / ``regressor`` strings or None;
- on a tiny run of each protocol the method has a reading for: a learned method refuses to
  predict before ``fit`` (NotFittedError); ``fit`` returns self; ``predict`` returns an
  Estimate of finite (M, 3) positions at the test epochs, with an (M, 3, 3) covariance if any,
  that travels as data (insbench.protocol.reply: an info with string keys, under its cap),
  and a model state that does too (dicts with string keys, numbers, strings, tensors);
- the same random_state gives the same estimate (same seed, same result);
- a pickled copy of the fitted method predicts the same (each method runs in a process of
  its own and gets pickled copies);
- a kept model (``model_state`` / ``load_model_state``) restores the same predictions;
- outage protocol: causality on every outage (the estimate inside outage k, computed from the
  episode as it stood at that outage's end, equals the one from the whole episode).

The tiny runs are short and seeded: a method that needs long training data may be checked
with smaller parameters (``max_epochs=1``, a shorter ``window``), passed as keywords.
"""

import inspect
import json
import pickle
from dataclasses import replace

import numpy as np

from .protocol.api import ROLES, Estimate, Method, NotApplicable, NotFittedError
from .protocol.evaluate import CAUSAL_TOLERANCE_M
from .protocol.outage import causal_view
from .protocol.protocols import PROTOCOLS
from .protocol.registry import make_method, method_class
from .protocol.reply import ReplyRefused, as_tensors, decode, encode, jsonable
from .protocol.scenario import Scenario, build_run

# Runs just long enough for each protocol's checks: a paper run of 200 s; aided runs of a road
# vehicle and an aircraft with a 60 s convergence, short outages and two short cross-training
# runs (a method whose model does not hold for one vehicle raises NotApplicable there).
_TINY_OUTAGE = Scenario(
    protocol="outage",
    family="land",
    grade="industrial",
    duration_s=400.0,
    convergence_s=60.0,
    outage_s=(10.0, 30.0),
    aided_gap_s=30.0,
    outage_jitter_s=5.0,
    n_train_runs=2,
)
TINY = {
    "paper": (Scenario(duration_s=200.0),),
    "outage": (_TINY_OUTAGE, replace(_TINY_OUTAGE, family="air", grade="tactical")),
}


class MethodCheckError(AssertionError):
    """A method breaks the Method API; the message names the method and the rule."""


def _require(ok, name, rule):
    if not ok:
        raise MethodCheckError(f"{name}: {rule}")


def check_method(name, scenarios=None, seed=0, **params):
    """Check the registered method ``name`` with constructor parameters ``params``.

    Parameters
    ----------
    name : str
        A registered method (entry point or ``register_method``).
    scenarios : dict, optional
        {protocol: (Scenario, ...)} to run it on instead of the tiny runs (TINY); protocols the
        method has no reading for are left out either way.
    seed : int
        The runs' seed and the method's random_state.
    **params
        The method's own constructor parameters.

    Raises
    ------
    MethodCheckError
        On the first rule the method breaks.
    """
    cls = method_class(name)
    _check_parameters(name, cls, make_method(name, random_state=seed, **params))
    _check_declarations(name, cls)
    for protocol in cls.protocols:
        ran = False
        for scenario in (scenarios or TINY)[protocol]:
            try:
                _check_on(name, cls, build_run(scenario, seed), seed, params)
            except NotApplicable:
                continue
            ran = True
        _require(ran, name, f"raised NotApplicable on every {protocol} run it was checked on")


def _check_on(name, cls, run, seed, params):
    """The checks of one run."""
    train, test = run.episodes(reference=cls.reference, training=cls.learns)
    method = make_method(name, random_state=seed, **params)
    if cls.learns:
        try:
            method.predict(test)
        except NotFittedError:
            pass
        else:
            raise MethodCheckError(f"{name}: predict before fit must raise NotFittedError")
    _require(method.fit(train) is method, name, "fit must return self")
    estimate = method.predict(test)
    _check_estimate(name, estimate, len(test.t))
    _check_reply(name, estimate, None)
    again = make_method(name, random_state=seed, **params).fit(train).predict(test)
    _same(name, estimate, again, "the same random_state must give the same estimate")
    copy = pickle.loads(pickle.dumps(method))
    _same(name, estimate, copy.predict(test), "a pickled copy must predict the same")
    if hasattr(method, "model_state"):
        kept = make_method(name, random_state=seed, **params)
        kept.load_model_state(as_tensors(_check_reply(name, estimate, method.model_state())))
        _same(name, estimate, kept.predict(test), "a loaded model_state must predict the same")
    if test.outages is not None and not cls.reference:
        _check_causal(name, method, run, test, estimate)


def _check_parameters(name, cls, method):
    # A method without an __init__ of its own takes no parameters (object's takes *args).
    own = cls.__init__ is not object.__init__
    for p in inspect.signature(cls.__init__).parameters.values() if own else ():
        if p.name == "self":
            continue
        _require(
            p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.default is not p.empty,
            name,
            f"__init__ parameter {p.name!r} must be a keyword with a default",
        )
        _require(hasattr(method, p.name), name, f"parameter {p.name!r} must be stored as such")
    config = method.get_config()
    try:
        json.dumps(config, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise MethodCheckError(f"{name}: get_config() must be JSON-ready ({exc})") from None
    rebuilt = type(method)(**config).get_config()
    _require(rebuilt == config, name, f"type(m)(**m.get_config()) gives {rebuilt}, not {config}")


def _check_declarations(name, cls):
    _require(issubclass(cls, Method), name, "must subclass insbench.Method")
    _require(cls.role in ROLES, name, f"role = {cls.role!r}: must be one of {ROLES}")
    unknown = set(cls.protocols) - set(PROTOCOLS)
    _require(not unknown, name, f"protocols name unknown ones {sorted(unknown)}")
    for attribute in ("family", "regressor"):
        value = getattr(cls, attribute)
        _require(value is None or isinstance(value, str), name, f"{attribute} = {value!r}")


def _check_estimate(name, estimate, n):
    _require(isinstance(estimate, Estimate), name, "predict must return an insbench.Estimate")
    enu = np.asarray(estimate.enu)
    _require(enu.shape == (n, 3), name, f"Estimate.enu has shape {enu.shape}, not ({n}, 3)")
    _require(np.isfinite(enu).all(), name, "Estimate.enu must be finite")
    if estimate.cov is not None:
        shape = np.shape(estimate.cov)
        _require(shape == (n, 3, 3), name, f"Estimate.cov has shape {shape}, not ({n}, 3, 3)")


def _check_reply(name, estimate, model):
    """The estimate, info and trained model state travel as the method process sends them:
    as data; returns the model state as the harness receives it."""
    answer = {"enu": estimate.enu, "cov": estimate.cov, "again": None, "timing": {}, "n_params": 0}
    try:
        answer |= {"info": jsonable(estimate.info or {}), "model": model}
        return decode(encode("ok", answer))[1]["model"]
    except ReplyRefused as exc:
        raise MethodCheckError(f"{name}: {exc}") from None


def _same(name, a, b, rule):
    _require(np.array_equal(np.asarray(a.enu), np.asarray(b.enu)), name, rule)


def _check_causal(name, method, run, test, estimate):
    for k in range(len(test.outages)):
        view = causal_view(run, test, k)
        inside = np.asarray(estimate.enu)[test.outage_index == k]
        again = np.asarray(method.predict(view).enu)
        change = float(np.max(np.abs(again - inside))) if len(inside) else 0.0
        _require(
            change <= CAUSAL_TOLERANCE_M,
            name,
            f"not causal: its estimate inside outage {k} changes by {change:.3g} m when the "
            "episode ends at that outage (it read fixes or IMU samples from after the epoch)",
        )

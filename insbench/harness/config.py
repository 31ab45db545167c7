"""Suite files: TOML schema, validation and expansion into runs.

A suite::

    [suite]
    name = "paper"
    seeds = 10                  # N (seeds 0..N-1) or an explicit list
    salt = "..."                # optional: hides the seed tree from methods (--salt)
    training_draws = 3          # optional: each cross-trained learned row trains this many
                                # times per scenario, on independent training sets
    [defaults]                  # any Scenario field, for every scenario
    duration_s = 3000
    [[scenario]]                # lists expand as a cartesian product
    family = "paper"
    split = ["temporal", "interleaved"]
    unmodelled = [[], "all"]    # a list field: a list of lists expands ("all": every term)
    methods = ["raw-ins", "ekf"]
    seeds = 5                   # optional: the first 5 of the suite's seeds only (a costly
                                # grid that separates its methods with fewer runs)
    [methods.convnet-deep]      # constructor parameters of a method
    max_epochs = 60
    [comparisons]               # optional, stated before the run: what the answer reads
    primary = ["convnet-deep-hybrid"]   # rows held against their cell's bar, each on its own
    bars = ["ekf", "ekf-nhc"]   # the bar: the strongest of these in the cell (default:
                                # insbench.outputs.declared.CLASSICAL_BARS)
    draws = "primary"           # which rows train training_draws times: "primary" or "all"
    order = "longest-first"     # the family's procedure: "none" (Holm over a scenario
                                # group's comparisons, the default), "longest-first" (a
                                # fixed sequence per primary row, longest outage first) or
                                # "longest-first-per-row" (the same, each row a family of
                                # its own; insbench.outputs.declared.ORDERS)
    power_effect_pct = 30       # the reduction, %, each comparison's power is stated for
    baseline = "ekf"            # the reference rows (defaults as shown): the filter every row
    constrained = "ekf-nhc"     # is paired with, the motion-constrained filter, the pure INS
    pure_ins = "raw-ins"        # and the inertial floor (a reference row); each a method the
    floor = "oracle"            # suite runs

Every error is one ConfigError naming the key, the value and what is allowed.
"""

import itertools
import sys
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import get_args

from .. import __version__
from ..learned.precision import check_precision
from ..outputs.declared import ORDERS, REFERENCE_PARTS, Comparisons
from ..protocol.api import LEARNED_ROLES, Method
from ..protocol.facts import instance_facts, method_facts
from ..protocol.registry import drawn_name, require_method, split_draw
from ..protocol.scenario import Scenario
from ..sim.seeding import MAX_SEED, salt_fingerprint
from ..store.layout import digest, scenario_id
from ..validation import InputError, not_one_of, require_name

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


class ConfigError(InputError):
    """A suite file or override is invalid."""


# How a suite file spells each Scenario field: "strings" and "numbers" are lists that a list of
# lists expands.
_LISTS = {
    "terms": "strings",
    "outage_s": "numbers",
    "unmodelled": "strings",
    "data": "strings",
    "train_data": "strings",
    "ideal": "strings",
}
# Fields naming log folders: a relative path is read from the suite file's folder.
_PATHS = ("data", "train_data")
# A value a list field takes in place of a list (the Scenario expands it): "all" the terms,
# true or false every realism term.
_SHORTHANDS = {"unmodelled": ("all",), "ideal": (True, False)}
_SCENARIO_TYPES = {
    f.name: _LISTS.get(
        f.name, str if str in (f.type, *get_args(f.type)) else int if f.type is int else float
    )
    for f in fields(Scenario)
}
_SUITE_KEYS = {
    "name": str,
    "seeds": (int, list),
    "description": str,
    "salt": str,
    "method_timeout_s": float,
    "training_draws": int,
}
_COMPARISON_KEYS = {"primary", "bars", "draws", "order", "power_effect_pct", *REFERENCE_PARTS}
# The role a reference row of [comparisons] must have (insbench.outputs.declared).
_REFERENCE_ROLES = {
    "baseline": "classical",
    "constrained": "classical",
    "pure_ins": "classical",
    "floor": "reference",
}
DRAWN = ("primary", "all")  # [comparisons].draws
MAX_TRAINING_DRAWS = 20
# Bounds that keep a suite expandable: the grid of runs is built in memory before any runs.
MAX_SEEDS = 100_000
# Constructor parameters the runner sets per run (seed stream, worker threads), not the suite.
RUNNER_PARAMS = {"random_state", "n_threads"}


@dataclass(frozen=True)
class RunSpec:
    """One unit of work: a scenario and a seed, with the methods to run on it."""

    scenario: Scenario
    seed: int
    methods: tuple
    params: dict  # {method: {param: value}}
    salt: str | None = None  # the suite's salt, mixed into the seed tree (never stored)

    @property
    def scenario_id(self):
        return scenario_id(self.scenario)


def pinned_name(method):
    """The constructor parameter a method pins per machine (insbench.protocol.api.Method.pinned:
    its training precision, resolved once per suite); a factory that is no Method subclass
    (a registered function or partial) pins the API's default."""
    try:
        return method_facts(method).pinned
    except Exception:  # an unloadable plugin fails in its run, not in its plan or its record
        return Method.pinned


def pinned_value(method, params):
    """The value of a method's pinned setting in constructor parameters ``params``, None where
    they have none."""
    return params.get(pinned_name(method))


@dataclass(frozen=True)
class Suite:
    name: str
    description: str
    seeds: tuple
    scenarios: tuple  # of (Scenario, methods tuple)
    params: dict  # {method: its effective constructor parameters}
    source: str  # the file it came from
    salt: str | None = None
    seed_counts: tuple = ()  # per scenario: how many of the suite's seeds it runs (None: all)
    precisions: dict = field(default_factory=dict)  # {method: the precision it trains in here}
    method_timeout_s: float | None = None  # wall s any method may take on a run (None: estimated)
    training_draws: int = 1
    comparisons: Comparisons = field(default_factory=Comparisons)

    def seeds_of(self, index):
        """The seeds scenario number index runs: the first seed_counts[index] of the suite's;
        of a scenario on recorded logs, the logs' indices (seed k is log k)."""
        count = self.seed_counts[index] if self.seed_counts else None
        scenario = self.scenarios[index][0]
        if scenario.data:
            return tuple(range(len(scenario.data)))[:count]
        return self.seeds[:count]

    def run_params(self, method):
        """The constructor parameters a run gives a method (or one of its training draws): its
        config with the training precision resolved on this machine, so every worker trains in
        the precision the results are keyed on."""
        method = split_draw(method)[0]
        params = self.params.get(method, {})
        if method in self.precisions:
            params = {**params, pinned_name(method): self.precisions[method]}
        return params

    def _drawn(self, scenario, methods):
        """The learned and ablation rows of a scenario that train training_draws times (a
        tuned classical filter, a bar, trains once)."""
        drawn = self.comparisons.drawn
        return [
            m
            for m in methods
            if drawn(m)
            and (facts := method_facts(m)).keeps_model(scenario)
            and facts.role in LEARNED_ROLES
        ]

    def run_methods(self, scenario, methods):
        """The names a scenario's runs evaluate: its methods, then each drawn cross-trained
        row's draws 1..training_draws-1 ('convnet-deep-hybrid@1', ...), draw by draw, so a job
        builds each draw's training set once."""
        if self.training_draws == 1:
            return tuple(methods)
        drawn = self._drawn(scenario, methods)
        extra = [drawn_name(m, d) for d in range(1, self.training_draws) for m in drawn]
        return (*methods, *extra)

    def draws_line(self):
        """How the suite splits its training draws, for the dry run and the manifest."""
        drawn = sorted({m for sc, ms in self.scenarios for m in self._drawn(sc, ms)})
        if self.training_draws == 1 or not drawn:
            return "training draws: 1 per cross-trained row (no training variance measured)"
        which = (
            "every cross-trained learned row"
            if self.comparisons.draws == "all"
            else "the primary rows"
        )
        rest = "" if self.comparisons.draws == "all" else "; 1 of the other cross-trained rows"
        logs = any(sc.data for sc, _ in self.scenarios)
        sets = (
            "independent training sets and initialisations (on recorded logs: the same "
            "training logs, other initialisations)"
            if logs
            else "independent training sets and initialisations"
        )
        return (
            f"training draws: {self.training_draws} trainings per scenario of {which} "
            f"({', '.join(drawn)}){rest}, on {sets}"
        )

    def expand(self):
        """RunSpecs, one per scenario x seed."""
        out = []
        for i, (sc, methods) in enumerate(self.scenarios):
            names = self.run_methods(sc, methods)
            params = {m: self.run_params(m) for m in names}
            out += [RunSpec(sc, seed, names, params, self.salt) for seed in self.seeds_of(i)]
        return out

    def grid_hash(self):
        """Hash of what the runs compute apart from their seeds (scenarios, their methods and
        configs, the salt's fingerprint, the package version): the results folder's id, so a
        rerun with more seeds reuses the finished ones and a changed grid gets a folder of its
        own. The code is not in it: a rerun after a code change finds its stale results there
        and recomputes them (each result is keyed on the code, insbench.store.layout). Nor is
        the training precision: a machine that resolves it differently recomputes the results
        it keys, in the same folder."""
        grid = [[sc.to_dict(), sorted(ms)] for sc, ms in self.scenarios]
        params = {
            m: {k: v for k, v in p.items() if k != pinned_name(m)} for m, p in self.params.items()
        }
        return digest([grid, params, salt_fingerprint(self.salt), __version__], 10)

    def to_dict(self):
        return {
            "name": self.name,
            "description": self.description,
            "seeds": list(self.seeds),
            "scenarios": [
                {**sc.to_dict(), "methods": list(methods), "seeds": len(self.seeds_of(i))}
                for i, (sc, methods) in enumerate(self.scenarios)
            ],
            "params": self.params,
            "precisions": self.precisions,
            "source": self.source,
            "salted": self.salt is not None,
            "salt_fingerprint": salt_fingerprint(self.salt),
            "method_timeout_s": self.method_timeout_s,
            "training_draws": self.training_draws,
            "comparisons": self.comparisons.to_dict(),
        }


# The longest time limit a method may be given: a week, far beyond any run's, and within what
# the operating system's waits take (a wait of 1e9 s overflows them).
MAX_METHOD_TIMEOUT_S = 7 * 86400.0


def method_timeout(key, value):
    """The wall seconds a method may take, checked: a number in (0, MAX_METHOD_TIMEOUT_S] (a
    week)."""
    if not (_is_number(value) and 0 < value <= MAX_METHOD_TIMEOUT_S):
        _fail(key, value, f"must be a finite number > 0 and at most {MAX_METHOD_TIMEOUT_S:.0f} s")
    return float(value)


def _fail(key, value, allowed):
    raise ConfigError(f"{key} = {value!r}: {allowed}")


def _registered(key, name):
    """Return name if a method is registered under it, else a ConfigError naming ``key``."""
    try:
        return require_method(key, name)
    except InputError as exc:
        raise ConfigError(str(exc)) from None


def _is_number(value):
    return not isinstance(value, bool) and isinstance(value, (int, float))


def _check_type(key, value, kind):
    if kind is float:
        if not _is_number(value):
            _fail(key, value, "must be a number")
        return float(value)
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(key, value, "must be a whole number")
        return value
    if kind == "strings":
        if not (isinstance(value, list) and all(isinstance(v, str) for v in value)):
            _fail(key, value, "must be a list of strings")
        return tuple(value)
    if kind == "numbers":
        if not (isinstance(value, list) and all(_is_number(v) for v in value)):
            _fail(key, value, "must be a list of numbers")
        return tuple(float(v) for v in value)
    if not isinstance(value, kind):
        _fail(key, value, f"must be a {kind.__name__}")
    return value


def _short(value, shorthands):
    """Whether a suite value is one of its field's shorthands ('all', true, false)."""
    return isinstance(value, str | bool) and value in shorthands


def _check_keys(where, table, allowed):
    if not isinstance(table, dict):
        _fail(where, table, "must be a table")
    for key in table:
        if key not in allowed:
            _fail(
                f"{where}.{key}" if where else key,
                table[key],
                f"unknown key; {not_one_of(key, sorted(allowed), 'allowed keys are')}",
            )


def _located(where, key, value, base):
    """A path-valued field with its relative paths read from the folder ``base`` (``~`` is
    the user's home)."""
    if key in _PATHS and isinstance(value, list | tuple):
        if not value:
            _fail(f"{where}.{key}", [], "must name at least one log folder")
        return [str(base / Path(v).expanduser()) if isinstance(v, str) else v for v in value]
    if key == "family" and isinstance(value, str) and value.startswith("log:"):
        folder = value.removeprefix("log:")
        return f"log:{base / Path(folder).expanduser()}" if folder else value
    return value


def _scenario_grid(where, table, base=Path("."), methods_flag=None):
    """Expand one [[scenario]] table (defaults merged) into Scenarios, its methods and its
    seed count (None: the suite's); relative log paths are read from ``base``. With
    ``methods_flag`` (the command-line flag whose names replaced the table's methods), an
    error in the methods names the flag, and the scenario it met."""
    _check_keys(where, table, set(_SCENARIO_TYPES) | {"methods", "seeds"})
    n_seeds = table.pop("seeds", None)
    if n_seeds is not None and (
        isinstance(n_seeds, bool) or not isinstance(n_seeds, int) or not 1 <= n_seeds <= MAX_SEEDS
    ):
        _fail(
            f"{where}.seeds",
            n_seeds,
            f"must be a whole number in [1, {MAX_SEEDS}]: the first N of the suite's seeds",
        )
    named, at = (methods_flag, f" ({where})") if methods_flag else (f"{where}.methods", "")
    if "methods" not in table:
        _fail(f"{where}.methods", None, "required: a list of method names")
    methods = table["methods"]
    if not (isinstance(methods, list) and methods and all(isinstance(m, str) for m in methods)):
        _fail(f"{where}.methods", methods, "must be a non-empty list of method names")
    for m in methods:
        _registered(named, m)
    if len(set(methods)) != len(methods):
        _fail(named, methods, "lists a method twice")
    axes = {}
    for key, value in table.items():
        if key == "methods":
            continue
        kind, shorthands = _SCENARIO_TYPES[key], _SHORTHANDS.get(key, ())
        # a list expands, except for a list-valued field (a list of lists, or of shorthands,
        # expands)
        listed = isinstance(value, list)
        first = value[0] if listed and value else None
        nested = isinstance(first, list) or _short(first, shorthands)
        expands = listed and (kind not in _LISTS.values() or nested)
        values = value if expands else [value]
        if not values:
            _fail(f"{where}.{key}", value, "an empty list expands to no scenario")
        axes[key] = [
            v
            if _short(v, shorthands)
            else _located(where, key, _check_type(f"{where}.{key}", v, kind), base)
            for v in values
        ]
    out = []
    for combo in itertools.product(*axes.values()):
        kwargs = dict(zip(axes, combo, strict=True))
        try:
            scenario = Scenario(**kwargs)
        except InputError as exc:
            raise ConfigError(f"{where}: {exc}") from None
        for m in methods:
            facts = method_facts(m)
            offered = facts.protocols
            if scenario.protocol not in offered:
                _fail(
                    named,
                    m,
                    f"has no reading in protocol "
                    f"{scenario.protocol!r}{at}; it runs in {', '.join(offered)}",
                )
            cross = scenario.cross_trained
            on_logs = scenario.data or scenario.family.startswith("log:")
            if cross and on_logs and not scenario.train_data and facts.learns:
                _fail(
                    named,
                    m,
                    f"learns, and the scenario{at} is on recorded logs "
                    "with no train_data: name the logs it may train on (never the scored "
                    "ones), or use train = 'within' (leaky, flagged)",
                )
        out.append((scenario, tuple(methods), n_seeds))
    return out


def parse_suite(data, source="<dict>", precision=None, methods_flag=None):
    """Validate a parsed suite table and build the Suite; ``precision`` (--precision) replaces
    the training precision of every method that has one; ``methods_flag``: the flag that
    replaced every scenario's methods, which their errors name."""
    _check_keys("", data, {"suite", "defaults", "scenario", "methods", "comparisons"})
    head = data.get("suite", {})
    _check_keys("suite", head, set(_SUITE_KEYS))
    if "name" not in head:
        _fail("suite.name", None, "required: the suite's name")
    name = _check_type("suite.name", head["name"], str)
    try:
        require_name("suite.name", name)
    except InputError as exc:
        raise ConfigError(str(exc)) from None
    timeout = head.get("method_timeout_s")
    if timeout is not None:
        timeout = _check_type("suite.method_timeout_s", timeout, float)
        timeout = method_timeout("suite.method_timeout_s", timeout)
    seeds = head.get("seeds", 1)
    allowed = (
        f"must be a whole number in [1, {MAX_SEEDS}] or a list of at most {MAX_SEEDS} "
        f"distinct seeds in [0, {MAX_SEED}]"
    )
    if isinstance(seeds, bool) or not isinstance(seeds, (int, list)):
        _fail("suite.seeds", seeds, allowed)
    if isinstance(seeds, int):
        if not 1 <= seeds <= MAX_SEEDS:
            _fail("suite.seeds", seeds, allowed)
        seeds = list(range(seeds))
    if (
        not seeds
        or len(seeds) > MAX_SEEDS
        or len(set(seeds)) != len(seeds)
        or not all(
            isinstance(s, int) and not isinstance(s, bool) and 0 <= s <= MAX_SEED for s in seeds
        )
    ):
        _fail("suite.seeds", seeds, allowed)
    draws = head.get("training_draws", 1)
    if (
        isinstance(draws, bool)
        or not isinstance(draws, int)
        or not 1 <= draws <= MAX_TRAINING_DRAWS
    ):
        _fail(
            "suite.training_draws",
            draws,
            f"must be a whole number in [1, "
            f"{MAX_TRAINING_DRAWS}]: how many times each cross-trained row trains",
        )
    description = _check_type("suite.description", head.get("description", ""), str)
    salt = head.get("salt")
    if salt is not None and not (isinstance(salt, str) and salt):
        _fail("suite.salt", salt, "must be a non-empty string")
    defaults = data.get("defaults", {})
    _check_keys("defaults", defaults, set(_SCENARIO_TYPES) | {"methods", "seeds"})
    tables = data.get("scenario")
    if not isinstance(tables, list) or not tables:
        _fail("scenario", tables, "required: at least one [[scenario]] table")
    scenarios, source_of = [], {}
    for i, table in enumerate(tables):
        if not isinstance(table, dict):
            _fail(f"scenario[{i}]", table, "must be a table")
        base = Path(source).parent if source != "<dict>" else Path.cwd()
        grid = _scenario_grid(f"scenario[{i}]", {**defaults, **table}, base, methods_flag)
        for entry in grid:
            sid = scenario_id(entry[0])
            if sid in source_of:
                where = "it" if source_of[sid] == i else f"scenario[{source_of[sid]}]"
                raise ConfigError(
                    f"scenario[{i}]: expands to scenario {sid}, which {where} already gives; "
                    "a scenario listed twice would count its seeds twice: list it once"
                )
            source_of[sid] = i
            scenarios.append(entry)
    seed_counts = tuple(n for _, _, n in scenarios)
    scenarios = [(sc, ms) for sc, ms, _ in scenarios]
    params = data.get("methods", {})
    _check_keys("methods", params, set(m for _, ms in scenarios for m in ms))
    for m, p in params.items():
        if not isinstance(p, dict):
            _fail(f"methods.{m}", p, "must be a table of constructor parameters")
        accepted = set(method_facts(m).parameters) - RUNNER_PARAMS
        for key in p:
            if key not in accepted:
                _fail(
                    f"methods.{m}.{key}",
                    p[key],
                    f"unknown parameter; {not_one_of(key, sorted(accepted), f'{m} takes')}",
                )
    if precision is not None:
        check_precision(precision)
    configs, precisions = {}, {}
    for m in dict.fromkeys(m for _, ms in scenarios for m in ms):
        overrides = params.get(m, {})
        pin = pinned_name(m)
        if precision is not None and pin in method_facts(m).parameters:
            overrides = {**overrides, pin: precision}
        instance = _instance(m, overrides)
        configs[m] = {k: v for k, v in instance.config.items() if k not in RUNNER_PARAMS}
        if instance.training_precision is not None:
            precisions[m] = instance.training_precision
    comparisons = _comparisons(data.get("comparisons", {}), scenarios)
    suite = Suite(
        name,
        description,
        tuple(seeds),
        tuple(scenarios),
        configs,
        source,
        salt,
        seed_counts,
        precisions,
        timeout,
        draws,
        comparisons,
    )
    if draws > 1 and not any(suite._drawn(sc, ms) for sc, ms in scenarios):
        _fail(
            "suite.training_draws",
            draws,
            "draws nothing: no drawn row (the primary rows, "
            "or every one with [comparisons].draws = 'all') is a learned row cross-trained "
            "in an outage scenario; set it to 1 or name such rows",
        )
    return suite


def _comparisons(table, scenarios):
    """The [comparisons] table: primary rows are learned or ablation rows the suite runs,
    bars classical filters, draws one of DRAWN, order one of ORDERS, power_effect_pct a
    reduction in (0, 100) %, each reference row (REFERENCE_PARTS) a row the suite runs of its
    part's role."""
    _check_keys("comparisons", table, _COMPARISON_KEYS)
    listed = {m for _, ms in scenarios for m in ms}
    out = {}
    for key, roles in (("primary", LEARNED_ROLES), ("bars", ("classical",))):
        if key not in table:
            continue
        names = table[key]
        if not (
            isinstance(names, list)
            and all(isinstance(m, str) for m in names)
            and len(set(names)) == len(names)
        ):
            _fail(f"comparisons.{key}", names, "must be a list of distinct method names")
        for m in names:
            if m not in listed:
                _fail(
                    f"comparisons.{key}",
                    m,
                    f"not among the suite's methods; it runs {', '.join(sorted(listed))}",
                )
            if (role := method_facts(m).role) not in roles:
                _fail(
                    f"comparisons.{key}",
                    m,
                    f"is a {role} row; {key} must be {' or '.join(roles)} rows",
                )
        out[key] = tuple(names)
    for key in REFERENCE_PARTS:
        if key in table:
            out[key] = _reference_row(key, table[key], listed)
    if "bars" in out and not out["bars"]:
        _fail("comparisons.bars", [], "must name at least one classical filter")
    draws = table.get("draws", "primary" if "primary" in out else "all")
    if draws not in DRAWN:
        _fail("comparisons.draws", draws, not_one_of(draws, DRAWN))
    if draws == "primary" and not out.get("primary"):
        _fail(
            "comparisons.draws",
            draws,
            "draws the primary rows, and none is named: add comparisons.primary or use 'all'",
        )
    if "order" in table:
        if table["order"] not in ORDERS:
            _fail("comparisons.order", table["order"], not_one_of(table["order"], ORDERS))
        out["order"] = table["order"]
    if "power_effect_pct" in table:
        effect = table["power_effect_pct"]
        if not (_is_number(effect) and 0 < effect < 100):
            _fail("comparisons.power_effect_pct", effect, "must be a reduction in (0, 100) %")
        out["power_effect_pct"] = float(effect)
    return Comparisons(**out, draws=draws)


def _reference_row(key, name, listed):
    """A reference row of [comparisons]: a method the suite runs, of the role its part needs
    (a classical filter; the floor a reference row)."""
    role = _REFERENCE_ROLES[key]
    if not isinstance(name, str) or name not in listed:
        _fail(
            f"comparisons.{key}",
            name,
            f"must be a {role} method the suite runs; it runs {', '.join(sorted(listed))}",
        )
    if (declared := method_facts(name).role) != role:
        _fail(
            f"comparisons.{key}",
            name,
            f"is a {declared} row; {key} must be a {role} row",
        )
    return name


def _instance(method, overrides):
    """The facts of the method with the overrides applied (insbench.protocol.facts):
    instantiating it validates the values before any run starts, and its full config keys its
    results."""
    try:
        return instance_facts(method, overrides, 0)
    except InputError as exc:
        raise ConfigError(f"methods.{method}: {exc}") from None


def available_suites():
    """Names of the suites in ./suites and shipped with the package."""
    names = {p.stem for p in Path("suites").glob("*.toml")}
    names |= {
        p.name[:-5]
        for p in resources.files("insbench.suites").iterdir()
        if p.name.endswith(".toml")
    }
    return sorted(names)


def resolve_suite(name_or_path):
    """A path, else suites/NAME.toml in the working directory, else the packaged copy."""
    path = Path(name_or_path)
    # A folder of that name (a results root called "real") is no suite file.
    if path.suffix == ".toml" or path.is_file():
        if not path.is_file():
            raise ConfigError(f"suite = {name_or_path!r}: no such file")
        return path
    local = Path("suites") / f"{name_or_path}.toml"
    if local.is_file():
        return local
    packaged = resources.files("insbench.suites").joinpath(f"{name_or_path}.toml")
    if packaged.is_file():
        return Path(str(packaged))
    allowed = not_one_of(
        name_or_path,
        available_suites(),
        "allowed are a path to a .toml file, or one of",
        "python -m insbench list --suites",
    )
    raise ConfigError(f"suite = {name_or_path!r}: not found; {allowed}")


def load_suite(name_or_path, seeds=None, methods=None, salt=None, precision=None, logs=None):
    """Read, validate and apply the command-line overrides (--seeds N, --methods a,b,
    --salt S, --precision P). A suite with recordings ([logs], insbench.harness.logs) needs
    ``logs``: import_logs' (data folder, logs folder[, step, scratch]): where they are read
    from and imported into."""
    path = resolve_suite(name_or_path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    if "logs" in data:
        from .logs import check_logs, import_logs, with_logs

        tables = check_logs(data["logs"])
        if logs is None:
            raise ConfigError(
                f"{path}: [logs] names recordings to import; run it with `suite` (--data DIR)"
            )
        data = with_logs(data, import_logs(tables, *logs))
    if seeds is not None:
        data.setdefault("suite", {})["seeds"] = seeds
    if salt is not None:
        data.setdefault("suite", {})["salt"] = salt
    if methods is not None:
        for table in data.get("scenario", []):
            if isinstance(table, dict):
                table["methods"] = list(methods)
        data["methods"] = {m: p for m, p in data.get("methods", {}).items() if m in methods}
    # The names' errors blame the flag the user typed, not the scenarios they replace.
    return parse_suite(data, str(path), precision, "--methods" if methods is not None else None)

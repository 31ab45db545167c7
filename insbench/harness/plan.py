"""The plan of a suite invocation: which runs and methods need computing (and why), in which
order, and the cost model's estimate of them. Planning reads the results folder (laid out in
insbench.store.layout) and writes nothing, so a dry run loads no torch, pandas or matplotlib.
"""

import json
import os
import time
from dataclasses import dataclass
from functools import cache
from importlib.resources import files
from pathlib import Path

from ..outputs.power import (
    MAX_PLANNED_SEEDS,
    POWER_TARGET,
    comparison_level,
    crossed_power,
    residual_sd,
    seeds_for_power,
    sequence_power,
    sequence_split,
)
from ..protocol.api import model_facts_of
from ..protocol.evaluate import cross_training
from ..protocol.facts import instance_facts, method_facts
from ..store import layout
from ..store.checksum import intact, set_aside
from ..store.layout import (
    inspect_result,
    read_result,
    recording_path,
    result_key,
    result_path,
    tracks_path,
)
from ..store.provenance import code_hash, method_code_hash
from .config import MAX_METHOD_TIMEOUT_S, pinned_value
from .cost import job_cost, job_costs, machine_speed, schedule_wall_s

FINISHED = ("ok", "skipped")  # statuses a rerun keeps
DAMAGED = "damaged: "  # a reason whose file fails its check (insbench.store.layout)
TRACKS_DAMAGED = DAMAGED + "tracks fail their MAC"
# A run's results are kept one by one as its methods finish, its estimates (tracks/) once at
# its end: a run cut short there leaves finished results its report cannot draw.
TRACKS_MISSING = "their run's estimates (tracks/) were never written (a run cut short) or deleted"


def results_dir(suite, out_root="results"):
    """The results folder of a suite: out_root/<suite name>/<grid hash>."""
    return layout.results_dir(suite.name, suite.grid_hash(), out_root)


def pending(out_dir, spec, fresh=False):
    """{method: why it needs computing} of a run's methods without a finished, current,
    intact result: 'new' (no result), 'failed', 'code changed' (stored by other code),
    'training precision P, not Q' (trained in another precision: a machine that resolves
    "auto" otherwise), 'spec changed' (other key), 'fresh' (asked to recompute), 'damaged:
    ...' (a result or the run's tracks that fail their MAC: set aside and recomputed),
    TRACKS_MISSING (the run's estimates are gone: it was cut short before they were written,
    or they were deleted)."""
    out = {}
    tracks = tracks_path(out_dir, spec)
    tracks_problem = (
        None if intact(out_dir, tracks) else TRACKS_DAMAGED if tracks.exists() else TRACKS_MISSING
    )
    for m in spec.methods:
        stored, problem = inspect_result(out_dir, spec, m)
        precision = pinned_value(m, spec.params.get(m, {}))
        if fresh:
            out[m] = "fresh"
        elif stored is None:
            out[m] = {"missing": "new"}.get(problem, problem)
        elif stored.key != result_key(spec, m):
            if stored.code_hash != code_hash():
                out[m] = "code changed"
            elif stored.method_code_hash != method_code_hash(m):
                out[m] = "method code changed"
            elif (before := pinned_value(m, stored.params or {})) != precision:
                out[m] = f"training precision {precision}, not {before}"
            else:
                out[m] = "spec changed"
        elif stored.status not in FINISHED:
            out[m] = "failed"
        elif stored.status == "ok" and tracks_problem:
            out[m] = tracks_problem
    return out


def set_aside_damaged(out_dir, jobs, record=True):
    """Move the damaged results, tracks and recordings (with ``record``) of the planned jobs
    aside before they are recomputed (insbench.store.checksum)."""
    for spec, why in jobs:
        recording = recording_path(out_dir, spec)
        if record and recording.exists() and not intact(out_dir, recording):
            set_aside(recording, "recording fails its MAC")
        for m, reason in why.items():
            path = result_path(out_dir, spec, m)
            if reason.startswith(DAMAGED) and reason != TRACKS_DAMAGED and path.exists():
                set_aside(path, reason.removeprefix(DAMAGED))
        tracks = tracks_path(out_dir, spec)
        if TRACKS_DAMAGED in why.values() and tracks.exists():
            set_aside(tracks, TRACKS_DAMAGED.removeprefix(DAMAGED))


@dataclass(frozen=True)
class Plan:
    """What a suite invocation will compute, and the cost model's estimate of it
    (insbench.harness.cost). Building it reads the results folder and writes nothing."""

    out_dir: Path
    specs: list  # every run of the suite
    jobs: list  # (spec, {method: why it needs computing}) of the runs with work, in order
    costs: list  # JobCost per job
    n_workers: int
    speed: object  # insbench.harness.cost.Speed: this machine against the cost table's

    @property
    def n_models(self):
        """Cross-trained models the jobs will train (those not stored)."""
        return sum(1 for c in self.costs if c.train_s)

    @property
    def unknown_costs(self):
        """Methods the cost table does not hold (costed as their protocol's median)."""
        return sorted({m for c in self.costs for m in c.unknown})

    @property
    def work_s(self):
        """Estimated seconds of one worker for every job."""
        return sum(c.total_s for c in self.costs)

    def wall_s(self, n_workers=None):
        """Estimated wall seconds on n_workers (default: the planned ones)."""
        specs = [spec for spec, _ in self.jobs]
        return schedule_wall_s(specs, self.costs, n_workers or self.n_workers)


def plan_suite(suite, out_root="results", jobs=None, fresh=False, record=True):
    """The Plan of running suite into out_root with ``jobs`` workers (default: the cores).

    Jobs run seed-major: each scenario's first run trains its cross-trained models, and those
    runs go first and side by side, so two workers train two scenarios' models instead of one
    waiting for the other's (insbench.store.models). A scenario whose stored models are
    current trains nothing. A finished run whose recording is missing or damaged is a job
    without methods: it rebuilds the recording from the stored results (``record``).
    """
    out_dir = results_dir(suite, out_root)
    n_workers = jobs or os.cpu_count() or 1
    specs = suite.expand()
    todo = [
        (s, m)
        for s in specs
        if (m := pending(out_dir, s, fresh))
        or (record and not intact(out_dir, recording_path(out_dir, s)) and _recordable(out_dir, s))
    ]
    # Seed-major; a recorded scenario's seeds are its logs' indices, maybe not suite seeds.
    order = {seed: k for k, seed in enumerate(suite.seeds)}
    todo.sort(key=lambda job: order.get(job[0].seed, job[0].seed))
    speed = machine_speed(suite.precisions.values())
    after = time.time() if fresh else None
    costs = job_costs(
        [(s, list(m)) for s, m in todo], lambda s: models_missing(out_dir, s, after), speed
    )
    return Plan(out_dir, specs, todo, costs, n_workers, speed)


def _recordable(out_dir, spec):
    """Whether the run was computed: a run every method skipped (a recorded log too short
    for the protocol) was never built and has no recording to rebuild."""
    return any(
        (r := read_result(out_dir, spec, m)) is None or r.status != "skipped" for m in spec.methods
    )


def models_missing(out_dir, spec, trained_after=None):
    """Whether any of a run's kept models (insbench.protocol.api.keeps_model) is missing
    from the results folder's store, damaged, or older than ``trained_after``: found by the
    methods' facts (insbench.protocol.facts), no method's code run here."""
    from ..store.models import ModelStore

    store = ModelStore(out_dir, trained_after)
    for name in spec.methods:
        declared = method_facts(name)
        if not declared.keeps_model(spec.scenario):
            continue
        seed, training_fp = cross_training(spec.salt, name)
        made = instance_facts(name, spec.params.get(name, {}), seed)
        facts = model_facts_of(made.name, made.config, made.training_precision, declared.pinned)
        if not store.has(facts, spec.scenario, training_fp):
            return True
    return False


MIN_METHOD_TIMEOUT_S = 600.0  # the least time a method gets, whatever the estimate
TIMEOUT_FACTOR = 10.0  # x the cost model's estimate of a method on a run


def method_timeouts(plan, fixed=None):
    """{method: wall s} per job of a plan: ``fixed`` (the suite's method_timeout_s) or
    TIMEOUT_FACTOR x the cost model's estimate of the method there, training included, and
    at least MIN_METHOD_TIMEOUT_S, at most MAX_METHOD_TIMEOUT_S."""
    out = []
    for spec, methods in plan.jobs:
        limits = {}
        for m in methods:
            precision = pinned_value(m, spec.params.get(m, {}))
            cost = job_cost(spec.scenario, [m], True, {m: precision}, plan.speed).total_s
            estimated = max(MIN_METHOD_TIMEOUT_S, TIMEOUT_FACTOR * cost)
            limits[m] = fixed or min(MAX_METHOD_TIMEOUT_S, estimated)
        out.append(limits)
    return out


@cache
def planning_spreads():
    """{"sd_seed_log", "sd_training_log", "sd_draw_log" (optional), "name", "source"}: the unit
    log-ratios' spreads a design's power is stated at before its run (spreads.json, beside the
    cost table: the answer's pilot's)."""
    return json.loads(files("insbench.harness").joinpath("spreads.json").read_text())


def power_lines(suite):
    """The power the suite's design has to see its stated reduction of the error in a primary
    comparison, at the planning spreads (insbench.outputs.power), one line per design
    (seeds, draws, rows and outage lengths) of its outage scenarios; none without primary
    rows. Where the spreads do not say how training splits into each draw's shared luck and
    each model's own on each seed, each figure is a range over the two."""
    c, spreads = suite.comparisons, planning_spreads()
    designs = {
        (len(suite.seeds_of(i)), len(set(c.primary) & set(ms)), len(set(sc.outage_s)))
        for i, (sc, ms) in enumerate(suite.scenarios)
        if sc.protocol == "outage" and set(c.primary) & set(ms)
    }
    seed, training = spreads["sd_seed_log"], spreads["sd_training_log"]
    lines = []
    for n_seeds, n_rows, n_lengths in sorted(designs):
        if n_seeds < 2:
            lines.append(
                f"power: a design of one seed (one log), rows x lengths {n_rows} x "
                f"{n_lengths}, has no test: its rows are that run's numbers"
            )
            continue
        level = comparison_level(c.order, n_rows, n_rows * n_lengths)
        steps = n_lengths if sequence_split(c.order, n_rows) else 1
        draw = spreads.get("sd_draw_log")
        # Unsplit training: all of it each draw's, or each model's own.
        splits = (
            ((training, 0.0), (0.0, training))
            if draw is None
            else ((draw, residual_sd(training, draw)),)
        )
        first = [
            crossed_power(c.power_effect_pct, seed, *s, n_seeds, suite.training_draws, level)
            for s in splits
        ]
        needed = [
            seeds_for_power(seed, *s, suite.training_draws, level, effect_pct=c.power_effect_pct)
            for s in splits
        ]
        target = f"{100 * POWER_TARGET:.0f} %"
        where = (
            f"longest first at {level:.2g}: {_range(first, 100)} % at the longest, "
            f"{_range([sequence_power([p] * steps)[-1] for p in first], 100)} % through the "
            f"shortest; {target} at the longest"
            if steps > 1
            else f"at Holm's first step, {level:.2g}: {_range(first, 100)} %; {target}"
        )
        lines.append(
            f"power for a {c.power_effect_pct:g} % reduction, {n_seeds} seeds x "
            f"{suite.training_draws} draws, rows x lengths {n_rows} x {n_lengths}, {where} "
            f"needs {_range(needed)} seeds ({spreads['name']}, seed {seed:g}, training "
            f"{training:g}{'' if draw is None else f', a draw its own {draw:g}'}: "
            "insbench/harness/spreads.json)"
        )
    return lines


def _range(values, scale=1.0):
    """'a-b' of the least and the largest of values times scale, rounded ('a' when they agree);
    a value None (a planner that found no number of seeds) reads 'more than
    MAX_PLANNED_SEEDS'."""
    found = [f"{scale * v:.0f}" for v in sorted(v for v in values if v is not None)]
    if len(found) < len(values):
        return " to ".join([*found[:1], f"more than {MAX_PLANNED_SEEDS}"])
    return found[0] if found[0] == found[-1] else f"{found[0]}-{found[-1]}"

"""Time before it is spent: a per-method cost model of a suite's runs, the estimate of its
wall time on N workers, and the progress bar's remaining time.

A run costs what its methods cost per simulated hour (at 100 Hz IMU, one worker, one thread)
times its simulated hours, plus the harness's own share (simulation, scoring, the causality
audit, tracks and recording). A cross-trained model of the outage protocol costs its training
once per scenario, per simulated hour of training runs, in the first run that needs it; the
other runs of the scenario reuse it (insbench.store.models). The rates live in costs.json,
measured on this project's 2-core machine by ``benchmarks/cost_model.py`` from a finished
suite's timings; a method the table does not know is costed as its protocol's median method
and named in the estimate, so a plugin never makes the estimate fail.
"""

import heapq
import json
from dataclasses import dataclass
from functools import cache
from importlib.resources import files

from ..protocol.evaluate import keeps_model
from ..protocol.registry import method_class

REFERENCE_RATE_HZ = 100.0


@cache
def cost_table():
    """The measured rates: {"run_overhead_s_per_h", "methods": {protocol: {method: {"run",
    "train"}}}, "measured"} (seconds per simulated hour)."""
    return json.loads(files("insbench.harness").joinpath("costs.json").read_text())


@dataclass(frozen=True)
class JobCost:
    """Estimated seconds of one job (one run): ``train_s`` for the cross-trained models it
    trains first (0 unless it is its scenario's first), then ``run_s``."""

    run_s: float
    train_s: float
    unknown: tuple  # methods costed by the default

    @property
    def total_s(self):
        return self.run_s + self.train_s


def _hours(scenario, seconds):
    return seconds / 3600.0 * scenario.imu_rate_hz / REFERENCE_RATE_HZ


def _keeps_model(name, scenario):
    try:
        cls = method_class(name)
    except Exception:  # an unloadable plugin fails in its run, not in the estimate
        return False
    return keeps_model(cls, scenario)


def job_cost(scenario, methods, trains):
    """JobCost of one run of scenario with the given methods; ``trains``: it trains the
    scenario's cross-trained models."""
    table = cost_table()
    rates = table["methods"].get(scenario.protocol, {})
    default = sorted(r["run"] for r in rates.values())[len(rates) // 2] if rates else 0.0
    run_h = _hours(scenario, scenario.duration_s)
    train_h = _hours(scenario, scenario.n_train_runs * scenario.duration_s)
    run_s, train_s, unknown = table["run_overhead_s_per_h"] * run_h, 0.0, []
    for m in methods:
        rate = rates.get(m)
        if rate is None:
            unknown.append(m)
            rate = {"run": default}
        run_s += rate["run"] * run_h
        if trains and _keeps_model(m, scenario):
            train_s += rate.get("train", 0.0) * train_h
    return JobCost(run_s, train_s, tuple(unknown))


def job_costs(jobs, trains=lambda spec: True):
    """JobCost per (spec, methods to compute) pair, in execution order: the first job of
    each scenario carries its models' training if ``trains(spec)`` (False: they are stored)."""
    seen, out = set(), []
    for spec, methods in jobs:
        first = spec.scenario_id not in seen
        out.append(job_cost(spec.scenario, methods, first and trains(spec)))
        seen.add(spec.scenario_id)
    return out


def schedule_wall_s(specs, costs, n_workers):
    """Wall seconds of running the jobs in order on n_workers (list scheduling: each job
    goes to the first free worker). A job whose scenario's models are still being trained
    by another worker waits for them, as it does on the model lock."""
    free, ready, end = [0.0] * n_workers, {}, 0.0
    for spec, cost in zip(specs, costs, strict=True):
        start = heapq.heappop(free)
        if cost.train_s:
            ready[spec.scenario_id] = start + cost.train_s
        else:
            start = max(start, ready.get(spec.scenario_id, 0.0))
        finish = start + cost.total_s
        end = max(end, finish)
        heapq.heappush(free, finish)
    return end


def format_duration(seconds):
    """'1 h 23 min', '12 min', '45 s'."""
    seconds = round(seconds)
    if seconds < 60:
        return f"{seconds} s"
    minutes = round(seconds / 60)
    return f"{minutes // 60} h {minutes % 60:02d} min" if minutes >= 60 else f"{minutes} min"

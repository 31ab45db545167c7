"""Run methods on one realised run and score them: the only place truth meets an estimate.

In the outage protocol a method must be causal: its estimate inside an outage may use the
fixes before the outage and the IMU up to the estimated epoch, nothing later (a bridging
method runs in real time). Every honest method is audited on the run's first outage: it
predicts again from the episode as it stood at that outage's end (``Run.causal_view``), and
``causal_change_m``, the largest change of its estimates there, goes into its metrics; the
leaderboard does not rank a method whose estimates changed (CAUSAL_TOLERANCE_M).

The metrics (scipy.stats, the numba earth model) are imported where a run is scored, so the
harness plans and costs a suite (keeps_model) without them.
"""

import time
import traceback
from dataclasses import dataclass, field

import numpy as np

from ..sim.seeding import rng, training_root
from .api import NotApplicable
from .registry import make_method


@dataclass
class MethodResult:
    """One method on one run: status, metrics, timings and its estimate at the scored epochs."""

    method: str
    status: str  # "ok", "failed", or "skipped" (the method's model does not hold for the run)
    metrics: dict = field(default_factory=dict)
    outage_metrics: list = field(default_factory=list)  # a dict per outage (outage protocol)
    timing: dict = field(default_factory=dict)
    n_params: int = 0
    reference: bool = False
    info: dict = field(default_factory=dict)
    enu: np.ndarray | None = None
    error: str = ""


CAUSAL_TOLERANCE_M = 1e-6  # the same computation on less data: equal to rounding


def model_seed(root):
    """Seed for a learned method's initialisation: the 'model_init' stream of the run's root."""
    return int(rng(root, "model_init").integers(2**31 - 1))


def training_model_seed(salt):
    """Seed of a cross-trained model: drawn from the training seeds, not the scored run's, so
    one model is exact for every scored seed of its scenario."""
    return model_seed(training_root(0, salt))


def keeps_model(method, scenario):
    """Whether method (a class or an instance) trains once per scenario and its model is kept
    for every scored seed (insbench.store.models): a learned method with a model state, in the
    outage protocol's cross reading."""
    cross = scenario.protocol == "outage" and scenario.train == "cross"
    return cross and bool(method.learns) and hasattr(method, "model_state")


def evaluate(run, methods, n_threads=1, params=None, models=None):
    """Fit and score each named method on run.

    Parameters
    ----------
    run : insbench.protocol.scenario.Run
    methods : sequence of str
        Registered method names.
    n_threads : int
        Threads a learned method may use.
    params : dict, optional
        Per-method constructor parameters, {name: {param: value}}.
    models : insbench.store.models.ModelStore, optional
        Where cross-trained models are kept: a learned method of the outage protocol's cross
        reading loads its model from there, or trains and stores it (``timing["model"]`` says
        which). Its seed then comes from the training seeds, not the scored run's.

    Returns
    -------
    dict
        {name: MethodResult}; a method that raises is recorded as failed with its traceback,
        one that raises NotApplicable as skipped with its message.
    """
    from .metrics import rmse_3d, score, score_outages

    params = params or {}
    truth = run.truth_enu
    origin = run.traj.origin_lla
    outage = run.scenario.protocol == "outage"
    # Improvement over the free INS from t = 0 is the paper's reading; in the outage protocol
    # the leaderboard compares with pure INS per outage instead.
    raw_rmse = None if outage else rmse_3d(run.ins.enu[run.test_idx] - truth)
    distance = run.outage_distance() if outage else None
    cross = outage and run.scenario.train == "cross"
    # A cross-trained model must not depend on the scored seed: its seed is the training set's.
    seed = training_model_seed(run.salt) if cross else model_seed(run.root)
    episodes = {}  # read-only, so one set serves every method of its kind

    def episodes_of(reference, training):
        if (reference, training) not in episodes:
            episodes[reference, training] = run.episodes(reference=reference, training=training)
        return episodes[reference, training]

    results = {}
    for name in methods:
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            method = make_method(
                name, random_state=seed, n_threads=n_threads, **params.get(name, {})
            )
            reference, learns = bool(method.reference), bool(method.learns)
            timing = {}
            if models is not None and keeps_model(method, run.scenario):
                test = episodes_of(reference, False)[1]
                timing["model"] = models.fit_or_load(
                    method, run.scenario, run.salt,
                    lambda: method.fit(episodes_of(reference, True)[0]),  # noqa: B023 -- called now
                )  # fmt: skip
            else:
                train, test = episodes_of(reference, learns)
                method.fit(train)
            t1, c1 = time.perf_counter(), time.process_time()
            est = method.predict(test)
            t2, c2 = time.perf_counter(), time.process_time()
            metrics = score(est.enu, truth, raw_rmse, origin_lla=origin, cov=est.cov)
            per_outage = []
            if outage:
                scores = score_outages(est.enu, truth, run.outage_of, distance,
                                       origin_lla=origin, cov=est.cov)  # fmt: skip
                per_outage = [
                    {"start_s": float(t_s), "length_s": float(length), **m}
                    for (t_s, _), length, m in zip(run.outages, run.outage_lengths, scores,
                                                   strict=True)
                ]  # fmt: skip
                # Across the aided gaps these two compare unrelated outages: per outage only.
                metrics |= {"drift_pct": float("nan"), "final_error": float("nan")}
                if not method.reference:
                    metrics["causal_change_m"] = _causal_change(method, run, test, est)
            results[name] = MethodResult(
                name,
                "ok",
                metrics,
                per_outage,
                {
                    "fit_s": t1 - t0,
                    "fit_cpu_s": c1 - c0,
                    "predict_s": t2 - t1,
                    "predict_cpu_s": c2 - c1,
                    **timing,
                },
                int(method.n_params),
                bool(method.reference),
                _jsonable(est.info or {}),
                np.asarray(est.enu, dtype=float),
            )
        except NotApplicable as exc:
            results[name] = MethodResult(name, "skipped", error=str(exc))
        except Exception:
            results[name] = MethodResult(
                name,
                "failed",
                timing={"fit_s": time.perf_counter() - t0},
                error=traceback.format_exc(),
            )
    return results


def _causal_change(method, run, test, est):
    """Largest change, m, of a method's estimates in the first outage when it predicts from
    the episode as it stood at that outage's end."""
    first = test.outage_index == 0
    again = method.predict(run.causal_view(test, 0))
    return float(np.max(np.abs(np.asarray(again.enu, dtype=float) - est.enu[first])))


MAX_INFO_VALUES = 100_000  # numbers per info entry that go into a result file


def _jsonable(info):
    """A method's info dict as JSON values: scalars, and lists and arrays of numbers (loss
    curves, final sensor-error estimates and their sigmas) as nested lists. An entry that is
    neither, or larger than MAX_INFO_VALUES numbers, is left out and named under
    ``info_dropped``, so nothing vanishes silently."""
    out, dropped = {}, []
    for k, v in info.items():
        if isinstance(v, (bool, int, float, str)) or v is None:
            out[k] = v
        elif isinstance(v, np.generic):
            out[k] = v.item()
        else:
            try:
                arr = np.asarray(v)
            except (TypeError, ValueError):
                arr = None
            if arr is not None and arr.dtype.kind in "biuf" and arr.size <= MAX_INFO_VALUES:
                out[k] = arr.tolist()
            else:
                dropped.append(k)
    if dropped:
        out["info_dropped"] = sorted(dropped)
    return out

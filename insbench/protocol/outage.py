"""The outage protocol (the field's): one GNSS-aided run (3600 s); after ``convergence_s``, outages
of the lengths ``outage_s`` in a random order (each length once per round, the rounds'
permutations from the run's 'outage_order' stream), each followed by at least ``aided_gap_s`` of
aiding, every start delayed by a draw from [0, ``outage_jitter_s``] of the run's 'outages'
stream. An outage (t_s, t_s + L] withholds the fixes of its epochs; those epochs are scored,
each outage on its own, and a method must be causal there (audited on every outage; with
``audit = 'first-draw'`` every outage of its first training draw's model and one drawn outage
of each other draw's; with ``audit = 'one'`` one drawn outage per run). Learned methods train
on ``n_train_runs`` other runs of the same family and grade with their reference trajectories
(``train = 'cross'``) or on the scored run's own aided spans (``train = 'within'``: leaky,
flagged). Its simulation is realistic by default.

docs/protocol.md has the whole protocol; insbench.protocol.protocols lists what a protocol
object holds.
"""

import itertools
from dataclasses import replace

import numpy as np

from ..sim.seeding import rng, root_seed
from ..validation import InputError, require_count, require_positive, require_range
from .api import Episode, Privileged, in_outage

# Training readings: "cross", other runs (simulated, or the train_data logs); "within", the
# scored run's aided spans (leaky); "sim", on recorded logs, simulated twins of the train_data
# logs (their routes, their own described IMUs): the simulator carried to a real sensor.
TRAIN_READINGS = ("cross", "within", "sim")
# The causality audit's coverage: every outage of every run; every outage of a row's first
# training draw and one of each other draw's ("first-draw": the draws run the same code on other
# weights, each still audited, at about half the cost of "every" for three draws of 1500 s); or
# one outage per run ("one"). A drawn outage comes from the run's 'audit' stream, so a suite's
# seeds audit every outage position (at about a seventh of the cost on 3600 s runs: the audit
# re-predicts a prefix of the run per outage).
AUDITS = ("every", "first-draw", "one")
MAX_TRAIN_RUNS = 64


class Outage:
    """The outage protocol."""

    name = "outage"
    # The Scenario fields only it reads.
    fields = (
        "convergence_s",
        "outage_s",
        "aided_gap_s",
        "outage_jitter_s",
        "train",
        "n_train_runs",
        "audit",
    )
    default_duration_s = 3600.0
    default_ideal = ()  # realistic: no REALISM term ideal
    per_outage = True  # scored per outage, ranked per outage length, drawn outage by outage
    # A learned row's cost per run is inference and filtering; it trains once per scenario (the
    # cost table's reading, 'cross'; insbench.harness.cost).
    trains_per_run = False
    rank_metric = "end_h"
    rank_label = "end horizontal error median [95 % CI] (m)"
    # The heading of a scenario group's report section (a leaderboard row's family, grade,
    # split and duration_s), and what a leaky group's heading adds.
    report_title = "outages: {family} / {grade} / {split} training, {duration_s:g} s runs"
    report_leaky = " - LEAKY training reading, not ranked"
    # The fork server's warm-up (insbench.protocol.warm): the Scenario settings of its short
    # run, a learned method's parameters there, and the built-in method whose warm-up stands in
    # for a learned row's filter (the learned-velocity filter, ridge: no torch training).
    warm_scenario = {
        "family": "land",
        "grade": "industrial",
        "duration_s": 200.0,
        "convergence_s": 60.0,
        "outage_s": (20.0,),
        "aided_gap_s": 40.0,
        "outage_jitter_s": 0.0,
        "n_train_runs": 1,
    }
    warm_learned = {"max_epochs": 1}
    learned_stand_in = "ridge-ekf-unconstrained"

    def check(self, scenario):
        """Refuse bad outage settings, and, once the run's length is known, a convergence
        period or a run too short for them."""
        sc = scenario
        epoch = 1.0 / sc.position_rate_hz
        lengths = sc.outage_s
        if isinstance(lengths, (int, float)) or not lengths:
            raise InputError(f"outage_s = {lengths!r}: must be a non-empty list of lengths, s")
        for length in lengths:
            require_positive("outage_s", length)
            if abs(length / epoch - round(length / epoch)) > 1e-9:
                raise InputError(
                    f"outage_s = {length!r}: must be a whole number of position epochs "
                    f"({epoch:g} s at {sc.position_rate_hz:g} Hz)"
                )
        object.__setattr__(sc, "outage_s", tuple(float(x) for x in lengths))
        require_range("aided_gap_s", sc.aided_gap_s, epoch, np.inf)
        require_range("outage_jitter_s", sc.outage_jitter_s, 0.0, np.inf)
        object.__setattr__(
            sc,
            "n_train_runs",
            require_count(
                "n_train_runs",
                sc.n_train_runs,
                1,
                "training runs held in memory",
                maximum=MAX_TRAIN_RUNS,
            ),
        )
        if sc.duration_s is None:  # each log's own length: checked run by run
            return
        convergence = require_range("convergence_s", sc.convergence_s, 0.0, np.inf)
        if convergence >= sc.duration_s:
            raise InputError(
                f"convergence_s = {convergence:g}: must be shorter than duration_s "
                f"= {sc.duration_s:g}"
            )
        # The latest the first outage can end: its start may be delayed by the whole jitter,
        # and it may be the longest.
        latest_end = sc.convergence_s + sc.outage_jitter_s + epoch + max(sc.outage_s)
        if latest_end > sc.duration_s:
            raise InputError(
                f"duration_s = {sc.duration_s:g}: too short to hold one outage; convergence_s "
                f"+ outage_jitter_s + one epoch + the longest outage_s = {latest_end:g} s"
            )

    def reading(self, scenario):
        """How the training data relate to the scored epochs: 'cross' or 'within'."""
        return scenario.train

    def leaky(self, scenario):
        """True where the training data are the scored run's own aided spans."""
        return scenario.train == "within"

    def cross_trained(self, scenario):
        """Whether learned methods train on runs other than the scored one (once per
        scenario: their models serve every scored seed)."""
        return scenario.train in ("cross", "sim")

    def place(self, scenario, root, epoch_t, fixes):
        """(outages (n, 2), aided and scored positions in the epoch list, the fixes without
        those inside the outages)."""
        outages = outage_intervals(scenario, root)
        scored = in_outage(epoch_t, outages)
        fixes = replace(fixes, available=fixes.available & ~scored)
        return outages, np.flatnonzero(~scored), np.flatnonzero(scored), fixes

    def episodes(self, run, imu, known, reference, training, draw):
        """(train, test) of ``run`` (Run.episodes): the training set, a tuple of Episodes (the
        cross-training runs of training draw ``draw``, or the scored run's aided spans with
        their reference; empty unless ``training``), and the test Episode of the outages'
        epochs, aided by every fix outside them; ``imu`` the measured IMU without its drawn
        errors, ``known`` the Episode fields every episode of the run carries."""
        t = run.epoch_t
        aided_fixes = run.fixes.subset(run.train_idx)
        privileged = None
        if reference:
            starts = tuple(run.traj.state_at(run.sample_index(t_s)) for t_s in run.outages[:, 0])
            privileged = Privileged(starts[0], run.meas.errors, starts)
        test = Episode(
            t[run.test_idx],
            run.ins,
            imu,
            fixes=aided_fixes,
            outages=run.outages,
            privileged=privileged,
            **known,
        )
        if not training:
            return (), test
        if run.scenario.cross_trained:
            return run.training_set(draw), test
        aided = ~in_outage(run.traj.t, run.outages)
        within = Episode(
            t[run.train_idx],
            run.ins,
            imu,
            fixes=aided_fixes,
            reference_traj=run.traj.select(aided),
            **known,
        )
        return (within,), test

    def audit_views(self, run, test, draw=0):
        """The episodes an honest method (its training draw ``draw``) predicts again from for
        the causality audit: the test episode as it stood at the end of each audited outage,
        in order."""
        return tuple(causal_view(run, test, k) for k in audited_outages(run, draw))

    def audited_span_s(self, scenario, draw=0, n_roots=16):
        """Seconds of episode the causality audit of training draw ``draw`` predicts again in a
        run of ``scenario``, on average over the roots of seeds 0 to n_roots - 1: the length
        of each audited outage's cut episode (the run up to that outage's end), summed over the
        outages audited, a drawn one's on average over the outages (the cost model's reading of
        the audit: it grows with the square of the run's length)."""
        span = scenario.span_s  # recorded logs that run whole: the longest
        ends = [outage_intervals(scenario, root_seed(s), span)[:, 1] for s in range(n_roots)]
        every = audits_every(scenario, draw)
        per_run = [e.sum() if every or not len(e) else e.mean() for e in ends]
        return float(np.mean(per_run))

    def scorer(self, run):
        """The scoring of a method's answer on ``run``: score(enu, answer, reference, test)
        -> (metrics, a dict per outage), with the causality audit's change for an honest
        method; the distance travelled per outage computed once per run."""
        from .metrics import score, score_outages

        truth, origin = run.truth_enu, run.traj.origin_lla
        distance = run.outage_distance()

        def scored(enu, answer, reference, test, draw=0):
            # Improvement over the free INS from t = 0 is the paper's reading; here the
            # leaderboard compares with pure INS per outage instead.
            metrics = score(enu, truth, None, origin_lla=origin, cov=answer["cov"])
            scores = score_outages(
                enu, truth, run.outage_of, distance, origin_lla=origin, cov=answer["cov"]
            )
            per_outage = [
                {"start_s": float(t_s), "length_s": float(length), **m}
                for (t_s, _), length, m in zip(run.outages, run.outage_lengths, scores, strict=True)
            ]
            # Across the aided gaps these two compare unrelated outages: per outage only.
            metrics |= {"drift_pct": float("nan"), "final_error": float("nan")}
            if not reference:
                again = np.asarray(answer["again"], dtype=float)
                audited = audited_outages(run, draw)
                at = np.isin(test.outage_index, audited)
                metrics["causal_change_m"] = causal_change(enu[at], again)
                metrics["audited_outages"] = len(audited)
            return metrics, per_outage

        return scored

    def table_heads(self, scenario):
        """(column headers, a note under the heading) of the `run` command's table: one
        column per outage length."""
        heads = [f"{x:g} s" for x in sorted(set(scenario.outage_s))]
        return heads, "median horizontal error at the outage end (m), per outage length"

    def table_row(self, scenario, result):
        """The values of a scored MethodResult under ``table_heads``: the median end error of
        its outages of each length."""
        lengths = sorted(set(scenario.outage_s))
        ends = [[o["end_h"] for o in result.outage_metrics if o["length_s"] == x] for x in lengths]
        return [np.median(e) if e else np.nan for e in ends]


OUTAGE = Outage()


def outage_intervals(scenario, root, duration_s=None):
    """Outages (n, 2) of a run as (start, end) times, s: the fixes of the epochs in
    (start, end] are withheld, in a run of ``duration_s`` (default the scenario's; a recorded
    log's own length where logs run whole). Starts are on the epoch grid, drawn from the 'outages'
    stream of the run's seed tree; the first after ``convergence_s``, each next one at
    least ``aided_gap_s`` after the previous end, the lengths ``outage_s`` in rounds of a
    random order each (the 'outage_order' stream) until the next one no longer fits."""
    sc = scenario
    epoch = 1.0 / sc.position_rate_hz
    gen, order = rng(root, "outages"), rng(root, "outage_order")
    lengths = itertools.chain.from_iterable(
        order.permutation(sc.outage_s) for _ in itertools.count()
    )
    out, earliest = [], sc.convergence_s
    for length in lengths:
        start = np.ceil((earliest + gen.uniform(0.0, sc.outage_jitter_s)) / epoch - 1e-9)
        start = max(start, 1.0) * epoch  # the fix at the start epoch is the last one given
        if start + length > (duration_s or sc.duration_s) + 1e-9:
            break
        out.append((start, start + length))
        earliest = start + length + sc.aided_gap_s
    return np.array(out, dtype=float).reshape(-1, 2)


def audits_every(scenario, draw=0):
    """Whether the causality audit of training draw ``draw`` re-predicts every outage of a
    run (AUDITS)."""
    return scenario.audit == "every" or (scenario.audit == "first-draw" and draw == 0)


def audited_outages(run, draw=0):
    """The indices of the outages the causality audit of training draw ``draw`` re-predicts,
    in order: every one (``audits_every``), or one drawn from the run's 'audit' stream, the
    draw's own (the stream's draw + 1-th number: draw 0 has its first)."""
    n = len(run.outages)
    if audits_every(run.scenario, draw) or not n:
        return list(range(n))
    return [int(rng(run.root, "audit").integers(n, size=draw + 1)[draw])]


def causal_change(enu, again):
    """The causality audit's change, m: the largest difference between the estimate (K, 3)
    at the audited outages' epochs (in order) and the estimate ``again`` (K, 3) the method
    made of each from the episode cut at that outage's end."""
    return float(np.max(np.abs(again - enu), initial=0.0))


def causal_view(run, test, k):
    """The test episode of ``run`` as it stood at the end of outage k: fixes up to its start,
    IMU and free INS up to its end, its epochs, the outages up to it. A causal method
    estimates those epochs exactly as it did from the whole episode."""
    t_s, t_e = run.outages[k]
    fixes = test.fixes.subset(test.fixes.t <= t_s + 1e-9)
    ins = test.ins.select(test.ins.t <= t_e + 1e-9)
    privileged = test.privileged and replace(
        test.privileged, outage_states=test.privileged.outage_states[: k + 1]
    )
    return replace(
        test,
        t=test.t[test.outage_index == k],
        ins=ins,
        fixes=fixes,
        imu=test.imu.span(-np.inf, t_e),
        outages=run.outages[: k + 1],
        privileged=privileged,
    )

"""Rerun recordings: one ``.rrd`` per run (scenario x seed), and the helpers that find and open it.

Everything is sent column-wise with ``send_columns`` on one ``time`` timeline (seconds since
the start of the run); positions are ENU metres from the run's origin. Entity tree::

    world                       ENU, z up (static view coordinates)
      reference                 truth: path (line strips) and its 1 Hz epochs (points)
      gnss                      the fixes of the training epochs (points)
      boundary                  the truth at the first scored epoch (a labelled point)
      methods/<name>            each estimate as a path (line strips): raw-ins over the whole
                                run (it is the free INS), every other method over the epochs
                                it estimates (the scored ones)
    errors/{east,north,up,norm} estimate - truth, m, at the scored epochs, one series per method
    split/scored                1 over scored epochs, 0 over training epochs (a step series)
    events                      a text marker where the scored span starts
    imu/{gyro,accel}            measured and true, body axes x y z (rad/s, m/s^2), as
                                block means at ~10 Hz

A path is sent as short pieces, each on the timeline at its last epoch, and the 3-D view shows
everything from the infinite past to the cursor: scrubbing the time draws the paths up to that
time. The default blueprint opens on that view, framed on the reference, beside the error plots.

Size: every row also carries a 16-byte row id and a time, so series of one kind share a row
(the methods in the error plots, measured and true in the IMU plots). A 3000 s run with the
eight shipped methods is about 3.6 MB, 3.1 MB of it the IMU.
"""

import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from matplotlib.colors import to_rgba

from ..sim.imu import ideal_imu
from ..store.atomic import atomic_path
from ..store.provenance import package_versions
from ..validation import InputError
from .declared import method_declarations
from .style import GNSS_COLOR, REFERENCE_COLOR, Look, at_scored, drawn_estimates

APPLICATION_ID = "insbench"
TIMELINE = "time"
IMU_DISPLAY_RATE_HZ = 10.0
PIECE_EPOCHS = 5  # epochs per line-strip piece: how finely a path grows as the cursor moves
AXES = ("east", "north", "up")
# Per-axis colours of the IMU plots; the measured series are drawn translucent over the true.
_XYZ_COLORS = ("#d62728", "#2ca02c", "#1f77b4")
_MEASURED_ALPHA = 0.45


def _rgba(color, alpha=1.0):
    """A matplotlib colour as the 8-bit RGBA rerun takes."""
    return np.round(np.array(to_rgba(color, alpha)) * 255).astype(np.uint8)


class _Columns:
    """Send helpers bound to one recording stream; every call is one ``send_columns``."""

    def __init__(self, rec):
        self.rec = rec

    def timed(self, entity, t, columns):
        self.rec.send_columns(entity, [rr.TimeColumn(TIMELINE, duration=t)], columns, strict=True)

    def static(self, entity, columns):
        self.rec.send_columns(entity, [], columns, strict=True)

    def path(self, entity, t, enu, color, width):
        """Positions (K, 3) at times t (K,) as pieces of PIECE_EPOCHS, each ending where the
        next starts so the line is unbroken; a piece is stamped with its last epoch."""
        enu = np.asarray(enu, dtype=np.float32)
        starts = np.arange(0, max(len(t) - 1, 1), PIECE_EPOCHS)
        ends = np.minimum(starts + PIECE_EPOCHS, len(t) - 1)
        strips = [enu[a : b + 1] for a, b in zip(starts, ends, strict=True)]
        self.timed(entity, t[ends], rr.LineStrips3D.columns(strips=strips))
        self.static(entity, rr.LineStrips3D.columns(colors=[color], radii=[-width]))

    def points(self, entity, t, enu, color, radius, labels=None):
        """One point per time (ui-point radius)."""
        self.timed(entity, t, rr.Points3D.columns(positions=enu, labels=labels))
        self.static(entity, rr.Points3D.columns(colors=[color], radii=[-radius]))

    def series(self, entity, t, values, names, colors, step=False):
        """Scalar series: values (n, k), one name and colour per column, k per row."""
        values = np.asarray(values, dtype=float).reshape(len(t), -1)
        k = values.shape[1]
        self.timed(entity, t, rr.Scalars.columns(scalars=values).partition(np.full(len(t), k)))
        # names and colours have one value per series, the interpolation mode one per row
        per_series = rr.SeriesLines.columns(names=names, colors=colors).partition([k])
        mode = rr.SeriesLines.columns(interpolation_mode=["StepAfter" if step else "Linear"])
        self.static(entity, [*per_series, *mode])


def _block_mean(t, x, factor):
    """Decimate samples by averaging complete blocks of ``factor``.

    An IMU sample is the mean over its interval (insbench.sim.imu.ImuData), so the block mean is
    exactly what an IMU at the lower rate would report; picking every n-th sample would alias.
    """
    n = len(t) // factor * factor
    return t[factor - 1 : n : factor], x[:n].reshape(-1, factor, x.shape[1]).mean(axis=1)


def _send_imu(cols, run):
    factor = max(1, int(round(run.meas.rate_hz / IMU_DISPLAY_RATE_HZ)))
    true = ideal_imu(run.traj)
    for sensor, unit in (("gyro", "rad/s"), ("accel", "m/s^2")):
        t, measured = _block_mean(run.meas.t, getattr(run.meas, sensor), factor)
        _, exact = _block_mean(true.t, getattr(true, sensor), factor)
        # Rounded to float32 precision (7 digits, far below any grade's noise): the zeroed
        # low bytes of each float64 compress, which keeps the IMU, the bulk of the file, small.
        values = np.hstack([measured, exact]).astype(np.float32).astype(float)
        cols.series(
            f"imu/{sensor}",
            t,
            values,
            [f"{kind} {axis} [{unit}]" for kind in ("measured", "true") for axis in "xyz"],
            [_rgba(c, _MEASURED_ALPHA) for c in _XYZ_COLORS] + [_rgba(c) for c in _XYZ_COLORS],
        )


def _send_positions(cols, run, results):
    t = run.epoch_t
    truth = run.epoch_truth_enu
    cols.static("world", rr.ViewCoordinates.columns(xyz=[rr.ViewCoordinates.RIGHT_HAND_Z_UP]))
    cols.path("world/reference", t, truth, _rgba(REFERENCE_COLOR), 2.5)
    cols.points("world/reference/epochs", t, truth, _rgba(REFERENCE_COLOR), 2.0)
    train = run.train_idx[run.fixes.available[run.train_idx]]
    cols.points("world/gnss", t[train], run.fixes.enu[train], _rgba(GNSS_COLOR), 2.5)
    ok = {m: r.enu for m, r in results.items() if r.status == "ok"}
    outage = run.scenario.rules.per_outage
    estimates = drawn_estimates(len(t), run.test_idx, run.ins.enu, ok, raw_is_free_ins=not outage)
    look = Look({m: method_declarations(m) for m in estimates})
    for name, (idx, enu) in estimates.items():
        color = _rgba(look.style(name)[0])
        cols.path(f"world/methods/{rr.escape_entity_path_part(name)}", t[idx], enu, color, 1.5)
    names = list(estimates)
    if not names:
        return
    err = np.stack([at_scored(*estimates[m], run.test_idx) for m in names], axis=2)
    err -= truth[run.test_idx][:, :, None]  # (M scored epochs, 3 axes, methods)
    t_err = t[run.test_idx]
    if outage:
        # A NaN at the first aided epoch after each outage: no line across the aided gap.
        after = np.setdiff1d(run.test_idx[np.r_[np.diff(run.test_idx) > 1, True]] + 1, [len(t)])
        t_err = np.r_[t_err, t[after]]
        err = np.concatenate([err, np.full((len(after), *err.shape[1:]), np.nan)])
        order = np.argsort(t_err, kind="stable")
        t_err, err = t_err[order], err[order]
    colors = [_rgba(look.style(m)[0]) for m in names]
    for axis, values in zip(AXES, np.moveaxis(err, 1, 0), strict=True):
        cols.series(f"errors/{axis}", t_err, values, names, colors)
    cols.series("errors/norm", t_err, np.linalg.norm(err, axis=1), names, colors)


def _send_split(cols, run):
    t = run.epoch_t
    scored = np.zeros(len(t))
    scored[run.test_idx] = 1.0
    # A step series needs only the epochs where the phase changes, and the last one.
    keep = np.flatnonzero(np.r_[True, np.diff(scored) != 0])
    keep = np.r_[keep, len(t) - 1] if keep[-1] != len(t) - 1 else keep
    cols.series(
        "split/scored", t[keep], scored[keep], ["scored epoch"], [_rgba("#444444")], step=True
    )
    if run.scenario.rules.per_outage:
        # The epoch before each outage's first: the last fix, where the coasting starts.
        first = run.test_idx[np.r_[True, np.diff(run.test_idx) > 1]]
        starts = first - 1
        labels = [f"outage {k}: {e - s:g} s" for k, (s, e) in enumerate(run.outages)]
        texts = [
            f"outage {k}: no GNSS for {e - s:g} s, t = {s:g} .. {e:g} s"
            for k, (s, e) in enumerate(run.outages)
        ]
    else:
        starts = run.test_idx[:1]
        labels = ["scored span starts"]
        texts = [f"scored span starts at t = {t[starts[0]]:g} s ({run.scenario.split} split)"]
    cols.points(
        "world/boundary", t[starts], run.epoch_truth_enu[starts], _rgba("black"), 6.0, labels=labels
    )
    cols.timed("events", t[starts], rr.TextLog.columns(text=texts))


def _send_properties(rec, run, results, spec, suite):
    sc = spec.scenario
    rec.send_recording_name(f"{spec.scenario_id} seed {spec.seed}")
    rec.send_property(
        "run",
        rr.AnyValues(
            suite=suite,
            scenario_id=spec.scenario_id,
            seed=int(spec.seed),
            protocol=sc.protocol,
            family=sc.family_label,
            grade=sc.grade,
            split=sc.reading,
            leaky=bool(sc.leaky),
            duration_s=float(run.scenario.duration_s),
            train_fraction=float(sc.train_fraction),
            # The fixes' reported sigma (median): the receiver's, simulated or recorded.
            gnss_sigma_h_m=float(np.median(run.fixes.sigma_enu[:, 0])),
            gnss_sigma_v_m=float(np.median(run.fixes.sigma_enu[:, 2])),
            truth=sc.truth,
            terms=list(sc.terms),
            t_first_scored_s=float(run.epoch_t[run.test_idx[0]]),
            outage_start_s=run.outages[:, 0].tolist(),
            outage_length_s=np.diff(run.outages, axis=1)[:, 0].tolist(),
        ),
    )
    names = list(results)
    rec.send_property(
        "methods",
        rr.AnyValues(
            name=names,
            status=[results[m].status for m in names],
            reference=[bool(results[m].reference) for m in names],
            rmse_3d_m=[float(results[m].metrics.get("rmse_3d", np.nan)) for m in names],
        ),
    )
    versions = {k: v or "not installed" for k, v in package_versions().items()}
    rec.send_property("versions", rr.AnyValues(**versions))


def _blueprint(run):
    truth = run.epoch_truth_enu
    centre = 0.5 * (truth.min(axis=0) + truth.max(axis=0))
    extent = max(float(np.ptp(truth, axis=0).max()), 100.0)
    t = run.epoch_t
    t0 = float(t[run.test_idx[0]])
    up_to_cursor = rrb.VisibleTimeRange(
        TIMELINE,
        start=rrb.TimeRangeBoundary.infinite(),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )
    # Framed on the reference: a free INS of a poor grade ends up thousands of km away and
    # would otherwise shrink the truth to a dot.
    eye = rrb.EyeControls3D(
        position=centre + extent * np.array([-0.6, -1.0, 0.8]), look_target=centre, eye_up=[0, 0, 1]
    )
    errors = [
        rrb.TimeSeriesView(origin=f"errors/{axis}", name=f"error {axis} (m)") for axis in AXES
    ]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(
                origin="world",
                name="trajectories (ENU, m)",
                time_ranges=up_to_cursor,
                eye_controls=eye,
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="errors/norm", name="3-D position error (m)"),
                rrb.Tabs(
                    *errors,
                    rrb.TimeSeriesView(origin="split", name="train / scored"),
                    rrb.TimeSeriesView(origin="imu/gyro", name="gyro (rad/s)"),
                    rrb.TimeSeriesView(origin="imu/accel", name="accel (m/s^2)"),
                    rrb.TextLogView(origin="events", name="events"),
                ),
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(
            timeline=TIMELINE,
            time_selection=rr.encodings.AbsoluteTimeRange(
                min=rr.TimeInt(seconds=t0), max=rr.TimeInt(seconds=float(t[-1]))
            ),
        ),
    )


def record_run(path, run, results, spec, suite=""):
    """Write the Rerun recording of one run.

    Parameters
    ----------
    path : pathlib.Path
        The ``.rrd`` to write (``recordings/<scenario_id>/<seed>.rrd``). Written to a
        temporary name and renamed on success, so a failure leaves no partial file.
    run : insbench.protocol.scenario.Run
        The realised run (truth, measured IMU, free INS, fixes, split).
    results : dict
        {method name: insbench.protocol.evaluate.MethodResult}; failed methods are listed in the
        recording's properties but have no entities.
    spec : insbench.harness.config.RunSpec
        The run's spec (scenario id, seed, scenario).
    suite : str
        Name of the suite the run belongs to (a recording property).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    path = Path(path)
    rec = rr.RecordingStream(
        application_id=APPLICATION_ID, recording_id=f"{spec.scenario_id}/seed-{spec.seed}"
    )
    try:
        # Into memory, then written here: rerun's file sink does not raise on a full disk (it
        # logs the error, or blocks), where this write raises the OSError that names the file.
        memory = rec.memory_recording()
        rec.send_blueprint(_blueprint(run), make_active=False, make_default=True)
        _send_properties(rec, run, results, spec, suite)
        cols = _Columns(rec)
        _send_positions(cols, run, results)
        _send_split(cols, run)
        _send_imu(cols, run)
        data = memory.drain_as_bytes()
    finally:
        rec.disconnect()
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return path


def _seed_order(p):
    return (0, int(p.stem)) if p.stem.isdigit() else (1, p.stem)


def find_recording(out_dir, scenario=None, seed=None):
    """The recording of one run in a results folder.

    Parameters
    ----------
    out_dir : path
        A suite's results folder (``results/<suite>/<id>``).
    scenario : str, optional
        A scenario id, or an unambiguous prefix of one; required where several are recorded.
    seed : int or str, optional
        Default: the lowest seed recorded for that scenario.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    InputError
        No recording matches, or no scenario is given and several are recorded; the message
        lists the recordings that exist (then a line per scenario, the command that views it).
    """
    root = Path(out_dir) / "recordings"
    found = {
        d.name: sorted(d.glob("*.rrd"), key=_seed_order)
        for d in sorted(root.glob("*"))
        if d.is_dir() and any(d.glob("*.rrd"))
    }
    listing = "; ".join(f"{s}: seeds {', '.join(p.stem for p in ps)}" for s, ps in found.items())
    if not found:
        raise InputError(
            f"RESULTS_DIR = {str(out_dir)!r}: no recordings under {root} "
            "(was the suite run with --no-record?)"
        )
    if scenario is None and len(found) > 1:
        view = f"python -m insbench view {shlex.quote(str(out_dir))} --scenario"
        raise InputError(
            f"--scenario = (not given): {len(found)} scenarios are recorded; view one of them "
            "with\n" + "\n".join(f"  {view} {sid}" for sid in found)
        )
    if scenario is None:
        sid = next(iter(found))
    else:
        matches = [s for s in found if s == scenario] or [
            s for s in found if s.startswith(scenario)
        ]
        if len(matches) != 1:
            why = "matches several scenarios" if matches else "matches no scenario"
            raise InputError(f"--scenario = {scenario!r}: {why}; recorded: {listing}")
        sid = matches[0]
    if seed is None:
        return found[sid][0]
    hit = [p for p in found[sid] if p.stem == str(seed)]
    if not hit:
        raise InputError(f"--seed = {seed!r}: not recorded for {sid}; recorded: {listing}")
    return hit[0]


def _rerun_executable():
    """The rerun CLI on PATH, else the one installed beside this Python (a venv not activated)."""
    beside = Path(sys.executable).parent / "rerun"
    return shutil.which("rerun") or (str(beside) if beside.is_file() else None)


def open_viewer(path):
    """Open a recording in the Rerun viewer if this machine can show one.

    Returns
    -------
    bool
        True if a viewer was started (detached); False without a display (neither DISPLAY nor
        WAYLAND_DISPLAY set) or without the ``rerun`` executable.
    """
    exe = _rerun_executable()
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or exe is None:
        return False
    # The viewer's analytics switch off when CI is set (re_analytics); insbench sends nothing.
    subprocess.Popen(
        [exe, str(path)],
        env={**os.environ, "CI": "1"},
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    return True

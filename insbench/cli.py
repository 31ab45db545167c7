"""Command line: a thin shell over the library (``python -m insbench --help``).

Each command imports its machinery inside its function, after the checks of its arguments
that need none of it: help, ``list`` and refused input then load no simulation kernels,
learning libraries or plotting, and answer at once.
"""

import argparse
import contextlib
import json
import os
import sys
import tempfile
import time
from dataclasses import fields
from pathlib import Path

from .learned.precision import PRECISIONS
from .protocol.scenario import Scenario
from .sim.seeding import MAX_SEED
from .validation import InputError, not_one_of, require_count, require_writable_dir

# More threads or workers than this only slow a CPU-bound run down.
_MAX_THREADS = 4 * (os.cpu_count() or 1)

# Scenario fields offered as options of `run`; their defaults and types come from Scenario.
_SCENARIO_HELP = {
    "protocol": "paper (one span without aiding after a training span) or outage (GNSS "
    "outages in an aided run)",
    "family": "trajectory family, or log:FOLDER (an imported log's route, simulated sensors)",
    "grade": "IMU grade (paper = Table 3; on recorded logs, the log's own)",
    "sensor": "the simulated IMU's errors: grade (its datasheet) or log (on family "
    "log:FOLDER, the log's own description of its IMU, run.toml [imu_errors]: the log's "
    "simulated twin); the filters assume the grade either way",
    "data": "imported log folders to run on, comma-separated (docs/data.md); seed k is log k",
    "duration_s": "seconds (default: 3000 for paper, 3600 for outage)",
    "split": "temporal (first part trains, rest scored) or interleaved (every other epoch "
    "trains: the paper's possible leaky reading, flagged)",
    "train_fraction": "share of the epochs that trains, in (0, 1)",
    "imu_rate_hz": "IMU rate",
    "position_rate_hz": "epoch rate",
    "gnss_sigma_h_m": "fix error, horizontal, m (1 sigma per axis)",
    "gnss_sigma_v_m": "fix error, vertical, m",
    "outage_s": "outage lengths, s, comma-separated, in rounds of a random order (outage protocol)",
    "convergence_s": "aided time before the first outage, s (outage protocol)",
    "aided_gap_s": "least aided time between outages, s (outage protocol)",
    "outage_jitter_s": "largest delay drawn for each outage's start, s (outage protocol)",
    "audit": "causality audit: every (each outage of each run, about half a prediction per "
    "outage), first-draw (every outage of a row's first training draw, one drawn outage of "
    "each other draw's) or one (one outage per run, drawn) (outage protocol)",
    "unmodelled": "sensor errors a filter does not model, comma-separated, or 'all': "
    "temperature, g_sensitivity, sf_nonlinearity, vibration (ground vehicles only)",
    "ideal": "what the simulator keeps ideal, comma-separated, 'all' or 'none': vehicle (the "
    "IMU is the vehicle: no lever arm, mounting, suspension, slip, wind or angle of attack), "
    "gnss (white fix noise of the true sigma), start (the true initial state) (default: all "
    "for paper, none for outage)",
    "turbulence": "aircraft: Dryden turbulence, none, light, moderate or severe",
    "gnss_corr_share": "share of the fix error's variance that is correlated (Gauss-Markov)",
    "gnss_corr_tau_s": "its correlation time, s",
    "gnss_outlier_rate": "share of fixes that are outliers",
    "gnss_outlier_m": "an outlier's size, m (1 sigma)",
    "initial_heading_sigma_deg": "heading error of the start, deg (1 sigma)",
}


class _Steps:
    """A command's progress lines, 'COMMAND [elapsed s] what it is doing', so a long step
    never sits silent: on stderr when it is a terminal (as git's progress; a log or a pipe
    keeps only the answer and its errors), none with --no-progress."""

    def __init__(self, command, args):
        self.on = not getattr(args, "no_progress", False) and sys.stderr.isatty()
        self.command, self.t0 = command, time.perf_counter()

    def __call__(self, text):
        if self.on:
            elapsed = time.perf_counter() - self.t0
            print(f"{self.command} [{elapsed:6.1f} s] {text}", file=sys.stderr, flush=True)


def _cmd_check(args):
    from .selfcheck import format_report, run_checks

    report = run_checks(step=_Steps("check", args))
    print(json.dumps(report, indent=2) if args.json else format_report(report))
    return 0 if all(report["passed"].values()) else 1


def _scenario_from_args(args):
    """The Scenario of `run`'s options; an option given that it would not read is refused."""
    # Only the options given are in args (argparse.SUPPRESS): the rest are Scenario's defaults.
    given = {name: getattr(args, name) for name in _SCENARIO_HELP if hasattr(args, name)}
    try:
        scenario = Scenario(**given)
    except InputError as exc:  # "field = value: why": the field as the option that set it
        field, sep, rest = str(exc).partition(" = ")
        raise InputError(f"{_flag(field)} = {rest}" if sep and field in given else exc) from None
    unread = scenario.unread()
    ignored = sorted(given.keys() & unread.keys())
    if ignored:
        name = ignored[0]
        raise InputError(f"{_flag(name)} = {given[name]!r}: {unread[name]}")
    return scenario


def _flag(name):
    """The option of `run` that sets the Scenario field ``name``."""
    return f"--{name.replace('_', '-')}"


def _cmd_run(args):
    from .harness.config import pinned_name
    from .protocol.facts import method_facts
    from .protocol.registry import require_method
    from .protocol.scenario import build_run

    require_count("--seed", args.seed, 0, maximum=MAX_SEED)
    require_count("--threads", args.threads, 1, "torch threads", maximum=_MAX_THREADS)
    names = [require_method("--method", m.strip()) for m in args.method.split(",") if m.strip()]
    params = {}
    for name in names:
        pin = pinned_name(name)
        if args.precision and pin in method_facts(name).parameters:
            params[name] = {pin: args.precision}
    if args.precision and not params:
        raise InputError(
            f"--precision = {args.precision!r}: no method of --method trains a network "
            f"({', '.join(names)}); it sets a learned method's training precision"
        )
    scenario = _scenario_from_args(args)
    for name in names:
        offered = method_facts(name).protocols
        if scenario.protocol not in offered:
            raise InputError(
                f"--method {name}: has no reading in protocol "
                f"{scenario.protocol!r}; it runs in {', '.join(offered)}"
            )
    from .protocol import confine
    from .protocol.api import NotApplicable
    from .protocol.evaluate import evaluate

    confine.settle(args.sandbox, salted=False)

    step = _Steps("run", args)
    step(f"building seed {args.seed}'s run ({'its log' if scenario.data else 'simulating'})")
    try:
        run = build_run(scenario, args.seed)
    except NotApplicable as exc:  # a recorded log the protocol cannot use as set
        raise InputError(str(exc)) from None
    order = {name: k for k, name in enumerate(names, 1)}

    def starting(name):
        what = "trains and predicts" if method_facts(name).learns else "predicts"
        step(f"{order[name]}/{len(names)} {name} {what}")

    def done(result):
        step(f"{order[result.method]}/{len(names)} {result.method}: {result.status}")

    results = evaluate(
        run, names, n_threads=args.threads, params=params, starting=starting, done=done
    )
    if args.json:
        out = {
            name: {
                "status": r.status,
                "leaky": scenario.leaky,
                "reference": r.reference,
                "n_params": r.n_params,
                **r.metrics,
                **({"outages": r.outage_metrics} if r.outage_metrics else {}),
                **r.timing,
                **({"error": r.error} if r.error else {}),
            }
            for name, r in results.items()
        }
        print(json.dumps(out, indent=2))
    else:
        print(_run_table(scenario, args.seed, results))
    return 0 if all(r.status in ("ok", "skipped") for r in results.values()) else 1


def _run_table(scenario, seed, results):
    head = (
        f"{scenario.protocol} protocol, {scenario.family_label}/{scenario.grade}, "
        f"{scenario.span_s:g} s, {scenario.reading}{' (LEAKY)' if scenario.leaky else ''}, "
        f"seed {seed}"
    )
    heads, note = scenario.rules.table_heads(scenario)
    head += f"\n{note}" if note else ""
    lines = [head, f"{'method':<27}" + "".join(f"{c:>12}" for c in heads) + f"{'fit s':>9}"]
    for name, r in results.items():
        if r.status != "ok":
            lines.append(f"{name:<27}{r.status.upper()}: {r.error.strip().splitlines()[-1]}")
            continue
        values = scenario.rules.table_row(scenario, r)
        row = "".join(f"{v:>12.4g}" for v in values)
        tag = " (reference)" if r.reference else ""
        lines.append(f"{name:<27}{row}{r.timing['fit_s']:>9.2f}{tag}")
    return "\n".join(lines)


def _cmd_list(args):
    import textwrap

    from .protocol.facts import instance_facts, method_facts
    from .protocol.registry import available_methods
    from .sim.grades import GRADES
    from .sim.trajectory import FAMILIES

    show_all = not (args.methods or args.grades or args.families or args.suites)
    refused = []
    if args.methods or show_all:
        print("methods (name, learned parameters at default settings; what it is):")
        names = available_methods()
        width = max(map(len, names)) + 2
        for name in names:
            try:
                # First: the one process that answers a plugin's instance answers its facts.
                n_params = instance_facts(name, {}, 0).n_params
                m = method_facts(name)
            except Exception as exc:  # a bad plugin: the rest are listed, it is one line
                why = f"cannot load it ({type(exc).__name__}: {exc})"
                refused.append(str(exc) if isinstance(exc, InputError) else f"{name!r}: {why}")
                continue
            tags = ["reference"] if m.reference else []
            tags += [] if len(m.protocols) > 1 else [f"{m.protocols[0]} protocol only"]
            print(f"  {name:<{width}}{n_params:>12,}  {', '.join(tags)}".rstrip())
            if m.description:
                print(
                    textwrap.fill(
                        m.description, 96, initial_indent=" " * 6, subsequent_indent=" " * 6
                    )
                )
    if args.grades or show_all:
        print("grades:")
        for g in GRADES.values():
            print(f"  {g.name:<18}{g.source}")
    if args.families or show_all:
        print(
            "trajectory families:",
            ", ".join(FAMILIES),
            "(or log:FOLDER, an imported log's "
            "route; data = [...] runs on recorded logs: docs/data.md)",
        )
    if args.suites or show_all:
        from .harness.config import available_suites

        print("suites:", ", ".join(available_suites()))
    for line in refused:
        print(f"insbench: error: {line}", file=sys.stderr)
    return 2 if refused else 0


def _cmd_suite(args):
    from .harness.config import MAX_SEEDS, load_suite, method_timeout
    from .protocol import confine

    methods = [m.strip() for m in args.methods.split(",")] if args.methods else None
    if args.seeds is not None:
        require_count("--seeds", args.seeds, 1, maximum=MAX_SEEDS)
    if args.jobs is not None:
        require_count("--jobs", args.jobs, 1, "parallel workers", maximum=_MAX_THREADS)
    require_writable_dir("--out", args.out)
    if args.scheduler is not None and args.scheduler != "local" and "://" not in args.scheduler:
        raise InputError(
            f"--scheduler = {args.scheduler!r}: allowed are 'local' or a Dask scheduler address "
            "such as tcp://host:8786"
        )
    if args.method_timeout_s is not None:
        method_timeout("--method-timeout-s", args.method_timeout_s)
    # Before the suite is read: a plugin's facts are asked in the sandbox asked for.
    confine.use(args.sandbox, [Path(args.out).resolve(), *_salt_file(args)])
    from .harness.logs import data_folder

    # A dry run's imports go to a scratch folder: it writes nothing that stays.
    scratch = (
        tempfile.TemporaryDirectory(prefix="insbench-logs-")
        if args.dry_run
        else contextlib.nullcontext()
    )
    with scratch as folder:
        logs = (data_folder(args.data), Path(args.out) / "logs", _Steps("suite", args), folder)
        suite = load_suite(
            args.name,
            seeds=args.seeds,
            methods=methods,
            salt=_salt(args),
            precision=args.precision,
            logs=logs,
        )
        if args.dry_run:
            return _dry_run(suite, args)
    from .harness.plan import results_dir
    from .harness.runner import Interrupted, Stopped, run_suite
    from .outputs.leaderboard import format_board

    out = results_dir(suite, args.out)
    n_runs = len(suite.expand())
    print(f"suite {suite.name}: {n_runs} runs ({len(suite.seeds)} seeds) -> {out}", flush=True)
    try:
        outcome = run_suite(
            suite,
            out_root=args.out,
            jobs=args.jobs,
            scheduler=args.scheduler,
            fresh=args.fresh,
            record=not args.no_record,
            progress=not args.no_progress,
            method_timeout_s=args.method_timeout_s,
            wait_lock=args.wait,
            sandbox=args.sandbox,
            hidden=_salt_file(args),
        )
    except Interrupted as exc:
        print(f"insbench: {exc}", file=sys.stderr)
        return 130
    except Stopped as exc:
        print(f"insbench: error: {exc}", file=sys.stderr)
        return 2
    import pandas as pd

    print(format_board(pd.read_csv(outcome.out_dir / "leaderboard.csv")))
    print(
        f"\n{outcome.jobs_run} runs computed, {outcome.jobs_skipped} reused, "
        f"{len(outcome.failed)} method results failed, {outcome.wall_s:.1f} s"
    )
    if any(outcome.models.values()):
        folder = outcome.out_dir / "models"
        size = sum(f.stat().st_size for f in folder.rglob("*") if f.is_file())
        print(
            f"models: {outcome.models['trained']} trained, and {outcome.models['reused']} results "
            "used a stored one (a scenario's models serve all its seeds); "
            f"{folder} holds {size / 1e6:.0f} MB, kept so that a rerun or more seeds train "
            "nothing (delete it to free the space)"
        )
    for reason, n in sorted(outcome.recomputed.items()):
        print(f"{n} results recomputed: {reason}")
    print(f"leaderboard: {outcome.out_dir / 'leaderboard.csv'}")
    print(f"report:      {outcome.out_dir / 'report.md'}")
    for sid, seed, tb in outcome.record_errors:
        print(f"recording failed for {sid} seed {seed}: {tb.strip().splitlines()[-1]}")
    for sid, seed, method in outcome.failed:
        print(
            f"FAILED: {method} on {sid} seed {seed} (traceback in runs/{sid}/{seed}/{method}.json)"
        )
    return 1 if outcome.failed else 0


def _salt_file(args):
    """[the --salt-file's path], or []: a path no sandbox may show."""
    return [Path(args.salt_file).resolve()] if args.salt_file else []


SALT_VARIABLE = "INSBENCH_SALT"


def _salt(args):
    """The salt from --salt-file or $INSBENCH_SALT (never the command line, which every
    process can read); the variable is removed from this process's environment, so no worker
    or method process inherits it."""
    if args.salt is not None:
        raise InputError(
            "--salt = (not echoed): a salt on the command line is readable by every process "
            f"(ps, /proc/<pid>/cmdline); put it in ${SALT_VARIABLE} or in a file given with "
            "--salt-file"
        )
    from_env = os.environ.pop(SALT_VARIABLE, None)
    if args.salt_file is None:
        return from_env or None
    try:
        salt = Path(args.salt_file).read_text(encoding="utf-8").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"--salt-file = {args.salt_file!r}: cannot read it ({exc})") from None
    if not salt:
        raise InputError(f"--salt-file = {args.salt_file!r}: the file is empty")
    return salt


DRY_RUN_WORKERS = (2, 4, 8, 16, 32, 64)  # Dask cluster sizes the estimate is shown for


def _dry_run(suite, args):
    """Print what `suite` would compute and how long it should take; write nothing."""
    from .harness.cost import format_duration, speed_line
    from .harness.plan import plan_suite, power_lines

    plan = plan_suite(suite, args.out, args.jobs, args.fresh, record=not args.no_record)
    n_methods = sum(len(m) for _, m in plan.jobs)
    print(
        f"suite {suite.name}: {len(plan.specs)} runs ({len(suite.seeds)} seeds, "
        f"{len(suite.scenarios)} scenarios) -> {plan.out_dir}"
    )
    print(
        f"to compute: {len(plan.jobs)} runs ({n_methods} method results), "
        f"{len(plan.specs) - len(plan.jobs)} finished; {plan.n_models} scenario(s) train "
        "their cross-trained models"
    )
    print(suite.draws_line())
    for line in power_lines(suite):
        print(line)
    if plan.jobs:  # a finished suite has no time to estimate
        print(f"estimated work: {format_duration(plan.work_s)} of one worker, by the cost table")
        print(speed_line(plan.speed, suite.precisions))
        print(
            f"estimated wall time here, {plan.n_workers} workers (--jobs): "
            f"{format_duration(plan.wall_s())}"
        )
        print("on N Dask workers (one thread each, as fast as this machine's cores):")
        for n in DRY_RUN_WORKERS:
            print(f"  {n:>3} workers: {format_duration(plan.wall_s(n))}")
    if plan.unknown_costs:
        print(
            "not in the cost table, costed as the median method: " + ", ".join(plan.unknown_costs)
        )
    print("dry run: nothing was computed or written to the results folder")
    return 0


def _results_arg(path):
    out = Path(path)
    if not (out / "leaderboard.csv").is_file():
        raise InputError(
            f"RESULTS_DIR = {str(path)!r}: no leaderboard.csv there; give the folder "
            "a suite printed (results/<suite>/<id>)"
        )
    return out


def _cmd_report(args):
    results = _results_arg(args.results_dir)
    from .outputs.report import write_report

    step = _Steps("report", args)
    step("tables, statistics and figures")
    print(write_report(results))
    if args.html:
        from .outputs.site import write_site

        step("the site: pages, figures and the recordings' links")
        print(write_site(results))
    step("done")
    return 0


def _cmd_view(args):
    import shlex

    results = _results_arg(args.results_dir)
    from .outputs.recording import find_recording, open_viewer

    path = find_recording(results, args.scenario, args.seed)
    print(path)
    print(f"open it with: rerun {shlex.quote(str(path))}")
    if open_viewer(path):
        print("viewer started")
    return 0


def _cmd_export(args):
    from .outputs.export import export_results

    out = export_results(args.results_dir, out_dir=args.out, formats=args.format)
    print(f"exported {out.n_runs} runs ({len(out.files)} files) -> {out.out_dir}")
    for sid, seed, method, n in out.dropped:
        print(
            f"{method} on {sid} seed {seed}: {n} scored epochs without a finite position left out"
        )
    print(f"layout, frame and epochs: {out.out_dir / 'README.txt'}")
    return 0


def _cmd_import(args):
    from .data.importers import import_log

    options = dict(_option(text) for text in args.option or ())
    step = _Steps("import", args)
    step(f"reading and checking {args.format} from {args.src}")
    info = import_log(args.format, args.src, args.dst, args.table_format, args.overwrite, **options)
    flags = [
        name
        for name in ("reference_independent", "gnss_in_reference", "gnss_synthetic")
        if getattr(info, name)
    ]
    print(
        f"{info.source}: {info.duration_s:.6g} s, {info.vehicle}, grade {info.grade} -> {args.dst}"
    )
    kind = "independent" if info.reference_independent else "NOT independent"
    print(
        f"reference: {kind} of the IMU, accuracy {info.reference_sigma_m:g} m; flags: "
        f"{', '.join(flags) or '-'}"
    )
    for warning in info.warnings:
        print(f"warning: {warning}")
    step("done")
    return 0


def _option(text):
    """KEY=VALUE of an importer's option; numbers and true/false as such."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise InputError(f"--option {text!r}: must be KEY=VALUE")
    for kind in (int, float):
        try:
            return key, kind(value)
        except ValueError:
            pass
    return key, {"true": True, "false": False}.get(value.lower(), value)


def _folders(text):
    """A comma-separated list of folders, as a tuple."""
    return tuple(part for part in text.split(",") if part)


def _numbers(text):
    """A comma-separated list of numbers, as a tuple of floats."""
    try:
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: not a comma-separated list of numbers"
        ) from None


def _names(text):
    """'all', or a comma-separated list of names as a tuple."""
    return (
        "all" if text.strip() == "all" else tuple(x.strip() for x in text.split(",") if x.strip())
    )


def _ideal(text):
    """'all' (True), 'none' (False), or a comma-separated list of realism terms."""
    return {"all": True, "none": False}.get(text.strip(), _names(text))


def _one_of(allowed, metavar=None):
    """An option's ``type`` and ``metavar`` (by default {a,b}, as argparse shows ``choices``) for
    the closed set ``allowed``, in place of ``choices``: a value outside it is refused with the
    closest values (not_one_of)."""

    def check(text):
        if text not in allowed:
            raise argparse.ArgumentTypeError(f"{text!r}: {not_one_of(text, allowed)}")
        return text

    return {"type": check, "metavar": metavar or "{" + ",".join(allowed) + "}"}


def _add_scenario_args(p):
    for f in fields(Scenario):
        if f.name in _SCENARIO_HELP:
            if f.name == "unmodelled":
                kind, shown = _names, "none"
            elif f.name == "ideal":
                kind, shown = _ideal, ""
            elif f.name == "grade":
                kind, shown = str, "paper"
            elif f.name == "data":
                kind, shown = _folders, ""
            elif isinstance(f.default, tuple):
                kind, shown = _numbers, ",".join(f"{x:g}" for x in f.default)
            elif isinstance(f.default, float) or f.default is None:
                kind, shown = float, f"{f.default:g}" if f.default is not None else ""
            else:
                kind, shown = type(f.default), f.default
            p.add_argument(
                _flag(f.name),
                type=kind,
                default=argparse.SUPPRESS,
                help=_SCENARIO_HELP[f.name] + (f" (default {shown})" if shown != "" else ""),
            )


def _add_sandbox_arg(p):
    p.add_argument(
        "--sandbox",
        **_one_of(("auto", "bwrap", "process")),
        default="auto",
        help="where each method's code runs: 'bwrap', an operating-system sandbox (bubblewrap) "
        "that sees the Python environment and its own episode only, no results folder, salt, "
        "other process or network; 'process', a process of its own only; 'auto' (default): "
        "bwrap where it works, else process with a warning; a salted suite refuses that "
        "fallback unless told 'process' (docs/running.md, 'The sandbox')",
    )


def _add_precision_arg(p):
    p.add_argument(
        "--precision",
        **_one_of(PRECISIONS),
        help="training precision of every learned method that has one, replacing its setting "
        "(default: each method's, 'auto': bfloat16 only on a CPU that runs it natively, AMX "
        "or AVX512-BF16, and for the methods shown unchanged by it; float32 elsewhere); "
        "results are keyed on the precision that trained them",
    )


def _add_progress_arg(p):
    p.add_argument(
        "--no-progress",
        action="store_true",
        help="no progress lines (what it is doing, with the elapsed time; shown on stderr "
        "when it is a terminal)",
    )


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (the same form as every other bad input), exit 2."""

    def error(self, message):
        self.exit(2, f"insbench: error: {self.prog}: {message} (see --help)\n")


def build_parser():
    parser = _Parser(
        prog="python -m insbench",
        description="insbench: does a learned corrector of INS errors beat a Kalman filter? "
        "Simulate a MEMS strapdown INS, run methods on seeded scenarios, rank them.",
    )
    sub = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=_Parser
    )
    p = sub.add_parser(
        "check",
        help="verify the simulator on this machine",
        description="Verify the simulator: error-free round trip per trajectory family "
        "(3000 s at 100 Hz, must stay under 1 cm), sign conventions of a resting IMU (+g up, "
        "earth rate), Allan deviation at 1 s of each grade's noise against its density "
        "(within 10 %), and strapdown throughput; then the CPU: its capability and native "
        "bfloat16 units, a training step in float32 and in bfloat16, and the training precision "
        "'auto' resolves to here. Exit 1 if a check fails.",
    )
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    _add_progress_arg(p)
    p.set_defaults(func=_cmd_check)

    p = sub.add_parser(
        "run",
        help="one run: methods on one scenario and seed",
        description="Simulate one run and score the given methods on it: the paper protocol's "
        "scored span (the free INS of the same run gives improvement_vs_raw_pct), or, with "
        "--protocol outage, every GNSS outage of an aided run (the table shows the median "
        "horizontal error at the outage end per outage length).",
    )
    p.add_argument("--method", required=True, help="method name, or several separated by commas")
    p.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    p.add_argument("--threads", type=int, default=1, help="threads for learned methods")
    p.add_argument("--json", action="store_true", help="one JSON object per method on stdout")
    _add_precision_arg(p)
    _add_sandbox_arg(p)
    _add_progress_arg(p)
    _add_scenario_args(p)
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser(
        "suite",
        help="run a benchmark suite and write the leaderboard and report",
        description="Run every scenario x seed x method of a suite (suites/NAME.toml in the "
        "working directory, then the packaged copy, or a path), in parallel, and write "
        "runs.csv, leaderboard.csv, report.md, figures and one Rerun recording per run under "
        "OUT/<suite>/<id>/. Finished results are reused, so an interrupted suite resumes. "
        "Exit 1 if any run failed, 2 on a bad suite file.",
    )
    p.add_argument("name", help="suite name (smoke, paper, full) or path to a .toml file")
    p.add_argument("--seeds", type=int, help="number of seeds (0..N-1), overriding the suite")
    p.add_argument("--jobs", type=int, help="parallel workers (default: number of cores)")
    p.add_argument(
        "--scheduler",
        help="'local' for a Dask LocalCluster on 127.0.0.1, or a Dask scheduler address "
        "(tcp://host:8786); default: local processes",
    )
    p.add_argument("--out", default="results", help="results root (default ./results)")
    from .harness.logs import DATA_VARIABLE

    p.add_argument(
        "--data",
        metavar="DIR",
        help="folder holding the recordings a suite's [logs] names (suite real: broad/, "
        "katwijk-rover/, cpet-rover-run3/, ...); they are imported once into OUT/logs/ "
        f"(default ${DATA_VARIABLE}, else ../shared/data)",
    )
    p.add_argument("--methods", help="comma-separated methods replacing the suite's")
    p.add_argument(
        "--fresh",
        action="store_true",
        help="recompute finished results and retrain the stored models",
    )
    p.add_argument("--salt", help=argparse.SUPPRESS)  # refused with the way to give one
    p.add_argument(
        "--salt-file",
        metavar="FILE",
        help="file holding a secret mixed into the seed tree, so no method can rebuild a run "
        f"from what it receives (overrides the suite's 'salt'; or set ${SALT_VARIABLE}); "
        "never on the command line, which every process can read. Use a long random string, "
        "e.g. openssl rand -hex 16 > salt.txt; the same salt reproduces the suite",
    )
    p.add_argument(
        "--method-timeout-s",
        type=float,
        metavar="S",
        help="wall seconds any method may take on one run, then it is stopped and recorded as "
        "'timeout' (default: the suite's method_timeout_s, else 10x the cost model's estimate "
        "of the method there, at least 10 min)",
    )
    p.add_argument(
        "--wait",
        action="store_true",
        help="if another suite is writing the same results folder, wait for it instead of refusing",
    )
    _add_precision_arg(p)
    _add_sandbox_arg(p)
    p.add_argument("--no-record", action="store_true", help="skip the Rerun recordings")
    _add_progress_arg(p)
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="print the runs to compute and the cost model's time estimate (here with --jobs, "
        "and on 2-64 Dask workers), then stop: nothing is computed or written",
    )
    p.set_defaults(func=_cmd_suite)

    p = sub.add_parser(
        "report",
        help="(re)write report.md and figures of a results folder",
        description="Write report.md and figures/*.png from a suite's results folder.",
    )
    p.add_argument("results_dir", metavar="RESULTS_DIR")
    p.add_argument(
        "--html",
        action="store_true",
        help="also write RESULTS_DIR/site/: index.html with the leaderboards (sortable, "
        "filterable by family, grade, unmodelled errors, outage length and role), the figures, "
        "links to each run's Rerun recording and a page per method; it opens offline (no "
        "network request), also from a copy of the folder",
    )
    _add_progress_arg(p)
    p.set_defaults(func=_cmd_report)

    p = sub.add_parser(
        "view",
        help="locate (and open) a run's Rerun recording",
        description="Print the path of a run's .rrd and the command that opens it; start the "
        "viewer when a display exists.",
    )
    p.add_argument("results_dir", metavar="RESULTS_DIR")
    p.add_argument(
        "--scenario", help="scenario id (folder under recordings/), needed if several are recorded"
    )
    p.add_argument("--seed", type=int, help="seed")
    p.set_defaults(func=_cmd_view)

    p = sub.add_parser(
        "export",
        help="write the reference and estimated trajectories as TUM and KITTI files",
        description="Write each run's reference (the truth) and each method's estimate as "
        "trajectory files that evo and other odometry tools read: TUM (timestamp tx ty tz qx qy "
        "qz qw) under OUT/<scenario id>/<seed>/tum/, KITTI (3x4 [R|t] per line, with "
        "times.txt) under OUT/<scenario id>/<seed>/kitti/. Positions are ENU metres at the "
        "run's scored epochs, those rmse_3d is computed over, so evo's APE without alignment "
        "equals rmse_3d; the orientation is not stored and written as the identity. "
        "OUT/README.txt describes the files.",
    )
    p.add_argument("results_dir", metavar="RESULTS_DIR", help="a suite's results folder")
    p.add_argument("--out", help="export folder (default RESULTS_DIR/export)")
    p.add_argument(
        "--format", default="tum,kitti", help="tum, kitti or both, comma-separated (default both)"
    )
    p.set_defaults(func=_cmd_export)

    from .data.importers import FORMATS

    p = sub.add_parser(
        "import",
        help=f"import a recorded log ({', '.join(FORMATS)}) as a native log folder",
        description="Read a recorded run in one of the field's formats, convert its frames, "
        "units and time base to insbench's, check it (time stamps, gaps, units, NaN), and write "
        "it as a native log folder (run.toml and Parquet tables; docs/data.md) that a suite's "
        "scenarios name with data = [...]. Nothing is written unless every check passes. "
        "Formats: " + "; ".join(f"{k}: {what}" for k, (_, what) in FORMATS.items()) + ".",
    )
    p.add_argument("format", **_one_of(tuple(FORMATS), "FORMAT"), help=", ".join(FORMATS))
    p.add_argument("src", metavar="SRC", help="the recording: a folder or file in that format")
    p.add_argument("dst", metavar="DST", help="the log folder to write (must not exist)")
    p.add_argument(
        "--table-format",
        **_one_of(("parquet", "csv")),
        default="parquet",
        help="table files (default parquet)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing DST")
    p.add_argument(
        "--option",
        action="append",
        metavar="KEY=VALUE",
        help="an importer's option, e.g. gyro=uncalibrated (comma2k19), "
        "gnss_sigma_h_m=2.5 (KITTI, EuRoC); repeatable",
    )
    _add_progress_arg(p)
    p.set_defaults(func=_cmd_import)

    p = sub.add_parser("list", help="methods, grades, families and suites")
    p.add_argument("--methods", action="store_true", help="methods with parameter counts")
    p.add_argument("--grades", action="store_true")
    p.add_argument("--families", action="store_true")
    p.add_argument("--suites", action="store_true")
    p.set_defaults(func=_cmd_list)
    return parser


def main(argv=None):
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad option (2), already printed
        return exc.code
    try:
        return args.func(args)
    except InputError as exc:
        print(f"insbench: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # before or after a suite's runs (run_suite says what it kept)
        print("insbench: interrupted", file=sys.stderr)
        return 130

"""Start-up latency of the command line: help, listings and refused input.

    python benchmarks/cli_latency.py [--repeats 5]

Runs each command as a new ``python -m insbench`` process in an empty temporary folder and
prints the median wall time of the repeats, the exit code and the heavy modules the command
imported (from one more run). These commands do no work, so their time is the interpreter's
start and the imports: they should answer in well under a second.
"""

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# A suite file whose one mistake is a misspelt scenario key.
BAD_SUITE = """[suite]
name = "bad"
[[scenario]]
familly = "land"
methods = ["ekf"]
"""

# Imports that take a second or so each on a 2-core machine.
HEAVY = (
    "torch",
    "numba",
    "scipy.signal",
    "scipy.stats",
    "sklearn",
    "filterpy",
    "dask",
    "pandas",
    "matplotlib",
    "rerun",
)
# Runs the command line as `python -m insbench` does, then names the heavy modules it loaded.
CHILD = """import runpy, sys
sys.argv = ["insbench", *{args!r}]
try:
    runpy.run_module("insbench", run_name="__main__", alter_sys=True)
finally:
    print("heavy:", *[m for m in {heavy!r} if m in sys.modules], file=sys.stderr)
"""

COMMANDS = {
    "--help": ["--help"],
    "check --help": ["check", "--help"],
    "run --help": ["run", "--help"],
    "suite --help": ["suite", "--help"],
    "list": ["list"],
    "suite smoke --dry-run": ["suite", "smoke", "--dry-run"],
    "suite nosuchsuite --dry-run": ["suite", "nosuchsuite", "--dry-run"],
    "suite bad.toml --dry-run (bad key)": ["suite", "bad.toml", "--dry-run"],
    "suite smoke --jobs 0": ["suite", "smoke", "--jobs", "0"],
    "run --method nope": ["run", "--method", "nope"],
    "run --method ekf --grade navy": ["run", "--method", "ekf", "--grade", "navy"],
    "run --method ekf --family boat": ["run", "--method", "ekf", "--family", "boat"],
    "run --method ekf --seed -1": ["run", "--method", "ekf", "--seed", "-1"],
    "run --method ekf --duration-s abc": ["run", "--method", "ekf", "--duration-s", "abc"],
}


def time_command(args, cwd, repeats):
    """Median wall time, s, of ``python -m insbench args`` over the repeats, and its exit code.

    Parameters
    ----------
    args : list of str
        The command line after ``python -m insbench``.
    cwd : Path
        Folder the processes run in.
    repeats : int
        Processes to time.

    Returns
    -------
    median_s : float
    returncode : int
        Of the last process.
    """
    env = {**os.environ, "RERUN_ANALYTICS": "0", "RERUN_DISABLE_ANALYTICS": "1"}
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        out = subprocess.run(
            [sys.executable, "-m", "insbench", *args],
            cwd=cwd,
            env=env,
            capture_output=True,
            text=True,
        )
        times.append(time.perf_counter() - start)
    return statistics.median(times), out.returncode


def heavy_imports(args, cwd):
    """The HEAVY modules ``python -m insbench args`` imports, space-separated, or "none"."""
    out = subprocess.run(
        [sys.executable, "-c", CHILD.format(args=args, heavy=HEAVY)],
        cwd=cwd,
        capture_output=True,
        text=True,
    )
    line = [x for x in out.stderr.splitlines() if x.startswith("heavy:")][-1]
    return line.removeprefix("heavy:").strip() or "none"


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        cwd = Path(folder)
        (cwd / "bad.toml").write_text(BAD_SUITE)
        time_command(["--help"], cwd, 1)  # warm the file cache: the first run reads from disk
        floor = statistics.median(_python_start() for _ in range(args.repeats))
        print(f"median of {args.repeats} runs per command; python -c pass takes {floor:.2f} s")
        print(f"{'command':<40}{'median s':>10}{'exit':>6}  heavy imports")
        for name, argv in COMMANDS.items():
            median, code = time_command(argv, cwd, args.repeats)
            print(f"{name:<40}{median:>10.2f}{code:>6}  {heavy_imports(argv, cwd)}")


def _python_start():
    """Wall time, s, of a bare interpreter: the floor under every command."""
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    return time.perf_counter() - start


if __name__ == "__main__":
    main()

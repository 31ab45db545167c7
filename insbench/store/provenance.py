"""Provenance of a suite's results: the hash of the code that computed them, the package
versions, the git commit and the machine, and where the time went."""

import functools
import hashlib
import importlib.util
import os
import platform
import subprocess
from datetime import datetime, timezone
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from .lock import FOLDER_LOCK

PACKAGES = (
    "insbench",
    "numpy",
    "numba",
    "torch",
    "filterpy",
    "rerun-sdk",
    "pandas",
    "scipy",
    "scikit-learn",
)


# What no stored result depends on: the presentation layer (tables, statistics, report, site,
# recordings are rebuilt from the stored results by the code that reads them) and the command
# line (a suite's runs are keyed on the suite, not on how it was typed). A change there keeps
# the finished results.
PRESENTATION = ("insbench/outputs/", "insbench/cli.py", "insbench/__main__.py")


def source_hash(roots, exclude=()):
    """SHA-256 (16 hex digits) of the Python sources under roots, {name: folder}: every ``.py``
    file by its path under the name and its bytes, so a change to any file changes it; files
    whose path starts with one of ``exclude`` are left out."""
    files = {}
    for name, folder in roots.items():
        for path in Path(folder).rglob("*.py"):
            key = f"{name}/{path.relative_to(folder).as_posix()}"
            if not key.startswith(tuple(exclude)):
                files[key] = path
    return _files_hash(files)


@functools.cache
def code_hash():
    """The hash of the insbench code this process computes results with (insbench/ and its
    baselines, but not PRESENTATION): every stored result and trained model is keyed on it, so
    a change to the code is never served a stale number. The version string alone would not
    do: it stays put between commits."""
    import insbench

    # The baselines' folder without importing the methods' package (a layer above this one).
    baselines = importlib.util.find_spec("insbench.baselines").submodule_search_locations
    return source_hash(
        {"insbench": Path(insbench.__file__).parent, "insbench/baselines": next(iter(baselines))},
        PRESENTATION,
    )


@functools.cache
def method_code_hash(name):
    """The hash of the code a method comes from, beside insbench's own (``code_hash``): every
    file its distribution installed (``distribution_files``), or, for a distribution without
    a record of them, its whole top-level package (or its single module), found without
    importing it; None for insbench's methods (``code_hash`` covers them) and a method without
    a source file."""
    from ..protocol.registry import method_distribution, method_module

    top = (method_module(name) or "").split(".")[0]
    if not top or top == "insbench":
        return None
    dist = method_distribution(name)
    if dist is not None and (files := distribution_files(dist)):
        return _files_hash(files)
    try:
        spec = importlib.util.find_spec(top)
    except (ImportError, ValueError):
        spec = None
    if spec is None:
        return None
    if spec.submodule_search_locations:
        return _files_hash(_tree(top, next(iter(spec.submodule_search_locations))))
    if spec.origin and spec.origin.endswith(".py"):
        return _files_hash({Path(spec.origin).name: Path(spec.origin)})
    return None


def distribution_files(dist):
    """{name: path} of what a distribution consists of: for an editable install (pip's
    direct_url.json says so) its project's source tree; else every file its RECORD lists, and
    the source trees a ``.pth`` file of it points to (an editable install of older tools).
    Compiled bytecode is left out: it follows from the sources."""
    from ..protocol.registry import editable_project

    if (project := editable_project(dist)) is not None:
        return _tree("project", project)
    out = {}
    for entry in dist.files or ():
        if not _compiled(entry.parts):
            path = Path(dist.locate_file(entry))
            out[entry.as_posix()] = path
            if path.suffix == ".pth" and path.is_file():
                for line in path.read_text(errors="replace").splitlines():
                    # A line is a folder, relative to the site folder, or code ("import ...").
                    folder = path.parent / line.strip()
                    if line.strip() and not line.startswith("import") and folder.is_dir():
                        out.update(_tree(line.strip(), folder))
    return out


def _compiled(parts):
    return "__pycache__" in parts or parts[-1].endswith((".pyc", ".pyo"))


def _tree(name, folder):
    """{name/relative path: path} of every file under folder but compiled bytecode, hidden
    folders (.git, .venv) and results folders (one holds a suite's lock)."""
    out = {}
    for here, dirs, files in os.walk(folder):
        dirs[:] = sorted(
            d
            for d in dirs
            if not d.startswith(".")
            and d != "__pycache__"
            and not (Path(here) / d / FOLDER_LOCK).exists()
        )
        for f in files:
            rel = (Path(here) / f).relative_to(folder)
            if not _compiled(rel.parts):
                out[f"{name}/{rel.as_posix()}"] = Path(here) / f
    return out


def _files_hash(files):
    """SHA-256 (16 hex digits) of {name: path}: every file by its name and its bytes; a file
    that is gone counts as gone, so deleting one changes it too."""
    digest = hashlib.sha256()
    for key in sorted(files):
        path = files[key]
        body = path.read_bytes() if path.is_file() else b"\x01missing"
        digest.update(key.encode() + b"\x00" + body + b"\x00")
    return digest.hexdigest()[:16]


def package_versions():
    """Versions of Python and the packages a result depends on."""
    out = {"python": platform.python_version()}
    for pkg in PACKAGES:
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = None
    return out


def git_commit():
    """The commit of the checkout insbench runs from, or None outside a git checkout."""
    try:
        here = Path(__file__).resolve().parent
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5
        )
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def cpu_model():
    """The CPU's model name ('AMD EPYC', 'Intel(R) Xeon(R) Platinum 8480+'), from
    /proc/cpuinfo where there is one."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine():
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_model": cpu_model(),
        "cpu_count": os.cpu_count(),
    }


def utc_now():
    """Now, UTC, ISO 8601 to the second."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def time_split(summaries):
    """Where the time of a suite invocation went: sums over its run summaries (simulation,
    writing, recording, the runs' whole time in their workers, and fit / predict per
    method)."""
    phases = {"simulation_s": 0.0, "writing_s": 0.0, "recording_s": 0.0, "busy_s": 0.0}
    per_method = {}
    for s in summaries:
        phases["simulation_s"] += s.get("sim_s", 0.0)
        phases["writing_s"] += s.get("write_s", 0.0)
        phases["recording_s"] += s.get("record_s", 0.0)
        phases["busy_s"] += s.get("busy_s", 0.0)
        for m, r in s["methods"].items():
            acc = per_method.setdefault(m, {"fit_s": 0.0, "predict_s": 0.0, "runs": 0})
            acc["fit_s"] += r.get("fit_s", 0.0)
            acc["predict_s"] += r.get("predict_s", 0.0)
            acc["runs"] += 1
    return {**phases, "methods": per_method}

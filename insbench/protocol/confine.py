"""The operating-system sandbox a method's code runs in: bubblewrap.

bubblewrap (``bwrap``, Debian's ``bubblewrap``, the sandbox under Flatpak) builds, for one
command, a view of the filesystem from read-only binds of the Python environment insbench and
the methods' packages are imported from, a fresh ``/proc`` of new PID, IPC, UTS and network
namespaces, an empty ``/tmp`` and an emptied environment. What the view leaves out, a process
in it cannot name: the results folder (records, models, the folder's MAC secret), the salt file,
the user's home, other processes (their ``/proc/<pid>/cmdline`` and ``environ``), the network.
It needs no daemon and no setuid helper where user namespaces are allowed, and runs as root.

Modes (``--sandbox``): ``bwrap`` requires it; ``process`` runs a method in a process of its
own only (insbench.protocol.sandbox), which keeps the truth out of its memory but leaves it
the user's files and processes; ``auto`` takes bwrap where it works, else ``process`` with
one line on stderr. The mode is a setting of the process (``use``), read wherever a method's
code is about to run; a worker receives the suite's.
"""

import importlib.util
import os
import shutil
import subprocess
import sys
import sysconfig
from functools import cache
from pathlib import Path

from ..validation import InputError

MODES = ("auto", "bwrap", "process")
# The system's programs and libraries, as the host lays them out (/lib is a link on merged-/usr
# systems, a folder elsewhere).
_SYSTEM = ("/usr", "/lib", "/lib32", "/lib64", "/bin", "/sbin")
# What of /etc a Python process reads: the loader's cache, user names (getpass, torch's cache
# folder), the time zone, the BLAS alternatives of Debian.
_ETC = (
    "/etc/ld.so.cache",
    "/etc/ld.so.conf",
    "/etc/ld.so.conf.d",
    "/etc/passwd",
    "/etc/group",
    "/etc/nsswitch.conf",
    "/etc/localtime",
    "/etc/alternatives",
)
# The CPU's description, read by torch's and numba's feature detection: the same kernels as
# outside, so the same numbers.
_SYS = ("/sys/devices/system/cpu",)
# The environment a sandboxed process gets, when the caller's has it: where Python finds
# packages (the folders are bound read-only), thread counts and numerical settings that change
# how fast, not what, it computes; the rest (INSBENCH_SALT among it) stays out.
_PASSED_ENV = (
    "PYTHONPATH",
    "LANG",
    "LC_ALL",
    "TZ",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "NUMBA_NUM_THREADS",
    "NUMBA_DISABLE_JIT",
    "RERUN_ANALYTICS",
    "RERUN_DISABLE_ANALYTICS",
    "MPLBACKEND",
)
SCRATCH = "/tmp"  # inside the sandbox: a tmpfs of its own, the method's scratch directory

_mode = "auto"
_hidden = ()


def use(mode, hidden=()):
    """Set this process's sandbox mode, one of MODES, and the paths no sandbox may show (the
    results folder, the salt file: ``command``'s ``hidden``); raises InputError (exit 2) for
    another mode, or for ``bwrap`` where it does not work here."""
    global _mode, _hidden
    if mode not in MODES:
        raise InputError(f"sandbox = {mode!r}: must be one of {', '.join(MODES)}")
    if mode == "bwrap" and (why := unavailable()) is not None:
        raise InputError(f"sandbox = 'bwrap': {why}; use --sandbox process to run without it")
    _mode, _hidden = mode, tuple(str(p) for p in hidden)


def settle(requested, salted, hidden=()):
    """The mode a suite or a run uses (``use``'s, resolved): a salted one does not fall back
    from ``auto`` to process mode, where its methods could read the salt; raises InputError."""
    use(requested, hidden)
    if requested == "auto" and salted and (why := unavailable()) is not None:
        raise InputError(
            "sandbox = 'auto': a salted suite runs its methods in the operating-system "
            f"sandbox, which is not available ({why}); without it a method can read the salt "
            "from the suite's process or its file: give --sandbox process to run so anyway"
        )
    return mode()


def hidden():
    """The paths set by ``use`` that no sandbox may show."""
    return _hidden


def mode():
    """The sandbox this process runs methods in: "bwrap" or "process" (``auto`` resolved,
    with its one line on stderr the first time it falls back)."""
    if _mode != "auto":
        return _mode
    if (why := unavailable()) is None:
        return "bwrap"
    _warn_fallback(why)
    return "process"


@cache
def _warn_fallback(why):
    print(
        f"insbench: no operating-system sandbox ({why}): methods run in processes of their "
        "own only (docs/running.md, 'The sandbox')",
        file=sys.stderr,
    )


@cache
def unavailable():
    """Why bwrap cannot sandbox a process here (not installed, user namespaces refused), or
    None where it can: one tiny sandbox is tried once per process."""
    if (exe := shutil.which("bwrap")) is None:
        return "bwrap is not installed (Debian and Ubuntu: apt-get install bubblewrap)"
    try:
        done = subprocess.run(
            [exe, *_view(()), "--", sys.executable, "-c", "pass"],
            capture_output=True,
            timeout=60,
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"bwrap did not start ({exc})"
    if done.returncode != 0:
        err = done.stderr.decode(errors="replace").strip().splitlines()
        return f"bwrap cannot make a sandbox here ({err[-1] if err else done.returncode})"
    return None


def command(argv, writable=(), hidden=(), env=None):
    """``argv`` as it runs in the sandbox (bwrap mode), unchanged in process mode. Give the
    process ``env`` (default ``environment()``) in both: bwrap empties the environment it is
    started with and sets this one.

    Parameters
    ----------
    argv : list of str
        The command; ``sys.executable`` runs as itself, from the read-only environment.
    writable : sequence of (str, str)
        (outside, inside) folders bound read-write: what the harness hands the process and
        reads back (never the results folder).
    hidden : sequence of str
        Paths that must not be seen even where a bound folder holds them (the results folder
        and the salt file inside a package's source tree), beside those ``use`` set: a folder
        becomes an empty tmpfs, a file an empty one.
    env : dict, optional
        The sandboxed process's environment.
    """
    if mode() != "bwrap":
        return list(argv)
    args = _view(writable)
    for name, value in (environment() if env is None else env).items():
        args += ["--setenv", name, value]
    for path in {*_hidden, *hidden}:
        path = Path(path).resolve()
        if any(path.is_relative_to(root) for root in _readable()):
            args += (
                ["--tmpfs", str(path)] if path.is_dir() else ["--ro-bind", "/dev/null", str(path)]
            )
    return [shutil.which("bwrap"), *args, "--", *argv]


def environment():
    """The environment of a sandboxed process: only _PASSED_ENV of this one's (PYTHONPATH's
    folders as the sandbox binds them: links resolved), a PATH to the environment's programs
    and a home in its scratch directory."""
    env = {k: os.environ[k] for k in _PASSED_ENV if k in os.environ}
    if "PYTHONPATH" in env:
        folders = env["PYTHONPATH"].split(os.pathsep)
        env["PYTHONPATH"] = os.pathsep.join(str(Path(p).resolve()) for p in folders if p)
    return env | {
        "PATH": os.pathsep.join([str(Path(sys.executable).parent), "/usr/bin", "/bin"]),
        "HOME": SCRATCH,
        "TMPDIR": SCRATCH,
        "USER": "insbench",
        "LOGNAME": "insbench",
        "PYTHONDONTWRITEBYTECODE": "1",
    }


def _view(writable):
    """bwrap's arguments for the sandbox's namespaces and filesystem."""
    args = [
        "--unshare-all",  # user (where allowed), PID, IPC, UTS, cgroup and network namespaces
        "--die-with-parent",
        "--new-session",  # no ioctl on the terminal of the suite
        "--proc",
        "/proc",
        "--dev",
        "/dev",
        "--tmpfs",
        SCRATCH,
        "--chdir",
        SCRATCH,
        "--clearenv",
    ]
    for path in _SYSTEM:
        if os.path.islink(path):
            args += ["--symlink", os.readlink(path), path]
        elif os.path.isdir(path):
            args += ["--ro-bind", path, path]
    for path in (*_ETC, *_SYS):
        args += ["--ro-bind-try", path, path]
    for root in _readable():
        args += ["--ro-bind", str(root), str(root)]
    for outside, inside in writable:
        args += ["--bind", str(outside), str(inside)]
    return args


@cache
def _readable():
    """The folders the sandbox sees read-only: the interpreter's installation and this
    environment's (stdlib, site-packages), the folders on sys.path, and the source trees of
    editable installs (insbench's own and the methods' packages)."""
    roots = {Path(sys.base_prefix), Path(sys.prefix), Path(sys.exec_prefix)}
    roots |= {Path(p) for p in sysconfig.get_paths().values()}
    roots |= {Path(p) for p in sys.path if p and Path(p).is_dir()}
    for package in ("insbench", "insbench.baselines"):  # wherever they are installed from
        roots |= {Path(p) for p in importlib.util.find_spec(package).submodule_search_locations}
    roots |= _editable_sources()
    # Not the working directory a ``python -m`` puts first on sys.path (the user's files),
    # nor a folder holding the scratch directory, which a bind would cover.
    resolved = {r.resolve() for r in roots if r.exists()} - {Path.cwd().resolve()}
    resolved = {r for r in resolved if not Path(SCRATCH).is_relative_to(r)}
    return tuple(
        sorted(r for r in resolved if not any(r.is_relative_to(o) and r != o for o in resolved))
    )


def _editable_sources():
    """Project folders of the installed distributions that are editable installs but
    insbench's own (its package is bound by itself, not its repository)."""
    from importlib.metadata import distributions

    from .registry import editable_project

    return {
        Path(project)
        for dist in distributions()
        if dist.metadata["Name"] != "insbench" and (project := editable_project(dist)) is not None
    }

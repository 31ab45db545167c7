"""The server of method processes inside a worker's sandbox (insbench.protocol.sandbox).

Started once per worker by ``Sandbox`` under bubblewrap (insbench.protocol.confine) as
``python -m insbench.protocol.server FD``, it warms up as the fork server does
(insbench.protocol.warm: insbench's own methods on short runs no suite scores, so every
method process starts with the kernels compiled and torch set up), then forks one method
process at a time. The exchange with the worker, over the connection on ``FD``:

1. server -> worker ``"ready"``, once warm;
2. worker -> server ``"fork"`` and the method's end of a new pipe (SCM_RIGHTS); the server
   forks a method process that serves the method over that pipe
   (insbench.protocol.sandbox.serve) and answers ``"started"``;
3. worker -> server ``"kill"`` at the method's time limit, if it has one;
4. server -> worker ``("exited", exitcode)`` once the method process ended, every process it
   left behind in the sandbox (a child it forked, one it detached with ``setsid``) is killed
   and its scratch directory is emptied: the next method starts alone, in an empty one.

The server never holds a run, a salt or a results folder: nothing of them is in its sandbox.
"""

import multiprocessing.connection
import os
import shutil
import signal
import sys
import time
from multiprocessing.connection import wait
from multiprocessing.reduction import recv_handle
from pathlib import Path

from .confine import SCRATCH
from .sandbox import forbid_inspection, serve

_INIT = 1  # bwrap's reaper: the sandbox's PID 1, parent of every orphan
_CLEAR_ROUNDS = 50  # passes over /proc to kill what a method left (a fork bomb outruns fewer)


def main(fd):
    forbid_inspection()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the suite's Ctrl-C reaches it through its worker
    import insbench.protocol.warm  # noqa: F401 -- its import warms this process up

    ctl = multiprocessing.connection.Connection(fd)
    ctl.send("ready")
    while True:
        try:
            ctl.recv()  # "fork"
            data = recv_handle(ctl)
        except (EOFError, OSError):  # the worker is gone
            return
        pid = os.fork()
        if pid == 0:
            ctl.close()
            try:
                serve(multiprocessing.connection.Connection(data), os.getppid())
            finally:
                os._exit(0)
        os.close(data)
        ctl.send("started")
        code = _wait(pid, ctl)
        _clear()
        ctl.send(("exited", code))


def _wait(pid, ctl):
    """The method process's exit code (as multiprocessing's: -signal if killed), killing it
    when the worker says ``"kill"``."""
    pidfd = os.pidfd_open(pid)
    try:
        while True:
            ready = wait([ctl, pidfd])
            if ctl in ready:
                try:
                    ctl.recv()  # "kill"
                except EOFError:
                    os.kill(pid, signal.SIGKILL)
                    sys.exit(0)
                os.kill(pid, signal.SIGKILL)
            if pidfd in ready:
                return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])
    finally:
        os.close(pidfd)


def _clear():
    """Kill every process in the sandbox but its reaper and this server; empty the scratch
    directory."""
    me = os.getpid()
    for _ in range(_CLEAR_ROUNDS):
        left = [p for p in _processes() if p not in (_INIT, me)]
        if not left:
            break
        for p in left:
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass
        time.sleep(0.001)
    _empty(Path(SCRATCH), _mount_points())


def _mount_points():
    """The sandbox's mount points and the folders that lead to them: a bind under the
    scratch directory (a package on PYTHONPATH in /tmp) stays."""
    points = set()
    with open("/proc/self/mounts") as fh:
        for line in fh:
            point = Path(line.split()[1].replace("\\040", " "))
            points |= {point, *point.parents}
    return points


def _empty(folder, kept):
    """Remove what folder holds but the paths in kept (entered, if they are folders)."""
    for f in folder.iterdir():
        if f in kept:
            if f.is_dir() and not os.path.ismount(f):
                _empty(f, kept)
        elif f.is_dir() and not f.is_symlink():
            shutil.rmtree(f, ignore_errors=True)
        else:
            f.unlink(missing_ok=True)


def _processes():
    """The live processes of the sandbox's PID namespace (zombies, which only wait for their
    reaper, left out)."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            if stat.rpartition(")")[2].split()[0] != "Z":
                out.append(int(entry))
    return out


if __name__ == "__main__":
    main(int(sys.argv[1]))

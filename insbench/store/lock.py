"""Locks in the results folder (flock): one suite per folder at a time, one trainer per model.

The operating system releases a flock when its holder dies, so a killed suite or worker never
blocks the next one. flock is local to a machine's file systems; on a cluster whose workers
share a network folder two of them may both train the same model, which costs time but not
correctness (the training is deterministic and the write atomic).
"""

import errno
import fcntl
import json
import os
import socket
import sys
import time
from contextlib import contextmanager
from pathlib import Path

from ..validation import InputError

FOLDER_LOCK = ".insbench.lock"
_WAIT_POLL_S = 1.0


@contextmanager
def file_lock(path):
    """Hold an exclusive lock on ``path.lock``: a second holder blocks until the first is done
    (a worker waiting for the model another one trains)."""
    lock = Path(f"{path}.lock")
    lock.parent.mkdir(parents=True, exist_ok=True)
    with _open_plain(lock) as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


@contextmanager
def folder_lock(out_dir, wait=False):
    """Hold a results folder for one suite invocation. The lock file names its holder (host
    and PID); a second invocation is refused with that name (InputError), or waits for it with
    ``wait``. A holder that died left its name behind: the lock is taken over with a line."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / FOLDER_LOCK
    fh = _open_plain(path)
    try:
        while True:
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if not wait:
                    raise InputError(
                        f"--out: {out_dir} is in use by another suite "
                        f"({_holder(path)}); wait for it to end, or pass "
                        "--wait"
                    ) from None
                time.sleep(_WAIT_POLL_S)
        if (before := _holder(path)) != "unknown":
            print(
                f"insbench: {path}: taking over the lock of {before}, which ended without "
                "releasing it",
                file=sys.stderr,
            )
        fh.seek(0)
        fh.truncate()
        fh.write(json.dumps({"host": socket.gethostname(), "pid": os.getpid()}))
        fh.flush()
        try:
            yield
        finally:
            fh.seek(0)
            fh.truncate()
            fh.flush()
            fcntl.flock(fh, fcntl.LOCK_UN)
    finally:
        fh.close()


def _open_plain(path):
    """Open a lock file, made if missing, never through a symbolic link: one planted in its
    place would have the lock truncate the file it points to (InputError)."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o666)
    except OSError as exc:
        if exc.errno != errno.ELOOP:
            raise
        raise InputError(f"{path}: a symbolic link, not a lock file; remove it") from None
    return os.fdopen(fd, "r+")


def _holder(path):
    try:
        holder = json.loads(Path(path).read_text() or "null")
        return f"host {holder['host']}, pid {holder['pid']}"
    except (OSError, ValueError, TypeError, KeyError):
        return "unknown"

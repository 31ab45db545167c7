"""Atomic file writes: write to a temporary file in the target folder, then rename over the
final name, so a reader (or a resumed suite) never sees a half-written file."""

import json
import os
import re
import tempfile
from contextlib import contextmanager
from pathlib import Path

# The names atomic_path's temporary files have: "." + the final name + "." + mkstemp's 8
# random characters + ".tmp".
_TEMP_NAME = re.compile(r"\..+\.[a-z0-9_]{8}\.tmp")


def remove_temps(folder):
    """Remove the temporary files of writes an interrupted process left under folder (only
    names atomic_path makes: the folder's other files stay), so a resume starts clean."""
    for path in Path(folder).rglob("*.tmp"):
        if _TEMP_NAME.fullmatch(path.name) and path.is_file() and not path.is_symlink():
            path.unlink()


@contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; on success it is renamed to ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    # mkstemp makes the file owner-only; results should get the usual umask permissions.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except OSError as exc:
        # A write through an open file names no file (a full disk's ENOSPC from close or
        # flush): the error names the file it was writing.
        if exc.filename not in (None, tmp):
            raise
        raise OSError(exc.errno, exc.strerror, str(path)) from exc
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_json(path, obj):
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=json_value) + "\n")


def write_text(path, text):
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def json_value(obj):
    """What json.dumps writes for a value it does not know: numpy scalars and arrays, tuples,
    sets."""
    if hasattr(obj, "item"):
        return obj.item()
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, tuple | set):
        return list(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")

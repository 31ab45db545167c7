"""Keyed MACs of what the results folder stores, so nothing damaged or forged is trusted.

Each results folder has a secret of its own, ``.insbench-secret``: 32 random bytes, mode 0600,
made by the suite that first writes there (it holds the folder's lock then) and read by the
harness's processes, never by a method's (a method process has no view of the folder). A
result record carries the HMAC-SHA256 of its own canonical JSON under ``mac``; a binary file
(a stored model, a tracks file, a recording) has a sidecar ``<file>.mac`` written after it,
with the HMAC of its place in the folder, the key it was stored under and its bytes. Only a
holder of the secret can make either: a record or file rewritten and resealed by anyone else
(with a plain SHA-256, under another key, or copied in from another folder) fails as a damaged
one does. It is moved aside to ``<file>.corrupt`` (never deleted: it is evidence), what it held
is computed again, and one line on stderr names it. A whole folder copied with its secret
keeps its MACs.

The folder is always given, never found by walking up from a file: a secret planted in a
subfolder would then sign what lies below it.
"""

import errno
import hashlib
import hmac
import json
import os
import secrets
import stat
import sys
from pathlib import Path

from ..validation import InputError
from .atomic import json_value, write_json

SECRET = ".insbench-secret"
SECRET_BYTES = 32
SIDECAR = ".mac"
CORRUPT = ".corrupt"
_CHUNK = 1 << 20
_secrets = {}  # {folder's real path: its secret}: read once per process


def make_secret(out_dir):
    """Give a results folder its secret unless it has one (by the suite that first writes
    there, holding the folder's lock); a secret that is not one is refused (InputError)."""
    path = Path(out_dir) / SECRET
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
    except FileExistsError:
        secret(out_dir)
        return
    value = secrets.token_bytes(SECRET_BYTES)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(value)
    except OSError:
        path.unlink()
        raise
    _secrets[os.path.realpath(out_dir)] = value


def secret(out_dir):
    """The secret of a results folder, None where it has none yet (then nothing stored there
    can be trusted). Refused (InputError) if it is a symbolic link, not a regular file or not
    SECRET_BYTES long."""
    folder = os.path.realpath(out_dir)
    if folder in _secrets:
        return _secrets[folder]
    path = os.path.join(folder, SECRET)
    try:
        # Non-blocking: a FIFO planted in its place would block the open forever.
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except FileNotFoundError:
        return None
    except OSError as exc:
        if exc.errno != errno.ELOOP:
            raise
        raise InputError(f"{path}: a symbolic link, not the results folder's secret") from None
    try:
        regular = stat.S_ISREG(os.fstat(fd).st_mode)
        value = os.read(fd, SECRET_BYTES + 1) if regular else b""
    finally:
        os.close(fd)
    if len(value) != SECRET_BYTES:
        raise InputError(
            f"{path}: not the results folder's secret (a regular file of {SECRET_BYTES} "
            "bytes); remove it and every stored result there is computed again"
        )
    _secrets[folder] = value
    return value


def _mac(out_dir):
    """A new HMAC-SHA256 under the folder's secret, None where the folder has none."""
    key = secret(out_dir)
    return None if key is None else hmac.new(key, digestmod=hashlib.sha256)


def _signing(out_dir):
    if (mac := _mac(out_dir)) is None:
        raise RuntimeError(f"{out_dir}: has no {SECRET}; only a suite writes results there")
    return mac


def _same(stored, mac):
    """Whether a stored MAC (anything a file held) is mac, compared in constant time."""
    return isinstance(stored, str) and hmac.compare_digest(stored.encode(), mac.encode())


def _record_mac(mac, record):
    """mac's digest of a record's canonical JSON, its own ``mac`` field left out: the same
    JSON whether the record is in memory (numpy values) or read back from its file."""
    body = {k: v for k, v in record.items() if k != "mac"}
    mac.update(json.dumps(body, sort_keys=True, default=json_value).encode())
    return mac.hexdigest()


def signed(out_dir, record):
    """A record's JSON object with its MAC under the folder's secret, last."""
    return {**record, "mac": _record_mac(_signing(out_dir), record)}


def record_intact(out_dir, record):
    """Whether a record read from a file of the folder carries the MAC of its content."""
    mac = _mac(out_dir)
    return mac is not None and _same(record.get("mac"), _record_mac(mac, record))


def _file_mac(mac, out_dir, path, key):
    """mac's digest of a file's place in the folder, its key and its bytes: a model cannot
    pass for another key, nor one run's tracks for another's."""
    place = os.path.relpath(os.path.abspath(path), os.path.abspath(out_dir))
    # JSON of two strings has no raw newline: the header ends unambiguously.
    mac.update(json.dumps([place, key]).encode() + b"\n")
    with open(path, "rb") as fh:
        while chunk := fh.read(_CHUNK):
            mac.update(chunk)
    return mac.hexdigest()


def sidecar(path):
    return Path(f"{path}{SIDECAR}")


def seal(out_dir, path, key=None):
    """Write the sidecar of a file of the folder just written: its MAC, and the key it is
    stored under (which the MAC covers)."""
    write_json(sidecar(path), {"mac": _file_mac(_signing(out_dir), out_dir, path, key), "key": key})


def intact(out_dir, path, key=None):
    """Whether a file of the folder exists and matches its sidecar's MAC under this key."""
    try:
        stored = json.loads(sidecar(path).read_text())
        mac = _mac(out_dir)
        return (
            mac is not None
            and isinstance(stored, dict)
            and _same(stored.get("mac"), _file_mac(mac, out_dir, path, key))
        )
    except (OSError, ValueError):
        return False


def set_aside(path, why):
    """Move a damaged file (and its sidecar) to ``<file>.corrupt``; one line on stderr."""
    path = Path(path)
    target = Path(f"{path}{CORRUPT}")
    os.replace(path, target)
    if sidecar(path).exists():
        os.replace(sidecar(path), Path(f"{target}{SIDECAR}"))
    print(f"insbench: {path}: {why}; moved to {target.name}, computing it again", file=sys.stderr)
    return target

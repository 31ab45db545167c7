"""Checksums of what the results folder stores, so nothing damaged is trusted.

A result record carries the SHA-256 of its own canonical JSON under ``checksum``; a binary
file (a stored model, a tracks file, a recording) has a sidecar ``<file>.sha256`` written
after it, with the file's SHA-256 and the key it was stored under. A file that fails its
check on read is moved aside to ``<file>.corrupt`` (never deleted: it is evidence) and what it
held is computed again; one line on stderr names it.
"""

import hashlib
import json
import os
import sys
from pathlib import Path

from .atomic import json_value, write_json

SIDECAR = ".sha256"
CORRUPT = ".corrupt"
_CHUNK = 1 << 20


def record_checksum(record):
    """SHA-256 of a record's canonical JSON, its own ``checksum`` field left out: the same
    JSON whether the record is in memory (numpy values) or read back from its file."""
    body = {k: v for k, v in record.items() if k != "checksum"}
    blob = json.dumps(body, sort_keys=True, default=json_value)
    return hashlib.sha256(blob.encode()).hexdigest()


def file_sha256(path):
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(_CHUNK):
            digest.update(chunk)
    return digest.hexdigest()


def sidecar(path):
    return Path(f"{path}{SIDECAR}")


def seal(path, key=None):
    """Write the sidecar of a file just written: its SHA-256 and the key it is stored under."""
    write_json(sidecar(path), {"sha256": file_sha256(path), "key": key})


def intact(path, key=None):
    """Whether a file exists, matches its sidecar's SHA-256 and, if given, its key."""
    try:
        seal_ = json.loads(sidecar(path).read_text())
        return (
            isinstance(seal_, dict)
            and seal_.get("sha256") == file_sha256(path)
            and (key is None or seal_.get("key") == key)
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

"""The process table, from /proc: for tests that check no process outlives a suite."""

from pathlib import Path


def processes(where):
    """PIDs of the processes whose /proc/<pid>/stat fields after the name (state, ppid, pgrp,
    session, ...) satisfy ``where``."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if where(fields):
            out.append(int(stat.parent.name))
    return out

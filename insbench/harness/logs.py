"""A suite's recordings: ``[logs.NAME]`` tables name a recording in one of the field's formats
under a data folder; each is imported once into ``OUT/logs/NAME`` (a native log folder,
insbench.data.native) and a scenario names it by NAME in ``data``, ``train_data`` or
``family = "log:NAME"``. So a suite on real logs runs from the recordings as their datasets
ship them, with one command, wherever the user keeps them (``--data``); docs/data.md.

An imported log is reused while its recording, format and options are the ones it was made
from (a note beside it, ``OUT/logs/.NAME.json``, holds the recording's SHA-256); otherwise it is
imported again. Results are keyed on the log's content, so a reused log reuses its results.
"""

import hashlib
import json
import os
from pathlib import Path

from ..data.importers import FORMATS, import_log
from ..data.native import LogError
from ..store.atomic import write_text
from ..validation import InputError, not_one_of, require_name

# Where a suite's recordings are read from when --data is not given: $INSBENCH_DATA, else the
# project's data folder beside the working copy.
DATA_VARIABLE = "INSBENCH_DATA"
DEFAULT_DATA = Path("..") / "shared" / "data"
LOG_KEYS = {"format": str, "source": str, "options": dict}
# The fields of a scenario that name logs (a [logs] name stands for its imported folder).
LOG_FIELDS = ("data", "train_data")


def check_logs(tables):
    """Validate a suite's ``[logs]`` table: {NAME: {format, source, options}}."""
    if not isinstance(tables, dict) or not tables:
        raise InputError(f"logs = {tables!r}: must be tables [logs.NAME] with format and source")
    for name, table in tables.items():
        require_name(f"logs.{name}", name)
        if not isinstance(table, dict):
            raise InputError(f"logs.{name} = {table!r}: must be a table with format and source")
        for key, value in table.items():
            if key not in LOG_KEYS:
                raise InputError(
                    f"logs.{name}.{key}: {not_one_of(key, tuple(LOG_KEYS), 'allowed keys are')}"
                )
            if not isinstance(value, LOG_KEYS[key]):
                raise InputError(
                    f"logs.{name}.{key} = {value!r}: must be a {LOG_KEYS[key].__name__}"
                )
        for key in ("format", "source"):
            if key not in table:
                raise InputError(f"logs.{name}.{key}: required")
        if table["format"] not in FORMATS:
            raise InputError(
                f"logs.{name}.format = {table['format']!r}: "
                f"{not_one_of(table['format'], tuple(FORMATS), 'allowed formats are')}"
            )
    return tables


def data_folder(flag):
    """The folder a suite's recordings are read from: ``--data``, else $INSBENCH_DATA, else
    ../shared/data."""
    return Path(flag or os.environ.get(DATA_VARIABLE) or DEFAULT_DATA).expanduser()


def _recording_sha256(path):
    """SHA-256 of a recording: its file, or every file under its folder in path order."""
    h = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for f in files:
        h.update(str(f.relative_to(path.parent)).encode())
        with f.open("rb") as stream:
            for block in iter(lambda: stream.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def import_logs(tables, root, logs_dir, step=lambda text: None, scratch=None):
    """{NAME: imported folder} of a checked ``[logs]`` table, importing what is not there yet
    from ``root`` into ``logs_dir`` (into ``scratch`` where given: a dry run keeps nothing);
    ``step(text)`` hears each import. One clear message (an InputError) where the data folder
    or a recording is absent or an import is refused."""
    root, logs_dir = Path(root), Path(logs_dir)
    if not root.is_dir():
        raise InputError(
            f"--data = {str(root)!r}: no such folder; the suite reads its recordings from it "
            f"(their paths in [logs]): name the folder that holds them with --data DIR or "
            f"${DATA_VARIABLE} (docs/data.md, 'Logs in a suite')"
        )
    out = {}
    for name, table in tables.items():
        src = root / table["source"]
        if not src.exists():
            raise InputError(
                f"logs.{name}.source = {table['source']!r}: not found under the data folder "
                f"{root}; name the folder that holds it with --data DIR"
            )
        note = logs_dir / f".{name}.json"
        made_from = {
            "format": table["format"],
            "options": table.get("options", {}),
            "sha256": _recording_sha256(src),
        }
        folder = logs_dir / name
        if folder.is_dir() and note.is_file() and json.loads(note.read_text()) == made_from:
            out[name] = folder
            continue
        step(f"importing {table['format']} {table['source']} as logs/{name}")
        if scratch is not None:
            folder, note = Path(scratch) / name, Path(scratch) / note.name
        try:
            import_log(table["format"], src, folder, overwrite=True, **made_from["options"])
        except LogError as exc:
            raise InputError(f"logs.{name}: {exc}") from None
        write_text(note, json.dumps(made_from, indent=1))
        out[name] = folder
    return out


def with_logs(data, folders):
    """A suite table with each [logs] name in its scenarios' (and defaults') log fields
    replaced by the imported folder."""

    def located(table):
        table = dict(table)
        for key in LOG_FIELDS:
            if isinstance(table.get(key), list):
                table[key] = [_named(v, folders) for v in table[key]]
        family = table.get("family")
        if isinstance(family, list):
            table["family"] = [_route(f, folders) for f in family]
        elif family is not None:
            table["family"] = _route(family, folders)
        return table

    out = {k: v for k, v in data.items() if k != "logs"}
    if isinstance(out.get("defaults"), dict):
        out["defaults"] = located(out["defaults"])
    if isinstance(out.get("scenario"), list):
        out["scenario"] = [located(t) if isinstance(t, dict) else t for t in out["scenario"]]
    return out


def _route(family, folders):
    """A family: ``log:FOLDER`` where it is ``log:NAME`` of an imported log."""
    if isinstance(family, str) and family.removeprefix("log:") in folders:
        return f"log:{folders[family.removeprefix('log:')]}"
    return family


def _named(value, folders):
    """A log field's entry: an imported folder where it names one (lists of lists too)."""
    if isinstance(value, list):
        return [_named(v, folders) for v in value]
    return str(folders[value]) if isinstance(value, str) and value in folders else value

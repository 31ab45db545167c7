"""A small ULog writer for tests, from the ULog file format spec (docs.px4.io, "ULog File Format").

The file is a 16-byte header (magic "ULog" 0x01 0x12 0x35, version, start time us) and
messages, each a (uint16 size, uint8 type) header and a payload, little endian:

- 'B' flag bits, first: 8 compatible and 8 incompatible flag bytes, 3 uint64 appended-data
  offsets (all zero: nothing appended);
- 'F' format: "name:type field;type[n] field;..." (uint64_t timestamp first);
- 'I' information and 'P' parameter: uint8 key length, key "type name", value bytes;
- 'A' subscription: uint8 multi_id, uint16 msg_id, topic name (the data section starts here);
- 'D' data: uint16 msg_id and the fields packed without padding, in format order.
"""

import struct

import numpy as np

MAGIC = b"ULog\x01\x12\x35"
VERSION = 1
# ULog's basic types as little-endian numpy dtypes (bool is one byte).
DTYPES = {
    "int8_t": "<i1",
    "uint8_t": "<u1",
    "int16_t": "<i2",
    "uint16_t": "<u2",
    "int32_t": "<i4",
    "uint32_t": "<u4",
    "int64_t": "<i8",
    "uint64_t": "<u8",
    "float": "<f4",
    "double": "<f8",
    "bool": "<u1",
}


def message(kind, payload):
    """One message: its header (payload size, type character) and payload."""
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def flag_bits():
    """'B': no compatible or incompatible flags, no appended data."""
    return message("B", bytes(8) + bytes(8) + struct.pack("<3Q", 0, 0, 0))


def key_value(kind, name, value):
    """'I' or 'P': key "type name" and the value's bytes (str: char[n], int: int32_t,
    float: float)."""
    if isinstance(value, str):
        key, data = f"char[{len(value)}] {name}", value.encode()
    elif isinstance(value, int):
        key, data = f"int32_t {name}", struct.pack("<i", value)
    else:
        key, data = f"float {name}", struct.pack("<f", value)
    key = key.encode()
    return message(kind, bytes([len(key)]) + key + data)


def topic_dtype(fields):
    """The packed numpy dtype of a topic's fields [(type, name) or (type, name, length)]."""
    spec = []
    for f in fields:
        base = DTYPES[f[0]]
        spec.append((f[1], base, (f[2],)) if len(f) == 3 else (f[1], base))
    return np.dtype(spec)  # unaligned: fields packed back to back, as a 'D' message holds them


def format_string(name, fields):
    """'F' payload text: "name:type field;type[n] field;"."""
    parts = [f"{f[0]}[{f[2]}] {f[1]}" if len(f) == 3 else f"{f[0]} {f[1]}" for f in fields]
    return f"{name}:" + "".join(p + ";" for p in parts)


def write_ulog(path, topics, info=None, parameters=None, start_us=0):
    """Write a ULog file.

    Parameters
    ----------
    path : str or Path
    topics : list of (name, fields, columns)
        ``fields`` [(type, name) or (type, name, length)], the first ("uint64_t", "timestamp");
        ``columns`` {field: (N,) or (N, length) array}. Each topic is logged as instance 0;
        messages of all topics are written in time order.
    info : dict, optional
        'I' messages {name: str or int}.
    parameters : dict, optional
        'P' messages {name: int or float}.
    start_us : int
        The header's logging start time, us.
    """
    out = [MAGIC + bytes([VERSION]) + struct.pack("<Q", start_us), flag_bits()]
    for name, fields, _ in topics:
        out.append(message("F", format_string(name, fields).encode()))
    for name, value in (info or {}).items():
        out.append(key_value("I", name, value))
    for name, value in (parameters or {}).items():
        out.append(key_value("P", name, value))
    for msg_id, (name, _, _) in enumerate(topics):
        out.append(message("A", struct.pack("<BH", 0, msg_id) + name.encode()))
    stamps, records = [], []
    for msg_id, (_, fields, columns) in enumerate(topics):
        rows = np.zeros(len(columns["timestamp"]), dtype=topic_dtype(fields))
        for field_name in rows.dtype.names:
            rows[field_name] = columns[field_name]
        prefix, raw, size = struct.pack("<H", msg_id), rows.tobytes(), rows.dtype.itemsize
        stamps.append(rows["timestamp"])
        records += [message("D", prefix + raw[i : i + size]) for i in range(0, len(raw), size)]
    order = np.argsort(np.concatenate(stamps), kind="stable")
    out += [records[i] for i in order]
    with open(path, "wb") as fh:
        fh.write(b"".join(out))

"""A method's reply as data, decoded without running any of its code.

What a method process sends back (insbench.protocol.sandbox) is bytes that the process holding
the run reads with ``json.loads`` and ``np.frombuffer`` only, never unpickled: an object whose
``__reduce__`` would run code where it is unpickled cannot travel. A reply is a sequence of
segments, each an 8-byte little-endian length and that many bytes:

0. a JSON header, ``{"kind": "about" | "ok" | "skipped" | "failed", "value": JSON,
   "arrays": [[name, dtype, shape], ...]}``;
1. the method's info as JSON (``null`` unless the kind is "ok");
2. one segment per array of the header: its C-order bytes, of a dtype in NUMERIC_DTYPES.

An "ok" answer's value holds the model it trained where the harness keeps it (``model``,
else null): its state (insbench.protocol.api.Method.model_state) as JSON in which each
tensor or array is ``{"__array__": "model.<i>"}``, the name of its segment; the harness turns
them into tensors and stores the model (insbench.store.models).

A reply not of this form, an estimate that is not finite (M, 3) numbers, a covariance that is
not (M, 3, 3), an info over MAX_INFO_BYTES or with a key that is not a string is refused
(ReplyRefused): that method's result fails with the one line it says.
"""

import json
import math

import numpy as np

# The shipped methods' largest info is 1.5 KB of JSON (ekf-sf's tuned settings): the cap leaves
# forty times that for a plugin's diagnostics (a loss curve of a few thousand epochs), while
# every result file, and each table and report that reads them, stays small.
MAX_INFO_BYTES = 64 * 1024
# A bound on what a method process can make its worker hold: ten times the estimate and
# covariance of a 3 h run at 100 Hz (1.1 M epochs x 12 float64).
MAX_REPLY_BYTES = 1 << 30
# A failed or skipped method's message (its traceback) kept in its result: as much as an info.
MAX_MESSAGE_CHARS = MAX_INFO_BYTES
ARRAYS = ("enu", "cov", "again")  # the arrays of an "ok" answer, in their order
MODEL_ARRAY = "model."  # the prefix of a kept model's arrays' names
# The most arrays a model state may have: the deep ConvNet's has 30.
MAX_MODEL_ARRAYS = 4096
# What the largest shipped state holds as JSON beside its arrays (normaliser and training
# record) is a few kB; the cap bounds what a method can make its worker parse.
MAX_MODEL_JSON_BYTES = 16 << 20
NUMERIC_DTYPES = frozenset(np.dtype(c).str for c in "f2 f4 f8 i1 i2 i4 i8 u1 u2 u4 u8".split())
_KINDS = ("about", "ok", "skipped", "failed")
_ABOUT_FLAGS = ("reference", "learns", "keeps")
_MODEL_FACTS = ("name", "config", "training_precision")
_DECLARED = ("role", "family", "regressor")


class ReplyRefused(ValueError):
    """A method's reply that is not data of the form it must have; the message says why."""


def jsonable(info):
    """A method's info dict as JSON values: scalars, lists and arrays of numbers (loss
    curves, final sensor-error estimates and their sigmas) as nested lists, and dicts of those
    (a filter's tuned settings). An entry that is none of them is left out and named under
    ``info_dropped``, so nothing vanishes silently; a key that is not a string is refused (JSON
    would turn ``1`` into ``"1"``, beside a ``"1"`` of its own)."""
    if not isinstance(info, dict):
        raise ReplyRefused(f"reply refused: info is a {type(info).__name__}, not a dict")
    out, dropped = {}, []
    for k, v in info.items():
        if not isinstance(k, str):
            raise ReplyRefused(
                f"reply refused: info key {k!r} ({type(k).__name__}) is not a string (JSON)"
            )
        if isinstance(v, dict):
            out[k] = jsonable(v)
        elif isinstance(v, (bool, int, float, str)) or v is None:
            out[k] = v
        elif isinstance(v, np.generic):
            out[k] = v.item()
        else:
            try:
                arr = np.asarray(v)
            except (TypeError, ValueError):
                arr = None
            if arr is not None and arr.dtype.kind in "biuf":
                out[k] = arr.tolist()
            else:
                dropped.append(k)
    if dropped:
        out["info_dropped"] = sorted(dropped)
    return out


def encode(kind, value):
    """The bytes of a reply ``(kind, value)``, as a method process sends it: an "ok" answer's
    arrays (ARRAYS) as raw numbers, its info (already jsonable) and the rest as JSON."""
    arrays, info = {}, None
    if kind == "ok":
        value = dict(value)
        info = value.pop("info")
        for name in ARRAYS:
            array = value.pop(name)
            if array is not None:
                arrays[name] = _numeric(name, array)
        value["model"] = _state_data(value["model"], arrays)
        if len(_json("model state", value["model"])) > MAX_MODEL_JSON_BYTES:
            raise ReplyRefused(f"reply refused: model state over {MAX_MODEL_JSON_BYTES} bytes")
    header = {
        "kind": kind,
        "value": value,
        "arrays": [[name, a.dtype.str, list(a.shape)] for name, a in arrays.items()],
    }
    segments = [_json("reply", header), _info_bytes(_json("info", info))]
    segments += [a.tobytes() for a in arrays.values()]
    return b"".join(len(s).to_bytes(8, "little") + s for s in segments)


def decode(reply):
    """``(kind, value)`` of a reply's bytes, each part checked; raises ReplyRefused."""
    header, info, *raw = _segments(reply)
    header = _loads("its header", header)
    if not (
        isinstance(header, dict)
        and header.keys() == {"kind", "value", "arrays"}
        and header["kind"] in _KINDS
        and isinstance(header["arrays"], list)
        and len(header["arrays"]) == len(raw)
    ):
        raise ReplyRefused("reply is not data: its header is not of the reply's form")
    kind, value = header["kind"], header["value"]
    if kind == "ok":
        arrays = dict(_array(spec, data) for spec, data in zip(header["arrays"], raw, strict=True))
        if len(arrays) != len(raw):
            raise ReplyRefused("reply is not data: an array named twice")
        return kind, _answer(value, _loads("its info", _info_bytes(info)), arrays)
    if raw:
        raise ReplyRefused(f"reply is not data: arrays in an {kind!r} reply")
    if kind == "about":
        return kind, _about(value)
    if not isinstance(value, str):
        raise ReplyRefused(f"reply is not data: a {kind!r} reply's message is not a string")
    if len(value) > MAX_MESSAGE_CHARS:
        value = value[:MAX_MESSAGE_CHARS] + f"\n... (cut at {MAX_MESSAGE_CHARS} characters)"
    return kind, value


def _numeric(name, array):
    try:
        array = np.asarray(array)
    except (TypeError, ValueError) as exc:
        raise ReplyRefused(f"reply is not data: its {name} is no array ({exc})") from None
    if array.dtype.str not in NUMERIC_DTYPES:
        raise ReplyRefused(f"reply is not data: its {name} is of dtype {array.dtype}, not numbers")
    return array


def _json(what, obj):
    try:
        return json.dumps(obj).encode()
    except (TypeError, ValueError) as exc:
        raise ReplyRefused(f"reply is not data: its {what} is not JSON ({exc})") from None


def _info_bytes(data):
    if len(data) > MAX_INFO_BYTES:
        raise ReplyRefused(
            f"reply refused: info is {len(data)} bytes of JSON, over its cap of "
            f"{MAX_INFO_BYTES} (MAX_INFO_BYTES)"
        )
    return data


def _state_data(tree, arrays):
    """A model state (dicts with string keys, lists, numbers, strings, tensors and arrays) as
    JSON, each tensor or array added to ``arrays`` under its reference's name."""
    if isinstance(tree, dict):
        if not all(isinstance(k, str) for k in tree):
            raise ReplyRefused("reply refused: a model state's key is not a string (JSON)")
        return {k: _state_data(v, arrays) for k, v in tree.items()}
    if isinstance(tree, list | tuple):
        return [_state_data(v, arrays) for v in tree]
    if tree is None or isinstance(tree, bool | int | float | str):
        return tree
    if isinstance(tree, np.generic):
        return tree.item()
    if hasattr(tree, "detach"):  # a torch tensor: its numbers, without importing torch here
        tree = tree.detach().cpu().contiguous().numpy()
    if len(arrays) >= len(ARRAYS) + MAX_MODEL_ARRAYS:
        raise ReplyRefused(f"reply refused: a model state of over {MAX_MODEL_ARRAYS} arrays")
    name = f"{MODEL_ARRAY}{len(arrays)}"
    arrays[name] = _numeric("model state", np.ascontiguousarray(tree))
    return {"__array__": name}


def as_tensors(state):
    """A decoded model state as its method made it: its arrays as torch tensors."""
    import torch

    if isinstance(state, dict):
        return {k: as_tensors(v) for k, v in state.items()}
    if isinstance(state, list):
        return [as_tensors(v) for v in state]
    return torch.from_numpy(state) if isinstance(state, np.ndarray) else state


def _state(tree, arrays):
    """The model state of its JSON and the reply's arrays (``_state_data``'s inverse);
    every array is used once."""
    if isinstance(tree, dict):
        if tree.keys() == {"__array__"}:
            if tree["__array__"] not in arrays:
                raise ReplyRefused("reply is not data: a model state names no array of it")
            return arrays.pop(tree["__array__"])
        return {k: _state(v, arrays) for k, v in tree.items()}
    if isinstance(tree, list):
        return [_state(v, arrays) for v in tree]
    return tree


def _segments(reply):
    """The segments of a reply: its header, its info and at most one per array."""
    segments, at = [], 0
    while at < len(reply):
        if len(segments) == 2 + len(ARRAYS) + MAX_MODEL_ARRAYS or at + 8 > len(reply):
            raise ReplyRefused("reply is not data: not a sequence of its segments")
        n = int.from_bytes(reply[at : at + 8], "little")
        if at + 8 + n > len(reply):
            raise ReplyRefused("reply is not data: a segment runs past its end")
        segments.append(reply[at + 8 : at + 8 + n])
        at += 8 + n
    if len(segments) < 2:
        raise ReplyRefused("reply is not data: not a sequence of its segments")
    return segments


def _unique(pairs):
    out = dict(pairs)
    if len(out) != len(pairs):
        raise ValueError("a key repeated in one object")
    return out


def _loads(what, data):
    try:
        return json.loads(data, object_pairs_hook=_unique)
    except (ValueError, RecursionError) as exc:
        raise ReplyRefused(f"reply is not data: {what} is not JSON ({exc})") from None


def _array(spec, data):
    """(name, array) of a header's ``[name, dtype, shape]`` and its segment's bytes."""
    if not (
        isinstance(spec, list)
        and len(spec) == 3
        and isinstance(spec[0], str)
        and (spec[0] in ARRAYS or spec[0].startswith(MODEL_ARRAY))
    ):
        raise ReplyRefused("reply is not data: an array's header is not [name, dtype, shape]")
    name, dtype, shape = spec
    if dtype not in NUMERIC_DTYPES:
        raise ReplyRefused(f"reply is not data: its {name} is of dtype {dtype!r}, not numbers")
    if not (
        isinstance(shape, list)
        and (len(shape) <= 3 or name.startswith(MODEL_ARRAY))
        and all(type(n) is int and n >= 0 for n in shape)
        and math.prod(shape) * np.dtype(dtype).itemsize == len(data)
    ):
        raise ReplyRefused(f"reply is not data: its {name}'s shape does not match its bytes")
    return name, np.frombuffer(data, dtype=dtype).reshape(shape).copy()


def _answer(value, info, arrays):
    """An "ok" answer's value: the estimate (M, 3) finite float64, cov None or (M, 3, 3),
    the causal audit's ``again`` None or (K, 3), info a dict, timings and n_params."""
    if not (
        isinstance(value, dict)
        and value.keys() == {"timing", "n_params", "model"}
        and isinstance(value["timing"], dict)
        and all(type(v) in (int, float, str) for v in value["timing"].values())
        and type(value["n_params"]) is int
        and isinstance(info, dict)
    ):
        raise ReplyRefused(
            "reply is not data: its answer is not of the form {timing, n_params, model}"
        )
    if "enu" not in arrays:
        raise ReplyRefused("reply refused: no estimate")
    enu = np.asarray(arrays["enu"], dtype=float)
    if enu.ndim != 2 or enu.shape[1] != 3:
        raise ReplyRefused(f"reply refused: the estimate is {enu.shape}, not (M, 3)")
    if not np.isfinite(enu).all():
        raise ReplyRefused("reply refused: the estimate is not finite")
    cov, again = arrays.get("cov"), arrays.get("again")
    if cov is not None and cov.shape != (len(enu), 3, 3):
        raise ReplyRefused(f"reply refused: the covariance is {cov.shape}, not (M, 3, 3)")
    if again is not None and (again.ndim != 2 or again.shape[1] != 3):
        raise ReplyRefused(f"reply refused: the causal audit's estimate is {again.shape}")
    model = _state(value["model"], arrays)
    if set(arrays) - set(ARRAYS):
        raise ReplyRefused("reply is not data: an array no part of it names")
    return {**value, "model": model, "enu": enu, "cov": cov, "again": again, "info": info}


def _about(value):
    """An "about" answer: its flags booleans, what the method declared strings or None."""
    if not (
        isinstance(value, dict)
        and value.keys() == {*_ABOUT_FLAGS, "model", "declared"}
        and all(type(value[k]) is bool for k in _ABOUT_FLAGS)
        and (value["model"] is None if not value["keeps"] else _model_facts(value["model"]))
        and isinstance(value["declared"], dict)
        and value["declared"].keys() == set(_DECLARED)
        and all(v is None or isinstance(v, str) for v in value["declared"].values())
    ):
        raise ReplyRefused("reply is not data: its about is not of the about's form")
    return value


def _model_facts(facts):
    """Whether a kept model's facts (insbench.protocol.api.model_facts) are of their form."""
    return (
        isinstance(facts, dict)
        and facts.keys() == set(_MODEL_FACTS)
        and isinstance(facts["name"], str)
        and isinstance(facts["config"], dict)
        and (facts["training_precision"] is None or isinstance(facts["training_precision"], str))
    )

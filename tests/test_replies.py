"""A method's reply is data: decoded without running its code, checked, exact
(insbench.protocol.reply). The hostile replies through the real method process and the CLI
are in tests/test_faults.py."""

import json
import pickle

import numpy as np
import pytest

import insbench as ib
from insbench.protocol.evaluate import evaluate
from insbench.protocol.reply import (
    MAX_INFO_BYTES,
    MAX_MODEL_ARRAYS,
    ReplyRefused,
    as_tensors,
    decode,
    encode,
    jsonable,
)


class _Opens:
    """Unpickled, it creates the file it names."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _answer(enu, cov=None, again=None, info=None, model=None):
    return "ok", {
        "enu": enu,
        "cov": cov,
        "again": again,
        "info": jsonable(info or {}),
        "timing": {"fit_s": 0.1, "model": "trained"},
        "n_params": 3,
        "model": model,
    }


def test_an_answer_comes_back_to_the_bit():
    bits = np.array([0.1, -0.0, 5e-324, np.nextafter(1.0, 2.0), 1e308, -7.25], dtype=float)
    enu = np.tile(bits, 2).reshape(4, 3)
    cov = np.arange(36, dtype=np.float32).reshape(4, 3, 3) / 7
    info = {"nan": float("nan"), "inf": -np.inf, "curve": np.float32([0.1, 0.2]), "d": {"k": 1}}
    kind, value = decode(encode(*_answer(enu, cov, enu[:2], info)))
    assert kind == "ok"
    assert value["enu"].dtype == np.float64 and value["enu"].tobytes() == enu.tobytes()
    assert value["cov"].dtype == np.float32 and value["cov"].tobytes() == cov.tobytes()
    assert value["again"].tobytes() == enu[:2].tobytes()
    assert value["enu"].flags.writeable
    # The record keeps what it kept: NaN and infinities as JSON's NaN and Infinity.
    assert json.dumps(value["info"]) == json.dumps(jsonable(info))
    assert value["timing"] == {"fit_s": 0.1, "model": "trained"} and value["n_params"] == 3


def test_a_trained_model_state_comes_back_as_data_to_the_bit():
    """A state as the shipped methods make it: tensors in nested dicts, numbers, strings,
    lists; back as torch tensors of the same dtype, shape and bits."""
    torch = pytest.importorskip("torch")
    state = {
        "normaliser": {"mean": torch.tensor([0.1, -0.0, 5e-324], dtype=torch.float64)},
        "regressor": {"w": torch.arange(24, dtype=torch.float32).reshape(2, 3, 4) / 7},
        "training": {"epochs": 3, "curve": [0.5, 0.25], "precision": "float32", "x": None},
    }
    model = decode(encode(*_answer(np.zeros((2, 3)), model=state)))[1]["model"]
    back = as_tensors(model)
    for part, key in (("normaliser", "mean"), ("regressor", "w")):
        a, b = state[part][key], back[part][key]
        assert (
            a.dtype == b.dtype and a.shape == b.shape and a.numpy().tobytes() == b.numpy().tobytes()
        )
    assert back["training"] == state["training"]


@pytest.mark.parametrize(
    ("state", "why"),
    [
        ({1: np.zeros(2)}, "a model state's key is not a string"),
        ({"w": np.array(["a"])}, "dtype <U1, not numbers"),
        ({"w": [object()]}, "dtype object, not numbers"),
    ],
)
def test_a_model_state_that_is_not_data_is_refused(state, why):
    with pytest.raises(ReplyRefused, match=why):
        encode(*_answer(np.zeros((2, 3)), model=state))


def test_a_reply_whose_model_names_no_array_or_leaves_one_is_refused():
    reply = encode(*_answer(np.zeros((2, 3)), model={"w": np.zeros(2)}))
    header = json.loads(reply[8 : 8 + int.from_bytes(reply[:8], "little")])
    for model, why in (({"w": {"__array__": "model.9"}}, "names no array"), (None, "no part")):
        forged = {**header, "value": {**header["value"], "model": model}}
        with pytest.raises(ReplyRefused, match=why):
            decode(_frames(forged, b"{}", *_arrays(reply)))


def _arrays(reply):
    """The array segments of a reply (after its header and info)."""
    out, at = [], 0
    while at < len(reply):
        n = int.from_bytes(reply[at : at + 8], "little")
        out.append(reply[at + 8 : at + 8 + n])
        at += 8 + n
    return out[2:]


def test_a_pickle_is_refused_and_never_runs(tmp_path):
    marker = tmp_path / "unpickled"
    evil = pickle.dumps(("ok", {"enu": _Opens(marker)}))
    with pytest.raises(ReplyRefused, match="reply is not data"):
        decode(evil)
    with pytest.raises(ReplyRefused, match="its enu is of dtype object, not numbers"):
        encode(*_answer(_Opens(marker)))
    assert not marker.exists()


def _frames(header, info=b"{}", *arrays):
    return b"".join(
        len(s).to_bytes(8, "little") + s for s in (json.dumps(header).encode(), info, *arrays)
    )


def _one_array(spec):
    """An "ok" reply of one array, ``spec`` its [name, dtype, shape], and 8 bytes."""
    header = {"kind": "ok", "value": {"timing": {}, "n_params": 1, "model": None}, "arrays": [spec]}
    return _frames(header, b"{}", b"\0" * 8)


@pytest.mark.parametrize(
    ("reply", "why"),
    [
        (b"", "not a sequence of its segments"),
        (_frames({"kind": "ok"}), "its header is not of the reply's form"),
        (_frames({"kind": "about", "value": {}, "arrays": []}), "its about is not"),
        (_frames({"kind": "failed", "value": 1, "arrays": []}), "message is not a string"),
        (_one_array(["enu", "|O", [1]]), "dtype '|O', not numbers"),
        (_one_array(["enu", "<f8", [9]]), "shape does not match its bytes"),
        (_frames({"kind": "ok", "value": 1, "arrays": []}, b"[" * 50_000), "info is not JSON"),
        (_frames({"kind": "ok", "value": 1, "arrays": []}, b'{"a": 1, "a": 2}'), "repeated"),
        (_frames({"kind": "ok", "value": 1, "arrays": []}, b"0" * (MAX_INFO_BYTES + 1)), "cap"),
        ((0).to_bytes(8, "little") * (6 + MAX_MODEL_ARRAYS), "not a sequence of its segments"),
    ],
)
def test_a_reply_not_of_its_form_is_refused(reply, why):
    with pytest.raises(ReplyRefused, match=why):
        decode(reply)


@pytest.mark.parametrize(
    ("answer", "why"),
    [
        (_answer(np.zeros((4, 2))), r"the estimate is \(4, 2\), not \(M, 3\)"),
        (_answer(np.full((4, 3), np.nan)), "the estimate is not finite"),
        (_answer(np.zeros((4, 3)), cov=np.zeros((4, 3))), "the covariance is"),
        (_answer(np.zeros((4, 3)), again=np.zeros(3)), "the causal audit's estimate"),
    ],
)
def test_an_estimate_not_of_its_shape_is_refused(answer, why):
    with pytest.raises(ReplyRefused, match=why):
        decode(encode(*answer))


def test_info_with_a_key_not_a_string_or_over_its_cap_is_refused():
    with pytest.raises(ReplyRefused, match=r"info key 1 \(int\) is not a string"):
        jsonable({1: 1.0, "a": 2.0})
    with pytest.raises(ReplyRefused, match=r"info key 2\.5 \(float\)"):
        jsonable({"inner": {2.5: 1.0}})
    with pytest.raises(ReplyRefused, match="bytes of JSON, over its cap of 65536"):
        encode(*_answer(np.zeros((1, 3)), info={"log": "x" * MAX_INFO_BYTES}))


def test_a_local_method_with_mixed_info_keys_fails_alone():
    """In the calling process too (a registered method): the row fails with one line, the
    methods after it are scored as alone."""

    class Mixed(ib.Method):
        name = "mixed-local"

        def predict(self, test):
            return ib.Estimate(enu=test.ins.enu[test.ins_index], info={1: 1.0, "a": 2.0})

    ib.register_method("mixed-local", Mixed)
    run = ib.build_run(ib.Scenario(duration_s=120.0), 0)
    results = evaluate(run, ["mixed-local", "raw-ins"], isolate=False)
    assert results["mixed-local"].status == "failed"
    assert results["mixed-local"].error == "reply refused: info key 1 (int) is not a string (JSON)"
    assert results["raw-ins"].status == "ok"
    alone = evaluate(run, ["raw-ins"], isolate=False)["raw-ins"].metrics
    assert json.dumps(results["raw-ins"].metrics) == json.dumps(alone)  # NaN as NaN

"""The Table 2 ConvNets, their trainer, the shared window features and the ridge control."""

import dataclasses

import numpy as np
import pytest
import torch

import insbench as ib
from insbench.learned.architectures import ARCHITECTURES
from insbench.learned.convnet import (
    BF16_DEPTHS,
    ConvNetDeep,
    ConvNetMedium,
    ConvNetShallow,
    count_parameters,
)
from insbench.learned.features import (
    MAX_WINDOW,
    Normaliser,
    make_windows,
    training_set,
    window_indices,
)
from insbench.learned.network import (
    TimeConv,
    TimePool,
    build_network,
    predict_network,
    train_network,
)

DEPTHS = ("shallow", "medium", "deep")
CLASSES = {"shallow": ConvNetShallow, "medium": ConvNetMedium, "deep": ConvNetDeep}
FAST = dict(max_epochs=2, patience=2)  # enough to exercise the trainer, not to converge

# Table 2, written out independently of insbench.convnet: (conv filters per pool block, FC).
TABLE_2 = {
    "shallow": ([[32], [64]], [128]),
    "medium": ([[32, 64], [128, 256]], [512, 256]),
    "deep": ([[32, 64], [128, 256], [512, 512], [1024, 1024]], [1024, 512, 256]),
}


def closed_form_params(depth, window):
    """Weights + biases: conv k=3 has 3 c_in c_out + c_out; every pool halves the length;
    the first FC layer sees c_last * length inputs; the output layer has 3 units."""
    blocks, fc = TABLE_2[depth]
    total, c_in, length = 0, 3, window
    for block in blocks:
        for c_out in block:
            total += 3 * c_in * c_out + c_out
            c_in = c_out
        length //= 2
    width = c_in * length
    for units in [*fc, 3]:
        total += width * units + units
        width = units
    return total


@pytest.fixture(scope="module")
def runs():
    """Short paper runs (150 train / 150 test epochs) for both splits."""
    return {
        split: ib.build_run(ib.Scenario(duration_s=300.0, split=split), seed=0)
        for split in ("temporal", "interleaved")
    }


@pytest.mark.parametrize("depth", DEPTHS)
@pytest.mark.parametrize("window", [16, 24, 37, 64])
def test_output_shape_per_depth_and_window(depth, window):
    net = build_network(depth, window)
    out = net(torch.zeros(5, window, 3))
    assert out.shape == (5, 3)


@pytest.mark.parametrize("length", [2, 3, 7, 16])
def test_time_layers_equal_torch_conv1d_and_maxpool1d(length):
    torch.manual_seed(0)
    conv, ours = torch.nn.Conv1d(5, 7, 3, padding="same"), TimeConv(5, 7)
    with torch.no_grad():  # tap j of Conv1d's (out, in, k) weight -> columns j*in ... of ours
        ours.weight.copy_(conv.weight.permute(0, 2, 1).reshape(7, 15))
        ours.bias.copy_(conv.bias)
    x = torch.randn(4, 5, length)  # channels first, as Conv1d reads it
    x_last = x.transpose(1, 2).contiguous()
    with torch.no_grad():
        torch.testing.assert_close(ours(x_last), conv(x).transpose(1, 2), rtol=0, atol=1e-6)
        pooled = TimePool()(x_last)
        torch.testing.assert_close(pooled, torch.nn.MaxPool1d(2)(x).transpose(1, 2))
    assert sum(p.numel() for p in ours.parameters()) == 3 * 5 * 7 + 7


@pytest.mark.parametrize(("depth", "minimum"), [("shallow", 4), ("medium", 4), ("deep", 16)])
def test_too_short_window_names_the_minimum(depth, minimum):
    build_network(depth, minimum)  # the minimum itself is accepted
    with pytest.raises(ib.InputError, match=rf"window = {minimum - 1}: .*in \[{minimum}, 4096\]"):
        build_network(depth, minimum - 1)
    with pytest.raises(ib.InputError, match=rf"in \[{minimum}, "):
        ib.make_method(f"convnet-{depth}", window=minimum - 1)


@pytest.mark.parametrize("depth", DEPTHS)
def test_parameter_count_is_the_closed_form(depth):
    expected = closed_form_params(depth, 64)
    net = build_network(depth, 64)
    assert sum(p.numel() for p in net.parameters()) == expected
    assert CLASSES[depth]().n_params == expected


def test_closed_form_spot_value():
    # shallow, W = 64: conv 3->32 (320), conv 32->64 (6208), FC 64*16->128 (131200), out 387
    assert closed_form_params("shallow", 64) == 320 + 6208 + 131200 + 387


def _torch_count(depth, window, n_in, n_out):
    with torch.device("meta"):
        net = build_network(depth, window, n_in, n_out)
    return sum(p.numel() for p in net.parameters())


@pytest.mark.parametrize("depth", DEPTHS)
@pytest.mark.parametrize(("n_in", "n_out"), [(3, 3), (9, 6), (14, 6), (1, 1)])
def test_parameter_count_without_torch_is_torchs_count(depth, n_in, n_out):
    # count_parameters reads Table 2's widths (what `list` shows without importing torch).
    minimum = ARCHITECTURES[depth].min_window
    for window in (minimum, minimum + 1, 2 * minimum - 1, 37, 64, 100, MAX_WINDOW):
        expected = _torch_count(depth, window, n_in, n_out)
        assert count_parameters(depth, window, n_in, n_out) == expected, window


@pytest.mark.parametrize("depth", [*DEPTHS, "wide"])
@pytest.mark.parametrize("window", [-1, 0, 3, 15, MAX_WINDOW + 1, 2.5, True])
def test_parameter_count_refuses_what_build_network_refuses(depth, window):
    outcomes = []
    for count in (count_parameters, lambda *args: _torch_count(*args, 3, 3)):
        try:
            outcomes.append(count(depth, window))
        except ib.InputError as exc:
            outcomes.append(str(exc))
    assert outcomes[0] == outcomes[1]


@pytest.mark.slow
def test_training_reduces_validation_loss():
    # A learnable map: the target is the mean of the window plus a fixed mix of its last sample.
    gen = np.random.default_rng(0)
    x = np.cumsum(gen.standard_normal((300, 16, 3)), axis=1) / 4.0
    mix = np.array([[1.0, 0.5, 0.0], [0.0, 1.0, -0.5], [0.3, 0.0, 1.0]])
    y = x.mean(axis=1) + x[:, -1, :] @ mix
    y = (y - y.mean(axis=0)) / y.std(axis=0)
    torch.manual_seed(0)
    net = build_network("shallow", 16)
    record = train_network(net, x, y, max_epochs=20, patience=20, seed=0)
    assert record["best_val_loss"] < 0.5 * record["initial_val_loss"]
    assert record["epochs_run"] == 20 and 1 <= record["best_epoch"] <= 20
    assert record["train_loss"][-1] < record["train_loss"][0]
    assert (record["n_train"], record["n_val"]) == (240, 60)


@pytest.mark.slow
def test_bf16_training_learns_as_float32_does_and_keeps_float32_weights():
    # The same learnable map as above; bf16 autocast rounds the products, not the weights.
    gen = np.random.default_rng(0)
    x = np.cumsum(gen.standard_normal((300, 16, 3)), axis=1) / 4.0
    y = x.mean(axis=1) + x[:, -1, :]
    y = (y - y.mean(axis=0)) / y.std(axis=0)
    best = {}
    for precision in ("float32", "bfloat16"):
        torch.manual_seed(0)
        net = build_network("medium", 16)
        record = train_network(net, x, y, max_epochs=15, patience=15, seed=0, precision=precision)
        assert all(p.dtype == torch.float32 for p in net.parameters())
        best[precision] = record["best_val_loss"]
        assert best[precision] < 0.2 * record["initial_val_loss"]
    assert best["bfloat16"] == pytest.approx(best["float32"], rel=0.5)
    assert best["bfloat16"] != best["float32"]  # it did run in another precision
    assert BF16_DEPTHS == ("medium", "deep")


@pytest.mark.slow
def test_a_windows_prediction_does_not_depend_on_the_windows_after_it():
    # Batches are padded to one shape: a prefix predicts bit-identically (the causality audit
    # of the learned methods compares exactly that).
    torch.manual_seed(0)
    net = build_network("deep", 16)
    x = np.random.default_rng(2).standard_normal((700, 16, 3))
    whole, _ = predict_network(net, x)
    for n in (1, 2, 255, 300):
        part, _ = predict_network(net, x[:n])
        if n > 1:
            assert np.array_equal(part, whole[:n]), n
        else:  # one window runs alone, the filter's per-epoch call: always that same shape
            assert np.array_equal(part, predict_network(net, x[:1])[0])


def test_trainer_restores_the_best_epoch_and_stops_early():
    gen = np.random.default_rng(1)
    x, y = gen.standard_normal((120, 16, 3)), gen.standard_normal((120, 3))  # nothing to learn
    torch.manual_seed(0)
    net = build_network("shallow", 16)
    record = train_network(net, x, y, max_epochs=50, patience=3, seed=0)
    history = record["val_loss"]
    assert record["epochs_run"] < 50
    # the best trained epoch, even where no epoch beats the untrained weights
    assert record["best_val_loss"] == min(history) and record["best_epoch"] >= 1
    assert record["epochs_run"] - record["best_epoch"] == 3
    # the weights in the net are those of the best epoch
    xv = torch.from_numpy(x[-record["n_val"] :].astype(np.float32))
    yv = torch.from_numpy(y[-record["n_val"] :].astype(np.float32))
    with torch.inference_mode():
        loss = torch.nn.functional.mse_loss(net(xv), yv).item()
    assert loss == pytest.approx(record["best_val_loss"], rel=1e-5)


def test_same_seed_same_predictions_different_seed_different_weights(runs):
    train, test = runs["temporal"].episodes()
    a = ConvNetShallow(random_state=3, **FAST).fit(train)
    b = ConvNetShallow(random_state=3, **FAST).fit(train)
    c = ConvNetShallow(random_state=4, **FAST).fit(train)
    np.testing.assert_allclose(a.predict(test).enu, b.predict(test).enu, rtol=0, atol=1e-6)
    wa, wc = a.net_.state_dict(), c.net_.state_dict()
    assert any(not torch.equal(wa[k], wc[k]) for k in wa)


def test_seeding_leaves_the_global_torch_rng_alone(runs):
    train, _ = runs["temporal"].episodes()
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    ConvNetShallow(**FAST).fit(train)
    assert torch.equal(torch.rand(3), expected)


def _shift_ins_after(episode, k, shift_m):
    """The episode with its INS positions after index k moved by shift_m (3,) m; the rows up
    to k are kept bit for bit."""
    ins = episode.ins
    lla = ins.lla.copy()
    lla[k + 1 :] = ib.enu_to_lla(ins.enu[k + 1 :] + shift_m, ins.origin_lla)
    return dataclasses.replace(episode, ins=dataclasses.replace(ins, lla=lla))


@pytest.mark.parametrize("features", ["absolute", "relative"])
def test_normaliser_sees_training_epochs_only(runs, features):
    run = runs["temporal"]
    train, test = run.episodes()
    # A training episode whose INS runs to the end of the run, as a user might hand in.
    long_train = dataclasses.replace(train, ins=test.ins)
    stats = Normaliser().fit(*training_set(long_train, 64, features))
    # Change only the test span's INS (every epoch after the last training epoch).
    last = train.ins_index[-1]
    changed = _shift_ins_after(long_train, last, np.array([5e3, -3e3, 1e3]))
    assert not np.allclose(changed.ins.enu[last + 1 :], test.ins.enu[last + 1 :])
    again = Normaliser().fit(*training_set(changed, 64, features))
    for key in ("input_mean_", "input_std_", "target_mean_", "target_std_"):
        np.testing.assert_array_equal(getattr(again, key), getattr(stats, key))
    # ...and predicting does not refit: the method keeps its training statistics.
    method = ib.make_method("ridge", features=features).fit(train)
    before = method.normaliser_.input_mean_.copy()
    method.predict(_shift_ins_after(test, last, np.array([5e3, -3e3, 1e3])))
    np.testing.assert_array_equal(method.normaliser_.input_mean_, before)
    np.testing.assert_allclose(before, stats.input_mean_, rtol=1e-12)


def test_windows_end_at_the_epoch_and_pad_the_start(runs):
    train, _ = runs["temporal"].episodes()
    idx = window_indices(np.array([0, 2, 100]), 4)
    np.testing.assert_array_equal(idx, [[0, 0, 0, 0], [0, 0, 1, 2], [97, 98, 99, 100]])
    windows, base = make_windows(train, 8, "absolute")
    enu = train.ins.enu
    np.testing.assert_array_equal(windows[:, -1], enu[train.ins_index])
    np.testing.assert_array_equal(base, 0.0)
    rel, last = make_windows(train, 8, "relative")
    np.testing.assert_allclose(rel + last[:, None, :], windows)
    np.testing.assert_array_equal(rel[:, -1], 0.0)
    _, targets = training_set(train, 8, "relative")
    np.testing.assert_allclose(targets, train.fixes.enu - enu[train.ins_index])


def test_unavailable_fixes_are_not_trained_on(runs):
    train, _ = runs["temporal"].episodes()
    mask = np.ones(len(train.t), dtype=bool)
    mask[::3] = False
    fixes = dataclasses.replace(train.fixes, available=mask)
    windows, targets = training_set(dataclasses.replace(train, fixes=fixes), 16)
    assert len(windows) == len(targets) == mask.sum()
    np.testing.assert_array_equal(targets, train.fixes.enu[mask])


@pytest.mark.parametrize("split", ["temporal", "interleaved"])
@pytest.mark.parametrize(
    ("name", "params"),
    [
        ("convnet-shallow", FAST),
        ("convnet-medium", FAST),
        ("convnet-deep", dict(max_epochs=1, patience=1)),
        ("ridge", {}),
    ],
)
@pytest.mark.slow
def test_end_to_end_both_splits(runs, split, name, params):
    run = runs[split]
    train, test = run.episodes()
    method = ib.make_method(name, random_state=0, n_threads=2, **params)
    est = method.fit(train).predict(test)
    assert est.enu.shape == (len(test.t), 3) == run.truth_enu.shape
    assert np.all(np.isfinite(est.enu))
    raw = ib.score(test.ins.enu[test.ins_index], run.truth_enu)["rmse_3d"]
    metrics = ib.score(est.enu, run.truth_enu, raw)
    assert np.isfinite(metrics["rmse_3d"])
    info = est.info
    assert info["n_params"] == method.n_params > 0
    assert info["train_wall_s"] > 0 and info["train_cpu_s"] >= 0
    assert info["infer_ms_per_window"] > 0
    if name != "ridge":
        assert 1 <= info["epochs_run"] <= params["max_epochs"]
        assert np.isfinite(info["best_val_loss"])


def test_relative_features_predict_corrections(runs):
    run = runs["temporal"]
    train, test = run.episodes()
    w = 16
    # Trained on corrections fix - INS, from windows that end at zero...
    windows, targets = training_set(train, w, "relative")
    ok = train.fixes.available
    ins_train = train.ins.enu[train.ins_index]
    np.testing.assert_allclose(targets, train.fixes.enu[ok] - ins_train[ok], atol=1e-9)
    assert np.all(windows[:, -1, :] == 0.0)
    # ... whereas the paper's absolute mapping targets the fix itself.
    assert np.allclose(training_set(train, w, "absolute")[1], train.fixes.enu[ok])
    # The estimate is the INS plus the model's correction.
    method = ib.make_method("ridge", window=w, features="relative").fit(train)
    x, base = make_windows(test, w, "relative")
    np.testing.assert_array_equal(base, test.ins.enu[test.ins_index])
    scaled = method.normaliser_.inputs(x).reshape(len(x), -1)
    correction = method.normaliser_.inverse_targets(method.model_.predict(scaled))
    np.testing.assert_allclose(method.predict(test).enu, base + correction, rtol=1e-12)


def test_ridge_is_a_linear_map_of_the_flattened_window(runs):
    train, test = runs["interleaved"].episodes()
    method = ib.make_method("ridge", window=8).fit(train)
    assert method.n_params == 3 * 8 * 3 + 3
    x, base = make_windows(test, 8)
    scaled = method.normaliser_.inputs(x).reshape(len(x), -1)
    expected = method.normaliser_.inverse_targets(
        scaled @ method.model_.coef_.T + method.model_.intercept_
    )
    np.testing.assert_allclose(method.predict(test).enu, base + expected, rtol=1e-9)


@pytest.mark.parametrize(
    ("params", "key"),
    [
        (dict(features="spectral"), "features"),
        (dict(max_epochs=0), "max_epochs"),
        (dict(patience=1.5), "patience"),
        (dict(learning_rate=-1.0), "learning_rate"),
        (dict(val_fraction=1.0), "val_fraction"),
        (dict(random_state=None), "random_state"),
        (dict(precision="float16"), "precision"),
    ],
)
def test_bad_parameters_name_the_key(params, key):
    with pytest.raises(ib.InputError, match=key):
        ConvNetShallow(**params)


def test_predict_before_fit_is_a_clear_error(runs):
    _, test = runs["temporal"].episodes()
    with pytest.raises(ib.InputError, match="before fit"):
        ConvNetShallow().predict(test)


def test_config_round_trips_the_parameters():
    method = ib.make_method("convnet-deep", random_state=7, n_threads=2, window=32)
    config = method.get_config()
    assert config["window"] == 32 and config["random_state"] == 7 and config["n_threads"] == 2
    assert type(method)(**config).n_params == method.n_params

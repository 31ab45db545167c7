"""insbench.testing.check_method: it passes every shipped method and names each broken rule."""

import numpy as np
import pytest

import insbench as ib
from insbench.protocol import registry
from insbench.testing import MethodCheckError, check_method

# Smaller settings where a shipped default needs more data than the tiny runs hold: the paper
# ConvNets' window, one epoch of training, the coasting learners' training outages.
SMALL = {
    "ridge": {"window": 16},
    "convnet-shallow": {"window": 16, "max_epochs": 1},
    "convnet-medium": {"window": 16, "max_epochs": 1},
    "convnet-deep": {"window": 16, "max_epochs": 1},
}
COAST = {"horizon_s": 60.0, "convergence_s": 60.0}


def small(name):
    params = SMALL.get(name, {"max_epochs": 1} if name.startswith("convnet") else {})
    return params | (COAST if name.endswith("-coast") else {})


@pytest.mark.slow
@pytest.mark.parametrize("name", registry.available_methods())
def test_every_shipped_method_passes(name):
    check_method(name, **small(name))


class _Last(ib.Method):
    """The last fix before each epoch: causal, a valid method to break one rule at a time."""

    name = "last"
    protocols = ("outage",)

    def predict(self, test):
        ok = test.fixes.available
        k = np.searchsorted(test.fixes.t[ok], test.t, side="right") - 1
        return ib.Estimate(enu=np.array(test.fixes.enu[ok][np.maximum(k, 0)]))


class _Interpolator(_Last):
    """Interpolates the fixes on both sides of an outage: it reads fixes from after it."""

    def predict(self, test):
        ok = test.fixes.available
        columns = [np.interp(test.t, test.fixes.t[ok], test.fixes.enu[ok, i]) for i in range(3)]
        return ib.Estimate(enu=np.stack(columns, axis=1))


class _Unstored(_Last):
    def __init__(self, gain=1.0):
        self.g = gain


class _NoSelf(_Last):
    learns = True

    def fit(self, train):
        self.fitted_ = True

    def predict(self, test):
        ib.check_fitted(self, "fitted_")
        return super().predict(test)


class _Unguarded(_Last):
    learns = True

    def fit(self, train):
        return self


class _BadShape(_Last):
    def predict(self, test):
        return ib.Estimate(enu=super().predict(test).enu[:, :2])


class _BadRole(_Last):
    role = "winner"


class _MixedKeys(_Last):
    def predict(self, test):
        return ib.Estimate(enu=super().predict(test).enu, info={1: 1.0, "a": 2.0})


@pytest.mark.parametrize(
    ("factory", "rule"),
    [
        (_Interpolator, "not causal: its estimate inside outage 0"),
        (_Unstored, "parameter 'gain' must be stored as such"),
        (_NoSelf, "fit must return self"),
        (_Unguarded, "predict before fit must raise NotFittedError"),
        (_BadShape, "Estimate.enu has shape"),
        (_BadRole, "role = 'winner'"),
        (_MixedKeys, "info key 1 .int. is not a string"),
    ],
)
def test_each_broken_rule_is_named(monkeypatch, factory, rule):
    monkeypatch.setitem(registry._registered, "probe", factory)
    with pytest.raises(MethodCheckError, match=rule):
        check_method("probe")


def test_a_valid_plugin_passes(monkeypatch):
    monkeypatch.setitem(registry._registered, "probe", _Last)
    check_method("probe")

"""The look shared by the report's figures and the Rerun recordings: one colour and line
style per method, and which curve is drawn for each.

Colours follow the seed paper (reference red, shallow blue, medium green, deep magenta); every
other method gets a neutral colour and its own line style.
"""

import zlib

import numpy as np

REFERENCE_COLOR = "red"
GNSS_COLOR = "#f4a582"
RAW_INS = "raw-ins"
# (colour, line style) of the methods insbench ships; the three depths keep the paper's colours.
_STYLES = {
    "raw-ins": ("black", "-"),
    "oracle": ("#8c564b", ":"),
    "last-fix": ("#17becf", "-."),
    "ekf": ("#555555", "--"),
    "ekf-sf": ("#8a8a8a", "-."),
    "ekf-nhc": ("#ff7f0e", "-"),
    "const-vel": ("#2ca02c", ":"),
    "ridge": ("#a6761d", "--"),
    "convnet-shallow": ("blue", "-"),
    "convnet-medium": ("green", "-"),
    "convnet-deep": ("magenta", "-"),
    # The outage protocol's learned families: the depths' colours, a line style per family.
    "ridge-ekf": ("#a6761d", "-"),
    "convnet-shallow-ekf": ("blue", "--"),
    "convnet-medium-ekf": ("green", "--"),
    "convnet-deep-ekf": ("magenta", "--"),
    "ridge-coast": ("#a6761d", ":"),
    "convnet-shallow-coast": ("blue", ":"),
    "convnet-medium-coast": ("green", ":"),
    "convnet-deep-coast": ("magenta", ":"),
}
_NEUTRAL = (("#6b6b47", "-."), ("#7a5c58", ":"), ("#4f5d6b", "--"), ("#9c8f7a", "-"))


def method_style(name):
    """(colour, line style) of a method; unknown methods get a stable neutral pair."""
    if name in _STYLES:
        return _STYLES[name]
    return _NEUTRAL[zlib.crc32(name.encode()) % len(_NEUTRAL)]


def drawn_estimates(n_epochs, test_idx, ins_enu, method_enu, raw_is_free_ins=True):
    """{name: (epoch indices, ENU (K, 3))} of the curves drawn per method.

    In the paper protocol raw-ins is the free INS itself, so it is drawn from the free-INS
    positions over the whole run (whether or not it was scored); every other method (and, in
    the outage protocol, ``raw_is_free_ins = False``, raw-ins too) at the scored epochs it
    estimated.
    """
    if not raw_is_free_ins:
        return {
            name: (np.asarray(test_idx), np.asarray(enu, dtype=float))
            for name, enu in method_enu.items()
        }
    out = {RAW_INS: (np.arange(n_epochs), np.asarray(ins_enu, dtype=float))}
    out.update(
        (name, (np.asarray(test_idx), np.asarray(enu, dtype=float)))
        for name, enu in method_enu.items()
        if name != RAW_INS
    )
    return out


def at_scored(idx, enu, test_idx):
    """The rows of positions enu (at epoch indices idx) that fall on the scored epochs."""
    return enu[np.searchsorted(idx, test_idx)]


def drawing_order(names):
    """Methods in drawing order: shipped methods in palette order, then the rest by name."""
    known = [m for m in _STYLES if m in names]
    return known + sorted(set(names) - set(known))

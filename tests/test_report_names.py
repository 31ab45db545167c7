"""The outputs know no method names: a row is drawn and tabled by what its method declares
(role, family, regressor), and the reference rows are the suite's [comparisons]."""

import numpy as np
import pandas as pd
import pytest

from insbench.harness.config import ConfigError, parse_suite
from insbench.outputs import figures, tables
from insbench.outputs.declared import STATED, Comparisons
from insbench.outputs.leaderboard import leaderboard, outage_leaderboard
from insbench.outputs.style import Look
from insbench.protocol.metrics import METRICS, OUTAGE_METRICS

GROUP = dict(
    scenario_id="o",
    protocol="outage",
    family="land",
    grade="tactical",
    unmodelled="none",
    ideal="none",
    split="cross",
    leaky=False,
    duration_s=3600.0,
    truth="simulated",
    truth_sigma_m=0.0,
)
# The default reference rows and learned rows, and unfamiliar names for the same rows.
RENAMED = {
    "ekf": "filter-a",
    "ekf-nhc": "filter-b",
    "raw-ins": "plain-ins",
    "oracle": "floor-row",
    "convnet-shallow-ekf": "tiny-hybrid",
    "convnet-deep-ekf": "huge-hybrid",
    "ridge-coast": "linear-coaster",
}
ROLE = {"ekf": "classical", "ekf-nhc": "classical", "raw-ins": "classical", "oracle": "reference"}
DECLARED = {
    "convnet-shallow-ekf": ("velocity-ekf", "shallow"),
    "convnet-deep-ekf": ("velocity-ekf", "deep"),
    "ridge-coast": ("coast", "ridge"),
}
THEIRS = Comparisons(
    baseline="filter-a",
    constrained="filter-b",
    pure_ins="plain-ins",
    floor="floor-row",
    bars=("filter-a", "filter-b"),
    primary=("tiny-hybrid",),
)
TODAYS = Comparisons(bars=("ekf", "ekf-nhc"), primary=("convnet-shallow-ekf",))
END_H = {  # per method: a seed's end errors of its two 60 s outages (m)
    "ekf": [10.0, 20.0],
    "ekf-nhc": [8.0, 12.0],
    "raw-ins": [30.0, 50.0],
    "oracle": [1.0, 2.0],
    "convnet-shallow-ekf": [6.0, 9.0],
    "convnet-deep-ekf": [9.0, 14.0],
    "ridge-coast": [12.0, 25.0],
}

SAME = {m: m for m in END_H}


def _outage_tables(names):
    """(runs, outages) of one scenario group, each method under names[method], with its
    declarations in the runs table."""
    runs, rows = [], []
    for method, ends in END_H.items():
        family, regressor = DECLARED.get(method, (None, None))
        for seed in range(6):
            scale = 1.0 + 0.1 * seed * (1 + len(method) % 3)
            runs.append(
                {
                    **GROUP,
                    "seed": seed,
                    "method": names[method],
                    "draw": 0,
                    "status": "ok",
                    "role": ROLE.get(method, "learned"),
                    "method_family": family,
                    "regressor": regressor,
                    "reference": ROLE.get(method) == "reference",
                    "n_params": 0,
                    "causal_change_m": 0.0,
                    "error": "",
                    "predict_s": 1.0,
                    "precision": "",
                }
            )
            for k, e in enumerate(ends):
                rows.append(
                    {
                        **GROUP,
                        "seed": seed,
                        "method": names[method],
                        "draw": 0,
                        "outage": k,
                        "outage_s": 60.0,
                        **{m: e * scale for m in OUTAGE_METRICS},
                    }
                )
    return pd.DataFrame(runs), pd.DataFrame(rows)


def _boards():
    today = outage_leaderboard(*_outage_tables(SAME), {"o": (60.0,)}, TODAYS)
    theirs = outage_leaderboard(*_outage_tables(RENAMED), {"o": (60.0,)}, THEIRS)
    return today, theirs


def test_the_reference_rows_are_the_comparisons_whatever_their_names():
    today, theirs = _boards()
    named = theirs.assign(method=theirs.method.map({v: k for k, v in RENAMED.items()}))
    named = named.assign(bar=named.bar.map(lambda b: {v: k for k, v in RENAMED.items()}.get(b, b)))
    columns = [
        "rank",
        "improvement_vs_ekf_pct",
        "improvement_vs_ekf_nhc_pct",
        "improvement_vs_raw_pct",
        "win_rate_vs_ekf",
        "p_value_vs_ekf",
        "p_value_vs_ekf_nhc",
        "below_floor",
        "below_floor_p",
        "bar",
        "effect_vs_bar_pct",
        "p_value_vs_bar",
        "primary",
        "p_holm",
    ]
    pd.testing.assert_frame_equal(
        today.set_index("method")[columns],
        named.set_index("method").loc[today.method, columns],
    )
    mine = today.set_index("method").loc["convnet-shallow-ekf"]
    assert mine.improvement_vs_ekf_pct > 0 and mine.bar == "ekf-nhc" and mine.primary


def test_a_suite_names_its_baseline_and_gets_its_columns_against_it():
    suite = parse_suite(
        {
            "suite": {"name": "against-sf"},
            "scenario": [
                {"protocol": "outage", "methods": ["ekf", "ekf-sf", "oracle", "ridge-ekf"]}
            ],
            "comparisons": {"baseline": "ekf-sf"},
        }
    )
    assert suite.comparisons.baseline == "ekf-sf" and suite.comparisons.floor == "oracle"
    assert suite.to_dict()["comparisons"]["baseline"] == "ekf-sf"
    assert Comparisons.from_dict(suite.to_dict()["comparisons"]) == suite.comparisons
    assert Comparisons.from_dict({"primary": [], "bars": [], "draws": "all"}) == STATED
    # ekf-sf here has the numbers ekf-nhc has in today's table.
    sf = {**SAME, "ekf-nhc": "ekf-sf"}
    board = outage_leaderboard(*_outage_tables(sf), {"o": (60.0,)}, suite.comparisons)
    today = outage_leaderboard(*_outage_tables(SAME), {"o": (60.0,)})
    mine, nhc = (b.set_index("method").loc["convnet-shallow-ekf"] for b in (board, today))
    assert mine.improvement_vs_ekf_pct == nhc.improvement_vs_ekf_nhc_pct
    assert mine.p_value_vs_ekf == nhc.p_value_vs_ekf_nhc
    assert mine.improvement_vs_ekf_pct != nhc.improvement_vs_ekf_pct


@pytest.mark.parametrize(
    "bad, message",
    [
        ({"baseline": "ekf-sff"}, "comparisons.baseline = 'ekf-sff': must be a classical method"),
        ({"floor": "ekf"}, "comparisons.floor = 'ekf': is a classical row; floor must be a"),
        ({"pure_ins": "ridge-ekf"}, "comparisons.pure_ins = 'ridge-ekf': is a learned row"),
        ({"constrained": ["ekf"]}, "comparisons.constrained = \\['ekf'\\]: must be a classical"),
        ({"baseline_row": "ekf"}, "comparisons.baseline_row = 'ekf': unknown key"),
    ],
)
def test_a_bad_reference_row_is_refused_in_one_line(bad, message):
    data = {
        "suite": {"name": "bad"},
        "scenario": [{"protocol": "outage", "methods": ["ekf", "raw-ins", "oracle", "ridge-ekf"]}],
        "comparisons": bad,
    }
    with pytest.raises(ConfigError, match=message) as err:
        parse_suite(data)
    assert "\n" not in str(err.value)


def _paper_board(names):
    """A paper-protocol leaderboard group of the three ConvNet depths (under names), declared
    learned rows of the window family, beside the pure INS and the baseline."""
    rows = []
    for k, depth in enumerate(("shallow", "medium", "deep")):
        rows.append(
            dict(
                method=names[f"convnet-{depth}"],
                role="learned",
                method_family="window",
                regressor=depth,
                params=10 ** (3 + k),
                train_s_median=1.0 + k,
                train_cpu_s_median=2.0 + k,
                epochs_run_median=5.0,
                rmse_avg3=100.0 / (k + 1),
                **{f"rmse_{a}": 10.0 * (k + 1) + i for i, a in enumerate("enu")},
            )
        )
    for m, role in (("raw-ins", "classical"), ("ekf", "classical")):
        rows.append(dict(method=names[m], role=role, rmse_avg3=500.0, params=0))
    return pd.DataFrame(rows)


def test_the_depth_figure_and_the_papers_tables_read_the_declared_depth():
    names = {m: m for m in ("convnet-shallow", "convnet-medium", "convnet-deep", "raw-ins", "ekf")}
    other = {**names, "convnet-shallow": "s", "convnet-medium": "m", "convnet-deep": "d"}
    other |= {"raw-ins": "plain-ins", "ekf": "filter-a"}
    theirs = Comparisons(pure_ins="plain-ins", baseline="filter-a")

    def drawn(board, comparisons):
        fig = figures.depth_figure(board, Look.of(board, comparisons))
        bars = [[p.get_height() for p in ax.patches] for ax in fig.axes]
        colours = [p.get_facecolor() for p in fig.axes[0].patches]
        lines = [(ln.get_label(), list(ln.get_ydata())) for ln in fig.axes[2].get_lines()]
        labels = [t.get_text() for t in fig.axes[0].get_xticklabels()]
        return bars, colours, [y for _, y in lines], labels

    assert drawn(_paper_board(names), STATED) == drawn(_paper_board(other), theirs)
    _, colours, lines, labels = drawn(_paper_board(other), theirs)
    assert labels == ["shallow", "medium", "deep"] and len(lines) == 3  # paper, INS, baseline
    today, mine = tables.paper_tables(_paper_board(names)), tables.paper_tables(_paper_board(other))
    for old, new in (("convnet-shallow", "s"), ("convnet-medium", "m"), ("convnet-deep", "d")):
        today = today.replace(f"`{old}`", f"`{new}`")
    assert today == mine and "(23.63)" in mine and "| 7.6 |" in mine


def test_learned_rows_take_their_regressors_colour_and_their_familys_line():
    look = Look(
        {
            "alpha": {"role": "learned", "method_family": "velocity-ekf", "regressor": "deep"},
            "beta": {"role": "learned", "method_family": "window", "regressor": "shallow"},
            "gamma": {"role": "ablation", "method_family": "velocity-ekf", "regressor": "deep"},
        }
    )
    assert look.style("alpha") == ("magenta", "--") and look.style("beta") == ("blue", "-")
    assert look.style("gamma") not in (look.style("alpha"), ("magenta", "-"))
    order = look.order({"gamma", "alpha", "beta", "oracle", "ekf", "raw-ins", "zeta"})
    assert order == ["raw-ins", "oracle", "ekf", "beta", "alpha", "gamma", "zeta"]
    renamed = Look({}, Comparisons(floor="floor-row", pure_ins="plain-ins"))
    assert renamed.style("floor-row") == look.style("oracle")
    assert renamed.order({"floor-row", "plain-ins"}) == ["plain-ins", "floor-row"]


def test_the_paper_leaderboard_pairs_with_the_comparisons_baseline():
    def runs(baseline):
        rows = []
        for method, values in (("oracle", 5.0), (baseline, 10.0), ("mine", 8.0)):
            for seed in range(4):
                row = {**GROUP, "protocol": "paper", "scenario_id": "s", "seed": seed}
                row.update(method=method, status="ok", reference=method == "oracle", n_params=0)
                row.update({m: values + seed for m in METRICS})
                row.update(fit_s=1.0, predict_s=0.1, train_cpu_s=np.nan, epochs_run=np.nan)
                row.update(below_floor=False, role="classical")
                rows.append(row)
        return pd.DataFrame(rows)

    today = leaderboard(runs("ekf")).set_index("method").loc["mine"]
    theirs = leaderboard(runs("filter-a"), Comparisons(baseline="filter-a"))
    assert theirs.set_index("method").loc["mine"].win_rate_vs_ekf == today.win_rate_vs_ekf == 1.0

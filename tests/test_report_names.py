"""The report knows no method names: a learned row is drawn and tabled by what its method
declares (role, family, regressor), the reference rows are the suite's [comparisons]."""

import pandas as pd

from insbench.outputs import figures, tables
from insbench.outputs.declared import STATED, Comparisons
from insbench.outputs.style import Look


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

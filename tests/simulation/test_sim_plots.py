"""The plots of ``gspnr simulate`` (gspnr_cli.simulation.plots): what is drawn, against values
computed by hand or directly with numpy, and the groupings of transitions into tasks."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import invoke
from gspnr_cli.errors import GspnrError
from gspnr_cli.io import load_net
from gspnr_cli.model.patterns import name_pattern
from gspnr_cli.simulation.plots import (ALL_TRACKED, MAX_ROWS, firings_figure, group_transitions,
                                        panel_data, reward_figure)


def test_name_pattern_replaces_whole_words_only():
    assert name_pattern("FinishedInspect_P1_High", {"node": "P1", "battery": "High"}) == \
        "FinishedInspect_<node>_<battery>"
    assert name_pattern("GoL1-L3", {"from": "L1", "to": "L3"}) == "Go<from>-<to>"
    assert name_pattern("GoP10-P1", {"from": "P10", "to": "P1"}) == "Go<from>-<to>"
    assert name_pattern("Hallway_Hall", {"node": "Hall"}) == "Hallway_<node>"   # not inside a word
    assert name_pattern("Plain", {}) == "Plain"


@pytest.fixture(scope="module")
def rooms():
    return load_net("models/cleaning_rooms.yaml")


def _names(net, groups):
    return {title: sorted(net.transitions[t] for t in ts) for title, ts in groups}


def test_groupings_of_a_mission(rooms):
    """models/cleaning_rooms.yaml: rooms L1..L3, two templates (navigation per edge, room per node)."""
    tracked = [i for i, n in enumerate(rooms.transitions) if n.startswith(("FinishedMop", "FinishedVacuum", "Go"))]
    by_pattern = _names(rooms, group_transitions(rooms, tracked, []))     # the default for a mission
    assert by_pattern == {"FinishedMop_<node>": ["FinishedMop_L1", "FinishedMop_L2", "FinishedMop_L3"],
                          "FinishedVacuum_<node>": ["FinishedVacuum_L1", "FinishedVacuum_L2", "FinishedVacuum_L3"],
                          "Go<from>-<to>": ["GoL1-L2", "GoL1-L3", "GoL2-L1", "GoL3-L1"]}
    by_template = _names(rooms, group_transitions(rooms, tracked, ["template"]))
    assert by_template == {"room": by_pattern["FinishedMop_<node>"] + by_pattern["FinishedVacuum_<node>"],
                           "navigation": by_pattern["Go<from>-<to>"]}
    by_node = _names(rooms, group_transitions(rooms, tracked, ["node"]))
    assert by_node == {"L1": ["FinishedMop_L1", "FinishedVacuum_L1"], "L2": ["FinishedMop_L2", "FinishedVacuum_L2"],
                       "L3": ["FinishedMop_L3", "FinishedVacuum_L3"], "between nodes": by_pattern["Go<from>-<to>"]}
    assert _names(rooms, group_transitions(rooms, tracked, ["transition"])) == \
        {rooms.transitions[t]: [rooms.transitions[t]] for t in tracked}
    globbed = _names(rooms, group_transitions(rooms, tracked, ["Finished*_L1", "mops=FinishedMop_*"]))
    assert globbed == {"Finished*_L1": ["FinishedMop_L1", "FinishedVacuum_L1"], "mops": by_pattern["FinishedMop_<node>"]}
    with pytest.raises(GspnrError, match="group_by Nothing_\\*: matches no transition") as e:
        group_transitions(rooms, tracked, ["Nothing_*"])
    assert e.value.as_options().startswith("--group-by Nothing_*: matches no transition")  # the CLI's words


def test_a_net_without_templates_groups_per_transition():
    net = load_net("models/navigation_manual.yaml")
    tracked = list(range(net.n_transitions))
    assert [g for g, _ in group_transitions(net, tracked, [])] == list(net.transitions)


def test_panel_data_by_hand():
    times = np.array([0.0, 1.0, 2.0])
    values = np.array([[0, 1, 2], [0, 3, 4]])
    d = panel_data(times, values)
    assert d["mean"].tolist() == [0.0, 2.0, 3.0]
    # two runs a < b: numpy's linear quantile q(p) = a + p (b - a)
    assert np.allclose(d["lo"], [0.0, 1 + 0.05 * 2, 2 + 0.05 * 2]) and np.allclose(d["hi"], [0.0, 1 + 0.95 * 2, 2 + 0.95 * 2])
    assert d["rate_t"].tolist() == [0.0, 1.0, 2.0] and d["rate"].tolist() == [2.0, 1.0]
    d = panel_data(times, values, bins=1)           # one interval: (3 - 0) / 2
    assert d["rate_t"].tolist() == [0.0, 2.0] and d["rate"].tolist() == [1.5]


def test_count_bands_stay_within_the_counts_range():
    """Counts of rare firings: mean - std goes below zero (the old band), the 5 % quantile does not."""
    rng = np.random.default_rng(3)
    counts = np.cumsum(rng.random((200, 50)) < 0.01, axis=1).astype(float)
    d = panel_data(np.linspace(0, 49, 50), counts)
    assert (counts.mean(0) - counts.std(0, ddof=1)).min() < 0
    assert d["lo"].min() >= 0 and d["hi"].max() <= counts.max()
    assert np.allclose(d["lo"], np.quantile(counts, 0.05, axis=0))


def test_firings_figure_draws_each_row_twice_with_one_legend_and_distinct_styles():
    times = np.linspace(0.0, 10.0, 11)
    a = np.tile(np.arange(11.0), (4, 1))
    rows = [(f"task{k}", {"policy A": a * (k + 1), "policy B": a}) for k in range(MAX_ROWS + 2)]
    fig = firings_figure(times, rows)
    assert len(fig.axes) == 2 * MAX_ROWS                  # the first MAX_ROWS rows: cumulative, rate
    titles = [ax.get_title() for ax in fig.axes]
    assert titles[:4] == ["task0: cumulative", "task0: rate", "task1: cumulative", "task1: rate"]
    assert fig._suptitle.get_text().endswith(f"\nfirst {MAX_ROWS} of {MAX_ROWS + 2} rows (group_by to choose)")
    # the command line's wording names the option (simulate -o DIR draws firings.png with it)
    from gspnr_cli.errors import options_text
    assert firings_figure(times, rows, wording=options_text)._suptitle.get_text() == \
        fig._suptitle.get_text().replace("(group_by to choose)", "(--group-by to choose)")
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["policy A", "policy B"]
    assert all(ax.get_legend() is None for ax in fig.axes)
    means = {ln.get_label(): ln for ln in fig.axes[0].lines if not ln.get_label().startswith("_")}
    assert means["policy A"].get_linestyle() != means["policy B"].get_linestyle()
    assert means["policy A"].get_ydata().tolist() == list(range(11))
    # the rate panel: policy A of row 1 rises by 2 per unit of time
    steps = [p for p in fig.axes[3].patches]
    assert np.allclose(steps[0].get_data().values, 2.0)
    fig = reward_figure(times, {"p": -a})
    assert fig.axes[0].lines[-1].get_ydata().tolist() == [-x for x in range(11)]


def test_cli_group_by_draws_the_tasks(tmp_path):
    args = ["simulate", "models/navigation.yaml", "-p", "random", "--runs", "5", "--horizon", "100", "--seed", "1",
            "--grid", "10", "--group-by", "template", "--group-by", "goes=Go*"]
    out, again = tmp_path / "sim", tmp_path / "again"
    r = invoke(*args, "-o", str(out))
    assert r.exit_code == 0, r.output
    assert invoke(*args, "-o", str(again)).exit_code == 0
    assert (out / "firings.png").read_bytes() == (again / "firings.png").read_bytes()
    assert "firings:GoL1-L2" in (out / "timeseries.csv").read_text()   # the glob's transitions are tracked
    r = invoke("simulate", "models/navigation.yaml", "--runs", "5", "--horizon", "100", "--group-by", "Nope*",
               "-o", str(tmp_path / "bad"))
    assert r.exit_code == 2 and "--group-by Nope*: matches no transition" in r.output
    assert not (tmp_path / "bad").exists()
    assert ALL_TRACKED == "all tracked"


def test_firing_axes_start_at_zero_and_the_head_leaves_no_gap():
    """Firings far from zero (100..110 over the run): both of a row's y axes still start at 0
    (less a thin margin) and keep the data in view; the reward panels keep negative values. The
    panels' top sits just under the head (title and legend: HEAD_IN inches), not a second head's
    height lower."""
    from gspnr_cli.simulation.plots import HEAD_IN, ROW_IN

    times = np.linspace(0.0, 10.0, 11)
    counts = np.tile(100.0 + np.arange(11.0), (3, 1))
    fig = firings_figure(times, [("task", {"p": counts})])
    for ax in fig.axes:
        lo, hi = ax.get_ylim()
        assert hi > 0.0 and -0.05 * hi <= lo < 0.0         # zero, less a thin margin (a line at 0 shows)
    assert fig.axes[0].get_ylim()[1] >= counts.max()
    assert fig.axes[1].get_ylim()[1] >= 1.0              # the rate: one firing per unit of time
    fig = reward_figure(times, {"p": -counts})
    assert fig.axes[0].get_ylim()[0] <= -counts.max()
    height = HEAD_IN + ROW_IN
    top_in = (1.0 - fig.axes[0].get_position().y1) * height   # inches above the panels (title included)
    assert top_in < HEAD_IN + 0.35                        # the head and a panel title's line, no more


def test_a_cooperative_transition_is_grouped_where_its_robots_are():
    """models/inspection_team.yaml: ``Upload`` takes the rover at Base (its one robot input place,
    read from the net's arcs here) and refills resources at every mast; ``--group-by node`` puts
    it under Base, and a move (``Drive_<from>_<to>``, ``Fly_<from>_<to>_<battery>``) stays
    between nodes."""
    net = load_net("models/inspection_team.yaml")
    up = net.transitions.index("Upload")
    robot_in = [net.places[p] for p in net.pre[up].indices.tolist() if not net.places[p].startswith("r.")]
    assert robot_in == ["Base_Rover"]
    groups = dict(group_transitions(net, list(range(net.n_transitions)), ["node"]))
    [home] = [title for title, ts in groups.items() if up in ts]
    assert home == "Base"
    moves = [t for t, n in enumerate(net.transitions) if n.startswith(("Drive_", "Fly_"))]
    assert moves and all(t in groups["between nodes"] for t in moves)

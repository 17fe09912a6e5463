"""Every figure a verb draws reads on its own: labelled axes with units, a legend entry for
every mark, state labels rendered as math, no text printed over other text, no empty panel.

Each figure is drawn from real data (a design's report, a search, a simulated sweep replayed,
a recorded run's bag) and inspected through matplotlib's own objects, then written to a file.
"""
import itertools
import re

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from muaori_ros.commands.plot import read_run                      # noqa: E402
from muaori_ros.commands.states import describe_states               # noqa: E402
from muaori_ros.design.search import describe_result, make_evaluator, run_search  # noqa: E402
from muaori_ros.io.pump_log import read_pump_log, write_pump_log     # noqa: E402
from muaori_ros.model.actuator import load_actuator                  # noqa: E402
from muaori_ros.model.library import load_library                    # noqa: E402
from muaori_ros.plots import DOUBLE_COLUMN_IN, SINGLE_COLUMN_IN, overlapping_texts  # noqa: E402
from muaori_ros.plots.design import psi_figure                       # noqa: E402
from muaori_ros.plots.replay import replay_figure                    # noqa: E402
from muaori_ros.plots.run import run_figure                          # noqa: E402
from muaori_ros.plots.states import states_figure                    # noqa: E402
from muaori_ros.runner import run_scene                              # noqa: E402
from muaori_ros.scene import load_scene                              # noqa: E402
from tests.cli import muaori                                         # noqa: E402
from tests.sim_traces import simulate                                # noqa: E402

UNIT = re.compile(r"\((mm|kPa|deg|mL|s)\)|\(h = module height\)|module heights h|\$\|\|")
STATE_TICK = re.compile(r"^\$s\^\{[01]+\}\$$")


def _marks(axes):
    """(artist, label) of everything drawn with data: lines, scatter collections."""
    marks = [(line, line.get_label()) for line in axes.get_lines() if len(line.get_xdata())]
    marks += [(c, c.get_label()) for c in axes.collections
              if len(getattr(c, "get_offsets", lambda: [])()) or hasattr(c, "_offsets3d")]
    return marks


def _texts_overlap(figure, axes):
    figure.canvas.draw()
    renderer = figure.canvas.get_renderer()
    boxes = [t.get_window_extent(renderer) for t in axes.texts if t.get_visible() and t.get_text().strip()]
    return [(a, b) for a, b in itertools.combinations(boxes, 2) if a.overlaps(b)]


def assert_readable(figure, *, panels: int, keyed_by_first: bool = False):
    """The checks every figure must pass; returns its visible axes for figure-specific ones.
    `keyed_by_first`: the panels after the first are close-ups that the first's legend keys."""
    shown = [a for a in figure.axes if a.get_visible()]
    assert len(shown) == panels
    title = figure.get_suptitle() if hasattr(figure, "get_suptitle") else ""
    assert not title.rstrip().endswith(":")
    for axes in shown:
        assert _marks(axes) or axes.patches or axes.texts, f"empty panel {axes.get_title()!r}"
        assert axes.get_title(), "every panel has a title"
        if axes.axison:
            labels = [axes.get_xlabel(), axes.get_ylabel()]
            if hasattr(axes, "get_zlabel"):
                labels.append(axes.get_zlabel())
            assert all(labels), f"unlabelled axis in {axes.get_title()!r}: {labels}"
        legend = axes.get_legend()
        if keyed_by_first and axes is not shown[0]:
            continue
        assert legend is not None and legend.get_texts(), f"no legend in {axes.get_title()!r}"
        assert all(t.get_text().strip() for t in legend.get_texts())
        for artist, label in _marks(axes):
            assert not label.startswith("_"), f"a mark without a legend entry in {axes.get_title()!r}"
        assert not _texts_overlap(figure, axes), f"text over text in {axes.get_title()!r}"
    # nothing overlaps anywhere at the printed size: ticks, labels, titles, legends
    assert overlapping_texts(figure) == []
    return shown


@pytest.mark.parametrize("design", ["paper_3unit", "[2//1;3\\\\4;4//2]", "paper_2unit", "[K;K]"])
def test_states_figure_reads_on_its_own(design, tmp_path):
    import matplotlib.pyplot as plt
    report = describe_states(load_actuator(design))
    figure = states_figure(report)
    diagram, space, tips = assert_readable(figure, panels=3)
    shown = [t.get_text() for t in diagram.texts if t.get_text() and t.get_visible()]
    states = sorted(f"${s}$" for s in report["states"])
    assert sorted(t for t in shown if t.startswith("$s^")) == states      # rendered as math
    # each arrow labelled, as in the paper, with p+ or p- of its group and the threshold
    arrows = [t for t in diagram.texts if t.get_text().startswith("$p^")]
    assert len(arrows) == len(report["transitions"])
    for label, transition in zip(arrows, report["transitions"]):
        assert f"{transition['threshold_kpa']:+.1f}" in label.get_text()
        assert ("$p^+" if transition["direction"] == "+" else "$p^-") in label.get_text()
    legend = " ".join(t.get_text() for t in diagram.get_legend().get_texts())
    assert all(f"{t['threshold_kpa']:+.1f}" in legend for t in report["transitions"])
    assert UNIT.search(space.get_xlabel()) and UNIT.search(space.get_ylabel())
    space_legend = [t.get_text() for t in space.get_legend().get_texts()]
    assert [t for t in space_legend if t.startswith("state")] == \
        [f"state ${s}$" for s in report["states"]]
    assert "base centre (origin)" in [t.get_text() for t in tips.get_legend().get_texts()]
    assert tips.get_aspect() == 1.0                                      # one scale, x and y
    assert all(UNIT.search(label) for label in (tips.get_xlabel(), tips.get_ylabel()))
    assert figure.get_size_inches()[0] == pytest.approx(DOUBLE_COLUMN_IN)
    figure.savefig(tmp_path / "states.png")
    plt.close(figure)


@pytest.mark.parametrize("objective, targets, axis", [
    ("psi", [(-9.67, -4.42, 47.49), (-11.69, -20.73, 41.61)], r"$\Psi$: mean target error"),
    ("theta", None, r"lean $\theta_{act}$ (deg)")])
def test_design_figure_defines_psi_or_names_the_lean(objective, targets, axis):
    import matplotlib.pyplot as plt
    evaluator = make_evaluator(load_library(), objective, targets, "discrete", 9)
    result = run_search(evaluator, "greedy", n_u=1, n_max=3)
    report = describe_result(result, evaluator)
    figure = psi_figure([report])
    (axes,) = assert_readable(figure, panels=1)
    assert axis in axes.get_ylabel() and axes.get_xlabel() == "number of modules n"
    assert list(axes.get_xticks()) == [b["n"] for b in report["per_n"]]   # ticks where n was tried
    assert figure.get_size_inches()[0] == pytest.approx(SINGLE_COLUMN_IN)
    if targets:   # the title defines Psi; the legend says what the best design misses by
        assert r"\Psi = " in axes.get_title()
        worst = max(m["distance_mm"] for m in report["matches"])
        assert any(f"by {worst:.1f} mm" in t.get_text() for t in axes.get_legend().get_texts())
    values = axes.get_lines()[0].get_ydata()
    assert (np.asarray(values) > 0).all()          # the lean drawn as a lean, not as -theta
    plt.close(figure)


@pytest.fixture(scope="module")
def replayed(tmp_path_factory):
    folder = tmp_path_factory.mktemp("replay")
    logs = []
    for seed in (1, 2):
        trace = simulate("[2//1;3//2;4//3]", seed=seed, rate=20.0)
        logs.append(write_pump_log(folder / f"sweep{seed}.csv", trace.t_s, trace.volume_ml,
                                   trace.pressure_kpa))
    report = muaori("replay", *logs, "--design", "[2//1;3//2;4//3]", "--json", timeout=300,
                    check_json=True)
    return logs, report


def test_replay_figure_keys_each_group_and_log_in_the_legend_without_overprinting(replayed):
    import matplotlib.pyplot as plt
    logs, report = replayed
    traces = [(p.name, log.t_s, log.volume_ml, log.pressure_kpa) for p, log in
              ((p, read_pump_log(p)) for p in logs)]
    figure = replay_figure(traces, report["events"], title="replay")
    events = report["events"]
    axes, *close_ups = assert_readable(figure, panels=1 + min(6, len(events)), keyed_by_first=True)
    assert axes.get_xlabel() == "pumped volume (mL)" and "(kPa)" in axes.get_ylabel()
    legend = [t.get_text() for t in axes.get_legend().get_texts()]
    for kind in ("inflation", "deflation"):               # the two directions drawn apart
        assert f"{kind} (sensor), sweep1.csv" in legend and f"{kind} (sensor), sweep2.csv" in legend
    groups = {e["group_delta_mm"] for e in events}
    assert all(any(rf"$\Delta$ = {g} mm" in t for t in legend) for g in groups)
    numbers = [t.get_text() for t in axes.texts]
    assert numbers == [str(k) for k in range(1, len(close_ups) + 1)]     # each close-up numbered
    # each close-up spans seconds around its snap, and its marker sits on the sensor trace
    for panel, event in zip(close_ups, sorted(events, key=lambda e: (e["log"], e["t_s"]))):
        (x, y), = panel.collections[0].get_offsets()
        assert x == 0.0 and y == pytest.approx(event["sensor_pressure_kpa"])
        assert np.ptp(panel.get_lines()[0].get_xdata()) > 4.0
    assert figure.get_size_inches()[0] == pytest.approx(DOUBLE_COLUMN_IN)
    plt.close(figure)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    folder = tmp_path_factory.mktemp("runs")
    run_scene(load_scene("demo"), folder / "demo", duration_s=160.0)
    run_scene(load_scene("sweep"), folder / "sweep", duration_s=60.0)
    return folder


def test_run_figure_of_a_closed_loop_run_labels_states_snaps_and_goals(recorded):
    import matplotlib.pyplot as plt
    run = read_run(recorded / "demo")
    figure = run_figure(run)
    pressure, state, tips = assert_readable(figure, panels=3)
    assert pressure.get_ylabel() == "gauge pressure (kPa)" and state.get_xlabel() == "time (s)"
    ticks = [t.get_text() for t in state.get_yticklabels()]
    assert ticks == [f"${run['state_labels'][s]}$" for s in sorted(run["state_labels"])]
    assert all(STATE_TICK.match(t) for t in ticks)          # only states seen, as math
    legend = [t.get_text() for t in tips.get_legend().get_texts()]
    assert any(t.startswith("P1: point goal $s^{10}$, z ") and ": reached, tip came within" in t
               for t in legend)
    assert "markers" not in pressure.get_title()
    assert tips.get_aspect() == 1.0 and figure.get_size_inches()[0] == pytest.approx(DOUBLE_COLUMN_IN)
    # each leg of the tour is shaded and named; goal labels sit next to their markers
    assert [t.get_text() for t in pressure.texts] == [f"P{k}" for k in range(1, len(run["plans"]) + 1)]
    for label in tips.texts:
        assert label.xy == tuple(run["plans"][int(label.get_text()[1:]) - 1]["tip_mm"][:2])
    # the sequencer meets each set-point without hunting (issue 24) ...
    assert not run["holds"]
    plt.close(figure)
    # ... and where a run's does, the band at the held set-point is explained: the sequencer
    # re-approaching it in bursts
    first = run["plans"][0]["t_s"]
    run["holds"] = [{"start_s": first + 10.0, "end_s": first + 40.0, "setpoint_kpa": "19.100", "approaches": 9}]
    figure = run_figure(run)
    key = [t.get_text() for t in figure.axes[0].get_legend().get_texts()]
    assert any(t.startswith("sequencer re-approaching a set-point") and "R q" in t for t in key)
    plt.close(figure)


def test_run_figure_of_a_sweep_has_no_empty_panels(recorded):
    import matplotlib.pyplot as plt
    run = read_run(recorded / "sweep")
    assert not run["state_bits"] and not run["tips_mm"]      # no estimator in the sweep
    figure = run_figure(run)
    (pressure,) = assert_readable(figure, panels=1)
    assert pressure.get_xlabel() == "time (s)"
    assert figure.get_suptitle() == "run sweep: paper_2unit"   # the design from the bag's metadata
    plt.close(figure)

"""`muaori run` progress: against the end that will stop the run, never silent for long."""
import pytest

from muaori_ros.commands.run import ProgressLines
from muaori_ros.model.actuator import load_actuator
from muaori_ros.nodes.sweep import planned_volume_ml
from muaori_ros.runner import Progress


class FakeWall:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_lines_come_at_each_tenth_and_at_least_every_few_wall_seconds(capsys):
    wall = FakeWall()
    lines = ProgressLines(every_s=2.0, clock=wall)
    for k in range(0, 101):               # 100 slices of the planner's 200 predicted seconds
        wall.t = 0.5 * k                  # half a wall second per slice
        lines(Progress(k, 1000.0, (2.0 * k, 200.0, "s of the plan (leg 1/1)")))
    printed = capsys.readouterr().err.splitlines()
    assert printed[0] == "muaori run: 0.0 / 200.0 s of the plan (leg 1/1), 0.0 s run"
    assert printed[-1].startswith("muaori run: 200.0 / 200.0 s of the plan")
    # measured against the plan's 200 s, not the scene's 1000 s
    assert all("/ 200.0 s of the plan" in line for line in printed)
    # a slice every 0.5 s of wall time: a line at least every 4 slices (2 s)
    assert len(printed) >= 100 // 4


def test_without_an_until_node_the_scene_length_is_the_end(capsys):
    wall = FakeWall()
    lines = ProgressLines(every_s=1e9, clock=wall)
    for k in range(0, 21):
        lines(Progress(float(k), 20.0))
    printed = capsys.readouterr().err.splitlines()
    assert len(printed) == 11 and printed[-1] == "muaori run:    20.0 / 20 s"


def test_the_sweep_plans_the_volume_of_its_turns_on_the_model():
    actuator = load_actuator("paper_2unit")
    up_down = planned_volume_ml(actuator, [0.0, 45.0, -40.0, 0.0])
    # inflating past both groups' p+ pops both (volume up), the fall past both p- pops both in
    all_out = float(actuator.cavity_volume_ml(3, 45.0)) - float(actuator.cavity_volume_ml(0, 0.0))
    assert up_down > all_out > 0
    assert planned_volume_ml(actuator, [0.0, 45.0, -40.0, 45.0, -40.0, 0.0]) > up_down
    # a sweep that stays below every threshold moves only the elastic volume, both ways
    small = planned_volume_ml(actuator, [0.0, 5.0, 0.0])
    assert small == pytest.approx(2 * (float(actuator.cavity_volume_ml(0, 5.0))
                                       - float(actuator.cavity_volume_ml(0, 0.0))))


def test_the_report_lists_every_path_when_targets_came_beyond_the_tour(capsys):
    """A live run's viewer target (or a ROS target) runs a path the tour did not plan: the
    report's table of paths shows it beside the tour's, finished or not."""
    from muaori_ros.commands.run import print_report
    target = {"target_mm": [3.48, -6.1, 43.19], "planned_state": "s^{10}", "reached_state": "s^{10}",
              "reached_tip_mm": [3.4, -6.0, 43.3], "error_mm": 0.3, "seconds": 147.0}
    report = {"scene": "demo", "hardware": "sim", "sim_seconds": 1000.0, "wall_seconds": 10.0,
              "stopped": "duration", "topics": {"/muaori/plan": 2}, "targets": [target], "faults": [],
              "bag": "runs/x/bag",
              "paths": [{"started_s": 1.0, "waypoints": 2, "phase": "done", "snaps_expected": 1,
                         "snaps_confirmed": 1, "fault": None},
                        {"started_s": 715.1, "waypoints": 3, "snaps_expected": 2}]}
    print_report(report)
    out = capsys.readouterr().out
    assert "path started (s)" in out
    assert [line.split() for line in out.splitlines() if line.startswith(("1.0 ", "715.1 "))] == \
        [["1.0", "2", "done", "1/1", "-", "-"], ["715.1", "3", "not", "ended", "0/2", "-", "-"]]   # outcome: not reported
    report["paths"] = report["paths"][:1]
    print_report(report)
    assert "path started (s)" not in capsys.readouterr().out   # the tour's own paths only

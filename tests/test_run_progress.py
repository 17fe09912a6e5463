"""`muaori run` progress: against the end that will stop the run, never silent for long."""
import pytest

from muaori_ros.commands.progress import ProgressDisplay
from muaori_ros.commands.run import RunProgress
from muaori_ros.model.actuator import load_actuator
from muaori_ros.nodes.sweep import planned_volume_ml
from muaori_ros.runner import Progress


class FakeWall:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def _demo_scene():
    from muaori_ros.scene import load_scene
    return load_scene("demo")


def _planner_tour(k):
    """The planner's (done, total, what) at slice k: its total moves when leg 1 ends late."""
    if k < 60:
        return 2.0 * k, 200.0, "s of the plan (leg 1/2)"
    return 2.0 * k, 200.0 + (k - 60) * 0.5 if k < 100 else 220.0, "s of the plan (leg 2/2)"


def test_in_a_pipe_a_line_every_few_wall_seconds_never_past_100_percent_until_the_end():
    import io
    stream, wall = io.StringIO(), FakeWall()
    display = ProgressDisplay("muaori run demo", stream=stream, every_s=5.0, clock=wall)
    progress = RunProgress(_demo_scene(), display)
    for k in range(0, 121):               # one slice per half second of wall time
        wall.t = 0.5 * k
        progress(Progress(k, 2000.0, _planner_tour(k)))
    display.close(finished=True)
    lines = stream.getvalue().splitlines()
    assert "\r" not in stream.getvalue()
    assert len(lines) == 60 // 5 + 1 + 1                  # every 5 s of wall, and the end
    percents = [float(line.split(":")[1].strip().rstrip("%")) for line in lines]
    assert percents == sorted(percents) and max(percents[:-1]) < 100 and percents[-1] == 100
    assert lines[0] == ("muaori run demo:   0%: 0 of 200 simulated s of the plan (leg 1/2); "
                        "0 simulated s run; 0 s wall")
    assert "simulated s of the plan (leg 2/2); 60 simulated s run; 30 s wall, about " in lines[6]
    assert lines[6].endswith(" s wall left")


def test_a_run_that_stops_short_stays_where_it_stopped():
    import io
    stream, wall = io.StringIO(), FakeWall()
    display = ProgressDisplay("muaori run demo", stream=stream, every_s=1e9, clock=wall)
    RunProgress(_demo_scene(), display)(Progress(5.0, 20.0))
    display.close(finished=False)
    assert stream.getvalue().splitlines()[-1].startswith(
        "muaori run demo:  25%: 5 of 20 simulated s of the scene's length")


def test_on_a_terminal_a_tqdm_bar_redraws_in_place():
    import io
    stream = io.StringIO()
    display = ProgressDisplay("muaori run demo", stream=stream, terminal=True)
    for k in range(0, 11):
        display.update(k / 10 * 1.5, f"{k} of 10 simulated s")   # a share past 1 is clamped
    display.close(finished=True)
    text = stream.getvalue()
    assert text.count("\r") >= 2 and "|" in text
    assert "100%|" in text.rsplit("\r", 2)[-2] + text.rsplit("\r", 1)[-1]
    assert " 99%|" in text or "100%|" in text and "wall" in text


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


def test_a_run_that_never_started_shows_no_progress_and_its_start_names_no_total_yet():
    import io
    stream, wall = io.StringIO(), FakeWall()
    ProgressDisplay("muaori run demo", stream=stream, clock=wall).close(finished=False)
    assert stream.getvalue() == ""          # a scene that failed to build: only its error line
    display = ProgressDisplay("muaori run demo", stream=stream, every_s=1e9, clock=wall)
    RunProgress(_demo_scene(), display)(Progress(0.0, 2000.0))    # the graph built, no plan yet
    assert stream.getvalue().startswith("muaori run demo:   0%: starting (the planner gives the "
                                        "total once it has planned)")
    assert "2000" not in stream.getvalue()


def test_the_table_says_believed_not_reached_of_a_leg_that_ended_in_a_missing_snap(capsys):
    """fault_no_snap's leg (its JSON as `muaori run` wrote it): the sequencer named the missing
    snap, the belief still leans to the planned state; the table gives that as a belief with its
    probability, and never the word reached for it."""
    from muaori_ros.commands.run import print_report
    target = {"target_mm": None, "planned_state": "s^{11}", "predicted_tip_mm": [-0.04, -0.83, 48.77],
              "started_s": 1.0, "seconds": 468.1, "reached_state": "s^{11}",
              "reached_tip_mm": [-0.04, -0.84, 48.78], "success": False,
              "outcome": "missing_snap", "fault": "missing_snap"}
    report = {"scene": "fault_no_snap", "hardware": "sim", "sim_seconds": 470.0, "wall_seconds": 3.0,
              "stopped": "fault: sequencer: no snap confirmed", "topics": {"/muaori/plan": 1},
              "targets": [target], "faults": [], "bag": "runs/x/bag",
              "paths": [{"started_s": 1.0, "waypoints": 2, "phase": "safe", "snaps_expected": 2,
                         "snaps_confirmed": 1, "outcome": "missing_snap", "probability": 0.659,
                         "fault": {"kind": "missing_snap", "message": "no snap", "t_s": 252.35}}]}
    print_report(report)
    out = capsys.readouterr().out.splitlines()
    header = next(line for line in out if line.startswith("target "))
    row = next(line for line in out if line.startswith("state s^{11}"))
    assert header.split()[:3] == ["target", "planned", "believed"] and "reached" not in header
    assert "s^{11} (p 0.66)" in row and row.split()[-1] == "missing_snap"
    assert "reached" not in row

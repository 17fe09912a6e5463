"""The planner and sequencer nodes in the in-process graph with the sim and estimator nodes:
targets over the topic, the plan service, the reach action (feedback, cancel), rejections,
and `muaori run` of a closed-loop scene."""
import json
import math

import numpy as np
import pytest
import yaml

from muaori_ros.io import messages, topics
from muaori_ros.io.bag import read_bag
from muaori_ros.runner import build_graph, run_scene
from muaori_ros.scene import load_scene
from tests.cli import muaori

FAST = 30.0   # mL/min, the sim pump's top rate: short runs


def scene_file(tmp_path, planner=None, sim=None, name="closed_loop"):
    scene = {
        "name": name, "design": "paper_2unit", "seed": 1, "hardware": "sim",
        "duration_s": 400, "until": "planner",
        # the tube's resistance the estimator and the sequencer share (without it the snaps'
        # pressures carry the tube's offset at 30 mL/min, and the set-points too)
        "parameter_files": ["params/stack.yaml"], "parameters": {"flow_ml_min": FAST},
        "nodes": {
            "sim": {"parameter_files": ["params/sim.yaml"],
                    "parameters": {"mode": "quasi-static", "sample_period_s": 0.05,
                                   "syringe_capacity_ml": 100.0, "syringe_fill_ml": 60.0,
                                   "max_volume_ml": 55.0, "min_volume_ml": -35.0, **(sim or {})}},
            "estimator": {},
            "planner": {"parameters": {"syringe_capacity_ml": 100.0,
                                       "start_delay_s": 0.5, **(planner or {})}},
            "sequencer": {},
        }}
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(scene))
    return path


@pytest.fixture
def graph(tmp_path):
    graph = build_graph(load_scene(scene_file(tmp_path)))
    graph.run_until(1.0)     # first samples, belief and pump status
    yield graph
    graph.shutdown()


def node(graph, name):
    return graph.nodes[name][0]


def publish_target(graph, frame, xyz):
    runtime_publisher = graph.nodes["planner"][1].publisher(topics.TARGET)
    runtime_publisher.publish(messages.point_stamped(graph.now_s(), frame, xyz))


def test_targets_that_are_nan_in_another_frame_or_out_of_reach_are_rejected_and_the_planner_stays_ready(graph):
    planner, sequencer = node(graph, "planner"), node(graph, "sequencer")
    publish_target(graph, "world", (0.0, 0.0, 48.0))
    publish_target(graph, "muaori_base", (math.nan, 0.0, 48.0))
    publish_target(graph, "muaori_base", (0.0, 0.0, 300.0))
    graph.run_until(2.0)
    reasons = planner.rejections
    assert len(reasons) == 3
    assert "frame 'world'" in reasons[0] and "finite" in reasons[1] and "out of reach" in reasons[2]
    assert sequencer.sequencer is None
    # still ready: a reachable target is planned and executed
    goal = tuple(node(graph, "planner").actuator.pose(1, -5.0).tip_mm)
    publish_target(graph, "muaori_base", goal)
    graph.run_until(200.0)
    assert sequencer.sequencer is not None and sequencer.sequencer.phase == "done"
    assert node(graph, "estimator").estimator.state == 1
    assert sequencer.report()["snaps_confirmed"] == sequencer.report()["snaps_expected"] == 1


def test_the_reach_action_reports_feedback_and_its_result(graph):
    results, feedback = [], []
    goal = messages.reach_goal(target_state="10")
    graph.send_goal(topics.REACH_ACTION, goal, lambda status, result: results.append((status, result)),
                    feedback.append)
    graph.run_until(200.0)
    assert results and results[0][0] == "succeeded", results
    assert results[0][1].reached_label == "s^{10}"
    assert {f.phase for f in feedback} >= {"approach", "settle"}
    assert {f.waypoint_index for f in feedback} == {0, 1} and {f.waypoints_total for f in feedback} == {2}


def test_a_reach_goal_that_cannot_be_planned_is_aborted_with_the_reason(graph):
    results = []
    goal = messages.reach_goal(messages.point_stamped(0.0, "muaori_base", (0.0, 0.0, 500.0)))
    graph.send_goal(topics.REACH_ACTION, goal, lambda status, result: results.append((status, result)))
    graph.run_until(3.0)
    assert results[0][0] == "aborted" and "out of reach" in results[0][1].message
    assert node(graph, "sequencer").sequencer is None


def test_cancelling_the_reach_action_stops_the_pump_and_returns_towards_zero(graph):
    results = []
    handle = graph.send_goal(topics.REACH_ACTION, messages.reach_goal(target_state="11"),
                             lambda status, result: results.append((status, result)))
    graph.run_until(30.0)
    assert node(graph, "sim").plant.cavity_pressure_kpa > 5.0
    handle.request_cancel()
    graph.run_until(120.0)
    assert results[0][0] == "canceled"
    plant = node(graph, "sim").plant
    assert plant.commanded_flow_ml_min == 0.0 and abs(plant.cavity_pressure_kpa) < 1.5
    assert node(graph, "sequencer").sequencer.fault.kind == "cancelled"


def test_muaori_run_reports_targets_snaps_and_faults_of_a_closed_loop_scene(tmp_path, capsys):
    target = "3.48, -6.1, 43.19"      # s^{10} at -5 kPa, to the hundredth of a mm
    scene = scene_file(tmp_path, planner={"targets_mm": target})
    report = muaori("run", scene, "--out", tmp_path / "out", "--json", check_json=True, timeout=300)
    assert report["stopped"] == "planner finished" and report["tour"] == "done"
    (leg,) = report["targets"]
    assert leg["target_mm"] == [3.48, -6.1, 43.19]
    assert leg["planned_state"] == "s^{10}" and leg["predicted_error_mm"] < 0.01
    assert leg["reached_state"] == leg["planned_state"]
    assert leg["error_mm"] == pytest.approx(leg["predicted_error_mm"], abs=0.3)
    assert leg["seconds"] > 0
    assert report["snaps_expected"] == report["snaps_confirmed"] >= 1
    assert report["faults"] == []
    assert report["topics"]["/muaori/sequencer/status"] > 0 and report["bag"].endswith("bag")
    # the table for people carries each target's reached state and error
    from muaori_ros.commands.run import print_report
    print_report(report)
    row = next(line for line in capsys.readouterr().out.splitlines()
               if line.startswith("(3.48, -6.10, 43.19) mm"))
    assert row.split()[4:6] == ["s^{10}", "s^{10}"] and f"{leg['error_mm']:.2f}" in row
    # ... and the run plots: pressure and state against time, tip path with the target
    figure = tmp_path / "run.png"
    summary = muaori("plot", tmp_path / "out", "--out", figure, "--json", check_json=True)
    assert figure.stat().st_size > 10_000
    assert summary["snaps"] == report["snaps_expected"]
    assert summary["plans"] == summary["plans_reached"] == 1
    assert summary["pressure_samples"] == report["topics"]["/muaori/pressure"]


def test_muaori_run_of_a_fault_scene_ends_safe_with_the_fault_named(tmp_path):
    scene = scene_file(tmp_path, planner={"target_states": "11"},
                       sim={"fault_stall_at_ml": 8.0}, name="stall")
    result = muaori("run", scene, "--out", tmp_path / "out", "--json", timeout=300)
    assert result.returncode == 1, result.stderr      # the fault failed the run
    report = json.loads(result.stdout)
    assert report["tour"] == "aborted" and report["failed"]
    reported = [f for f in report["faults"] if f["node"] == "sequencer"]
    assert [f["kind"] for f in reported] == ["pump_fault"] and "stall" in reported[0]["message"]
    assert "stall" in report["stopped"]
    assert report["topics"]["/muaori/pump/command"] >= 2   # ...including the final stop
    # the bag holds the run up to the fault and after: the fault status, then the pump stopped
    recorded = list(read_bag(report["bag"]))
    statuses = [messages.read_diagnostic_status(m.decode()) for m in recorded
                if m.topic == topics.SEQUENCER_STATUS.name]
    assert statuses[-1].level == "error" and statuses[-1].values["fault_kind"] == "pump_fault"
    commands = [messages.read_pump_command(m.decode()) for m in recorded
                if m.topic == topics.PUMP_COMMAND.name]
    assert commands[0].mode == "flow" and commands[-1].mode == "stop"


@pytest.mark.parametrize("path_step_mm", [0.0, 1.0])
def test_markers_draw_every_cap_the_tip_its_path_and_the_targets(tmp_path, path_step_mm):
    scene = yaml.safe_load(scene_file(tmp_path).read_text())
    scene["nodes"]["markers"] = {"parameters": {"path_step_mm": path_step_mm}}
    path = tmp_path / "markers.yaml"
    path.write_text(yaml.safe_dump(scene))
    graph = build_graph(load_scene(path))
    try:
        captured = []
        graph.nodes["planner"][1].subscription(topics.MARKERS, captured.append)
        graph.run_until(1.0)
        publish_target(graph, "muaori_base", (3.48, -6.1, 43.19))
        graph.run_until(30.0)
    finally:
        graph.shutdown()
    by_ns = {m.ns: m for m in captured[-1].markers}
    assert set(by_ns) == {"caps", "tip", "targets", "tip_path"}
    assert len(by_ns["caps"].points) == 3 * 6 * 2             # base + 2 caps, 6 edges, 2 ends
    assert by_ns["caps"].header.frame_id == "muaori_base"
    tip = np.array([by_ns["tip"].points[0].x, by_ns["tip"].points[0].y, by_ns["tip"].points[0].z])
    assert 0.03 < tip[2] < 0.06                                 # metres: the 48 mm stack, inflated
    targets = [(p.x, p.y, p.z) for p in by_ns["targets"].points]
    assert (0.00348, -0.0061, 0.04319) == pytest.approx(targets[0])
    # the path ends at the tip; its kept points are path_step_mm apart or more (0: every tip)
    path = [np.array([p.x, p.y, p.z]) for p in by_ns["tip_path"].points]
    assert np.array_equal(path[-1], tip)
    gaps_mm = [1e3 * np.linalg.norm(b - a) for a, b in zip(path[:-2], path[1:-1])]
    assert all(gap >= path_step_mm for gap in gaps_mm)
    tips_drawn = len(captured)
    if path_step_mm == 0.0:
        assert len(path) == tips_drawn >= 10                     # every tip drawn is on it
    else:
        assert 3 <= len(path) < tips_drawn
        # each drawn tip is within a step of the path's kept points (the line looks the same)
        for message in captured:
            drawn = next(m for m in message.markers if m.ns == "tip").points[0]
            drawn = np.array([drawn.x, drawn.y, drawn.z])
            assert min(1e3 * np.linalg.norm(drawn - q) for q in path) < path_step_mm + 1e-9


def test_the_demo_scene_reaches_its_point_and_its_state_in_closed_loop(tmp_path):
    report = run_scene(load_scene("demo"), tmp_path / "demo")
    assert report["stopped"] == "planner finished" and report["tour"] == "done"
    assert [t["reached_state"] for t in report["targets"]] == ["s^{10}", "s^{01}"]
    assert report["snaps_expected"] == report["snaps_confirmed"] == 3 and report["faults"] == []
    assert report["targets"][0]["error_mm"] < 0.5


def test_an_unknown_syringe_is_warned_of_once_for_a_whole_tour(caplog):
    # a pump that does not report its syringe (NaN content): the tour and each of its legs
    # are planned with a half-full syringe, and the user hears of it once
    from muaori_ros.model.actuator import load_actuator
    from muaori_ros.nodes.planner import PlannerNode
    from muaori_ros.runtime.local import LocalGraph
    actuator = load_actuator("paper_2unit")
    tips = [actuator.pose(state, 0.0).tip_mm for state in (1, 2)]
    graph = LocalGraph(parameters={"planner": {"design": "paper_2unit", "start_delay_s": 0.0,
                                               "targets_mm": "; ".join(", ".join(f"{v:.3f}" for v in tip)
                                                                       for tip in tips)}})
    graph.add_node(PlannerNode, "planner")

    class Estimator:
        def __init__(self, rt):
            state, pump = rt.publisher(topics.STATE), rt.publisher(topics.PUMP_STATUS)
            rt.timer(0.1, lambda: state.publish(messages.actuator_state(
                rt.now_s(), actuator.diagram, str(actuator.design), [1.0, 0.0, 0.0, 0.0], 0.0,
                0.0, actuator.pose(0, 0.0).tip_mm)))
            rt.timer(0.1, lambda: pump.publish(messages.pump_status(rt.now_s(), "idle", 0.0, 0.0, math.nan)))

    graph.add_node(Estimator, "estimator")
    with caplog.at_level("WARNING", logger="muaori.node.planner"):
        graph.run_until(1.0)
    planner = graph.nodes["planner"][0]
    graph.shutdown()
    assert planner.tour_state == "running" and len(planner.legs) == 1
    warnings = [r for r in caplog.records if "syringe content unknown" in r.getMessage()]
    assert len(warnings) == 1


# -- a new goal while a path runs, and what counts as a success (the same shells as under ROS) --
def statuses(graph, topic):
    seen = []
    graph.nodes["planner"][1].subscription(topic, lambda message: seen.append(
        messages.read_diagnostic_status(message)))
    return seen


def policy_graph(tmp_path, policy, **scene_changes):
    scene = yaml.safe_load(scene_file(tmp_path).read_text())
    scene["parameters"]["busy_policy"] = policy
    for key, value in scene_changes.items():
        scene["parameters"][key] = value
    path = tmp_path / f"{policy}.yaml"
    path.write_text(yaml.safe_dump(scene))
    graph = build_graph(load_scene(path))
    graph.run_until(1.0)
    return graph


def run_until_pressure_above(graph, kpa, limit_s=200.0):
    plant = node(graph, "sim").plant
    while plant.cavity_pressure_kpa < kpa and graph.now_s() < limit_s:
        graph.run_for(0.5)
    assert plant.cavity_pressure_kpa >= kpa


def test_a_target_while_a_path_runs_preempts_it_and_is_planned_from_where_it_stopped(tmp_path):
    graph = policy_graph(tmp_path, "preempt")
    try:
        planner_says, sequencer_says = statuses(graph, topics.PLANNER_STATUS), statuses(graph, topics.SEQUENCER_STATUS)
        actuator = node(graph, "planner").actuator
        publish_target(graph, "muaori_base", tuple(actuator.pose(3, 0.0).tip_mm))     # s^{11}: to 37 kPa
        run_until_pressure_above(graph, 10.0)
        first = node(graph, "sequencer").plan_ns
        publish_target(graph, "muaori_base", tuple(actuator.pose(1, 0.0).tip_mm))     # s^{10} at 0 kPa
        graph.run_for(0.2)
        assert [s.values["event"] for s in planner_says][-1] == "preempting"
        assert node(graph, "sim").plant.commanded_flow_ml_min == 0.0                  # stopped at once
        graph.run_for(150.0)
        ended = [s for s in sequencer_says if s.values.get("plan_ns") == str(first)][-1]
        assert ended.values["phase"] == "preempted" and ended.values["success"] == "false"
        assert ended.level == "warn" and "preempted by target" in ended.message
        sequencer = node(graph, "sequencer")
        assert sequencer.plan_ns != first and sequencer.sequencer.phase == "done"
        second = sequencer.sequencer.plan
        assert second.start_state == 0 and second.start_kpa > 8.0      # from where it stopped
        assert node(graph, "estimator").estimator.state == 1
        assert [r["outcome"] for r in sequencer.report()["paths"]] == ["preempted", "reached"]
        assert sequencer.report()["faults"] == []          # a preemption is no fault
    finally:
        graph.shutdown()


def test_with_busy_policy_refuse_a_target_is_refused_with_the_reason_and_the_path_runs_on(tmp_path, caplog):
    graph = policy_graph(tmp_path, "refuse")
    try:
        planner_says = statuses(graph, topics.PLANNER_STATUS)
        actuator = node(graph, "planner").actuator
        publish_target(graph, "muaori_base", tuple(actuator.pose(3, 0.0).tip_mm))
        run_until_pressure_above(graph, 5.0)
        running = node(graph, "sequencer").plan_ns
        with caplog.at_level("WARNING", logger="muaori.node.planner"):
            publish_target(graph, "muaori_base", tuple(actuator.pose(1, 0.0).tip_mm))
            graph.run_for(1.0)
        refused = planner_says[-1]
        assert refused.values["event"] == "refused" and refused.level == "warn"
        assert "a path is running (busy_policy: refuse)" in refused.message
        assert any("busy_policy: refuse" in r.getMessage() for r in caplog.records)
        assert node(graph, "planner").rejections[-1] == refused.message
        assert node(graph, "sequencer").plan_ns == running and node(graph, "sequencer").busy
        # and a reach goal is rejected, as an action server rejects one
        results = []
        graph.send_goal(topics.REACH_ACTION, messages.reach_goal(target_state="10"),
                        lambda status, result: results.append(status))
        graph.run_for(1.0)
        assert results == ["rejected"] and node(graph, "sequencer").plan_ns == running
    finally:
        graph.shutdown()


def test_a_second_reach_goal_preempts_the_first(graph):
    results = {}
    graph.send_goal(topics.REACH_ACTION, messages.reach_goal(target_state="11"),
                    lambda status, result: results.setdefault("first", (status, result)))
    run_until_pressure_above(graph, 10.0)
    feedback = []
    graph.send_goal(topics.REACH_ACTION, messages.reach_goal(target_state="10"),
                    lambda status, result: results.setdefault("second", (status, result)), feedback.append)
    graph.run_for(150.0)
    status, result = results["first"]
    assert status == "aborted" and result.outcome == "preempted" and not result.success
    status, result = results["second"]
    assert status == "succeeded" and result.outcome == "reached" and result.reached_label == "s^{10}"
    assert result.probability >= 0.9 and result.belief_fault == ""
    assert feedback[0].phase == "stopping"       # the new goal hears the old path being stopped


def test_feedback_is_sent_on_change_and_at_most_feedback_rate_hz(tmp_path):
    graph = build_graph(load_scene(scene_file(tmp_path)))
    times, feedback = [], []
    try:
        graph.run_until(1.0)

        def on_feedback(message):
            times.append(graph.now_s())
            feedback.append(message)
        graph.send_goal(topics.REACH_ACTION, messages.reach_goal(target_state="10"),
                        lambda status, result: None, on_feedback)
        graph.run_until(150.0)
    finally:
        graph.shutdown()
    gaps = [b - a for a, b in zip(times, times[1:])]
    assert len(feedback) > 10 and min(gaps) >= 0.25 - 1e-9       # 4 Hz at most
    contents = [(f.phase, f.waypoint_index, f.current_state, round(f.gauge_pressure / 100.0)) for f in feedback]
    assert all(a != b for a, b in zip(contents, contents[1:]))   # only when something changed
    assert {f.phase for f in feedback} >= {"approach", "settle"}


def test_a_belief_fault_during_the_goal_is_no_success_in_the_result_the_status_and_muaori_run(tmp_path):
    """The rig's Delta = 4 mm module snaps out at 18.8 kPa where the library says 35: on the way
    to s^{10} it lets go just after Delta = 2, a snap no group explains. The belief carries a
    fault, and the path ends as planned."""
    from muaori_ros.paths import default_library_path
    library = yaml.safe_load(default_library_path().read_text())
    module = next(v for k, v in library["module_types"].items() if str(k) == "4")
    module["thresholds_kpa"]["plus"] = {"mean": 18.8, "spread": 0.1, "source": "estimate"}
    (tmp_path / "rig.yaml").write_text(yaml.safe_dump(library))
    scene = yaml.safe_load(scene_file(tmp_path, planner={"target_states": "10"},
                                      sim={"library": str(tmp_path / "rig.yaml")}).read_text())
    path = tmp_path / "odd_module.yaml"
    path.write_text(yaml.safe_dump(scene))
    graph = build_graph(load_scene(path))
    results = []
    try:
        graph.run_until(0.4)       # before the tour's start: this goal is the first path
        graph.send_goal(topics.REACH_ACTION, messages.reach_goal(target_state="10"),
                        lambda status, result: results.append((status, result)))
        graph.run_until(150.0)
        sequencer = node(graph, "sequencer")
    finally:
        graph.shutdown()
    status, result = results[0]
    assert status == "aborted" and not result.success and result.outcome == "belief_fault"
    assert "inconsistent" in result.belief_fault and result.reached_label == "s^{10}"
    assert sequencer.runs[0]["phase"] == "done" and sequencer.runs[0]["outcome"] == "belief_fault"
    # muaori run: the run failed, and its JSON and table say why
    result = muaori("run", path, "--out", tmp_path / "out", "--json", timeout=300)
    assert result.returncode == 1, result.stderr
    report = json.loads(result.stdout)
    assert report["failed"] and report["tour"] == "aborted"
    (leg,) = report["targets"]
    assert leg["success"] is False and leg["outcome"] == "belief_fault" and leg["reached_state"] == "s^{10}"
    assert [f["kind"] for f in report["faults"] if f["node"] == "sequencer"] == ["belief_fault"]
    from muaori_ros.commands.run import format_table, _target_row
    assert "belief_fault" in format_table(["t", "p", "r", "tip", "e", "s", "outcome"], [_target_row(leg)])


def test_a_final_probability_below_min_success_probability_is_no_success(tmp_path):
    graph = policy_graph(tmp_path, "preempt", min_success_probability=1.0)
    results = []
    try:
        graph.send_goal(topics.REACH_ACTION, messages.reach_goal(target_state="10"),
                        lambda status, result: results.append((status, result)))
        graph.run_until(150.0)
    finally:
        graph.shutdown()
    status, result = results[0]
    assert status == "aborted" and result.outcome == "uncertain" and result.reached_label == "s^{10}"
    assert result.probability < 1.0 and "below min_success_probability 1" in result.message


def test_the_planner_plans_nothing_before_the_pump_status_and_says_so():
    from muaori_ros.model.actuator import load_actuator
    from muaori_ros.nodes.planner import PlannerNode
    from muaori_ros.runtime.local import LocalGraph
    actuator = load_actuator("paper_2unit")
    graph = LocalGraph(parameters={"planner": {"design": "paper_2unit"}})
    planner = graph.add_node(PlannerNode, "planner")

    class Estimator:       # a belief at once; the pump's first status only at 2 s
        def __init__(self, rt):
            state, pump = rt.publisher(topics.STATE), rt.publisher(topics.PUMP_STATUS)
            rt.timer(0.1, lambda: state.publish(messages.actuator_state(
                rt.now_s(), actuator.diagram, str(actuator.design), [1.0, 0.0, 0.0, 0.0], 0.0,
                0.0, actuator.pose(0, 0.0).tip_mm)))
            rt.timer(0.1, lambda: rt.now_s() >= 2.0 and pump.publish(
                messages.pump_status(rt.now_s(), "idle", 0.0, 0.0, 30.0)))

    graph.add_node(Estimator, "estimator")
    said, plans = statuses(graph, topics.PLANNER_STATUS), []
    graph.nodes["planner"][1].subscription(topics.PLAN, plans.append)
    target = tuple(actuator.pose(1, 0.0).tip_mm)
    graph.run_until(1.0)
    publish_target(graph, "muaori_base", target)
    graph.run_until(1.5)
    assert not plans and said[-1].values["event"] == "refused"
    assert "not ready: no the pump's status (/muaori/pump/status) yet" in said[-1].message
    graph.run_until(2.5)
    assert said[-1].values["event"] == "ready"
    publish_target(graph, "muaori_base", target)
    graph.run_until(3.0)
    graph.shutdown()
    assert len(plans) == 1 and said[-1].values["event"] == "planned"
    assert not planner._warned_syringe       # planned with the syringe the pump reported

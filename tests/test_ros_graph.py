"""The closed loop as a real ROS 2 graph: sim, estimator, planner and sequencer each in its own
process over DDS, on the sim's /clock at TIME_SCALE times the wall. Targets come from a
separate plain rclpy process (what `ros2 topic pub --once` does) and through the reach action.
The first point is reached with two busy processes loading both cores besides (a lab PC doing
something else); the other legs run on the suite's own load only: two busy loops for the whole
module slowed every test of the other xdist worker as well (test_ros_nodes' signal test took
70 s beside them, 16 s without).

The tests of this module run in order on one graph (paper_2unit's scene, its planner tour off):
a point reached, a reach goal preempted by another, a published target preempting a running
path, a cancel, then planner and sequencer restarted with `busy_policy: refuse` (the sim and
estimator run on) for the refusals, and Ctrl-C. One graph for all of it, and short paths
instead of the scene's whole tour, keep CI's time down. The pump runs at the scene's
10 mL/min: at 20 or 30 the estimator's live detector takes the tube's drop at a stop for a
snap (a belief fault) now and then, which now, rightly, fails the path (issue 23's to mend).
"""
import math
import re
import signal
import time

import pytest

from tests.conftest import ROOT
from tests.ros_support import BusyLoad, Observer, isolate_domain, publish_target, publish_targets, \
    require_ros, wait_for

pytestmark = pytest.mark.slow   # a real ROS 2 graph: minutes of wall clock
TIME_SCALE = 10.0
FLOW_ML_MIN = 10.0     # the scene's, given here so that the checks above do not depend on it
STALE_S = 10.0   # simulated seconds: 1 s of wall at TIME_SCALE
NODES = ["sim", "estimator", "planner", "sequencer"]


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    require_ros()
    isolate_domain()
    from muaori_ros.model.actuator import load_actuator
    from muaori_ros.ros_graph import RosGraph
    folder = tmp_path_factory.mktemp("ros_graph")
    # At 10x the wall the scene's 0.5 s stale-pressure limits are 50 ms of wall clock: with
    # both cores loaded, a CI run held the sim's readings 59 ms and the sequencer stopped
    # safely (stale_sensor). The limits are tested on their own (test_sequencer,
    # test_pump_guard); here they are 1 s of wall.
    ros_graph = RosGraph("paper_2unit", folder, time_scale=TIME_SCALE,
                         overrides={"planner": {"target_states": "", "flow_ml_min": FLOW_ML_MIN},
                                    "sequencer": {"stale_after_s": STALE_S, "flow_ml_min": FLOW_ML_MIN},
                                    "sim": {"stale_pressure_s": STALE_S},
                                    # readings wait for the pump status that covers them 1 s of
                                    # wall, not 0.1: under a load of 30 a stop's status came later
                                    # and the uncompensated tube drop read as a snap (a belief fault)
                                    "estimator": {"status_wait_s": STALE_S}},
                         only=tuple(NODES)).start()
    observer = Observer()
    try:
        yield ros_graph, observer, load_actuator("paper_2unit")
    finally:
        observer.close()
        ros_graph.stop()


def node_log(ros_graph, name):
    return ros_graph.node(name).log()


def tip_m(actuator, state):
    return [v / 1000.0 for v in actuator.pose(state, 0.0).tip_mm]


def planner_event(observer, event, after=0):
    """The first planner status with this event among those after the first `after`."""
    return next((s for s in observer.seen.planner[after:] if s.values.get("event") == event), None)


def sequencer_status(observer, plan_ns, phases):
    status = observer.seen.status
    return status if status is not None and status.values.get("plan_ns") == str(plan_ns) and \
        status.values.get("phase") in phases else None


def latest_plan_ns(observer, plans_before):
    from muaori_ros.io import messages as m
    assert wait_for(lambda: len(observer.seen.plans) > plans_before, 60)
    return m.stamp_ns(observer.seen.plans[-1].header.stamp)


def documented_feedback_phases():
    """The phases ReachTarget.action's feedback comment lists (its quoted words)."""
    feedback = (ROOT / "msg_defs" / "action" / "ReachTarget.action").read_text().split("---")[2]
    return set(re.findall(r'"([a-z_]+)"', feedback))


def assert_quiet(ros_graph):
    for name in ("sequencer", "sim"):
        text = node_log(ros_graph, name)
        assert "stale" not in text and "missing_snap" not in text and "safety stop" not in text, text[-2000:]


def test_every_node_comes_up_says_it_is_ready_and_the_estimator_reports_rest(graph):
    ros_graph, observer, actuator = graph
    state = wait_for(lambda: observer.seen.state, 90)
    assert state is not None, {n.name: n.log()[-2000:] for n in ros_graph.nodes}
    assert ros_graph.running() == NODES
    assert state.state == 0 and state.probability > 0.99
    assert wait_for(lambda: observer.seen.pump, 30), "no pump status from the sim"
    for name in NODES:     # one line each when it is up
        assert wait_for(lambda: re.search(r"\] \[" + name + r"\]: ready", node_log(ros_graph, name)), 30), \
            node_log(ros_graph, name)[-2000:]
    assert wait_for(lambda: planner_event(observer, "ready"), 30), observer.seen.planner


def test_bad_targets_are_rejected_with_the_reason_on_the_planner_status_and_nothing_moves(graph):
    ros_graph, observer, _ = graph
    plans, seen = len(observer.seen.plans), len(observer.seen.planner)
    bad = [((math.nan, 0.0, 0.04), "muaori_base", "finite"), ((0.00348, -0.0061, 0.04319), "map", "frame 'map'"),
           ((1.0, 1.0, 1.0), "muaori_base", "out of reach")]
    assert publish_targets(*[(xyz, frame) for xyz, frame, _ in bad]) >= 1
    assert wait_for(lambda: sum(s.values.get("event") == "rejected" for s in observer.seen.planner[seen:]) == 3, 30)
    rejected = [s for s in observer.seen.planner[seen:] if s.values.get("event") == "rejected"]
    for status, (_, _, why) in zip(rejected, bad):
        assert why in status.message and status.level == "warn", status
        assert why in node_log(ros_graph, "planner")          # and at WARN in the log
    assert len(observer.seen.plans) == plans
    assert ros_graph.running() == NODES
    # a late joiner (`ros2 topic echo --once`) gets the current status, not the oldest kept
    from muaori_ros.io import messages as m, topics
    late: list = []
    observer.rt.subscription(topics.PLANNER_STATUS, lambda message: late.append(m.read_diagnostic_status(message)))
    assert wait_for(lambda: late, 30)
    time.sleep(0.5)
    assert [s.message for s in late] == [rejected[-1].message], [s.message for s in late]


def test_a_published_point_is_reached_and_its_path_reported_a_success_with_both_cores_busy(graph):
    ros_graph, observer, actuator = graph
    plans, seen = len(observer.seen.plans), len(observer.seen.planner)
    with BusyLoad(2):
        assert publish_target(tip_m(actuator, 1)) >= 1
        plan_ns = latest_plan_ns(observer, plans)
        status = wait_for(lambda: sequencer_status(observer, plan_ns, ("done", "safe")), 120)
    assert status, "leg to s^{10} did not end:\n" + node_log(ros_graph, "sequencer")[-3000:]
    assert status.values["phase"] == "done" and status.values["success"] == "true", status
    assert status.values["outcome"] == "reached" and float(status.values["probability"]) >= 0.9
    assert planner_event(observer, "planned", seen).values["plan_ns"] == str(plan_ns)
    belief = wait_for(lambda: (b := observer.seen.state) is not None and b.state == 1 and b, 10)
    assert belief, f"estimator believes {observer.seen.state.state}, not 1"
    assert math.dist(belief.tip_mm, actuator.pose(1, 0.0).tip_mm) < 0.5
    assert_quiet(ros_graph)


class Goal:
    """One ReachTarget goal from the observer node: its handle, feedback and their wall times."""

    def __init__(self, observer, target_state):
        from muaori_msgs.action import ReachTarget
        self.client = observer.action_client(ReachTarget, "/muaori/reach_target")
        assert self.client.wait_for_server(timeout_sec=30)
        self.feedback, self.times = [], []
        sent = self.client.send_goal_async(ReachTarget.Goal(target_state=target_state),
                                           feedback_callback=self._on_feedback)
        self.handle = wait_for(lambda: sent.done() and sent.result(), 60)
        assert self.handle, "the goal got no answer"
        self.started = time.monotonic()

    def _on_feedback(self, message):
        self.feedback.append(message.feedback)
        self.times.append(time.monotonic())

    def result(self, timeout_s):
        future = self.handle.get_result_async()
        assert wait_for(future.done, timeout_s)
        return future.result()


def test_a_second_reach_goal_preempts_the_first_and_is_planned_from_where_it_stopped(graph):
    ros_graph, observer, _ = graph
    from action_msgs.msg import GoalStatus
    first = Goal(observer, "11")
    assert first.handle.accepted
    assert wait_for(lambda: any(f.phase == "approach" for f in first.feedback)
                    and observer.seen.state.pressure_kpa > 8.0, 60), node_log(ros_graph, "sequencer")[-2000:]
    second = Goal(observer, "10")                     # back to s^{10} at 0 kPa
    assert second.handle.accepted
    preempted = first.result(30)
    assert preempted.status == GoalStatus.STATUS_ABORTED
    assert preempted.result.outcome == "preempted" and not preempted.result.success
    assert "preempted by a new reach goal" in preempted.result.message
    outcome = second.result(120)
    assert outcome.status == GoalStatus.STATUS_SUCCEEDED, outcome.result.message
    result = outcome.result
    assert result.outcome == "reached" and result.reached_label == "s^{10}" and result.belief_fault == ""
    assert result.probability >= 0.9 and result.reached_state == observer.seen.state.state == 1
    # the stopped path's status said so, and the new path started below where it stopped
    assert any(s.values.get("phase") == "preempted" for s in observer.seen.statuses)
    phases = {f.phase for f in first.feedback + second.feedback}
    assert {"approach", "stopping"} <= phases <= documented_feedback_phases(), phases
    # feedback when it changes and at most feedback_rate_hz (4) a second
    for goal in (first, second):
        span = goal.times[-1] - goal.times[0] if goal.times else 0.0
        assert len(goal.feedback) <= 4 * span + 2, (len(goal.feedback), span)
        contents = [(f.phase, f.waypoint_index, f.current_state, round(f.gauge_pressure / 100.0))
                    for f in goal.feedback]
        assert all(a != b for a, b in zip(contents, contents[1:]))
    assert_quiet(ros_graph)


def test_a_target_published_while_a_path_runs_preempts_it(graph):
    """A point for s^{00} (a fall to -15 kPa), then, 5 kPa into the fall, a point for s^{10}:
    the planner says it preempts, the sequencer stops the first path (`preempted`), and the
    second is planned from the belief where it stopped and reached."""
    ros_graph, observer, actuator = graph
    plans, seen = len(observer.seen.plans), len(observer.seen.planner)
    assert publish_target(tip_m(actuator, 0)) >= 1
    first = latest_plan_ns(observer, plans)
    assert wait_for(lambda: sequencer_status(observer, first, ("approach",))
                    and observer.seen.state.pressure_kpa < -5.0, 60), node_log(ros_graph, "sequencer")[-2000:]
    assert publish_target(tip_m(actuator, 1)) >= 1
    assert wait_for(lambda: planner_event(observer, "preempting", seen), 30), observer.seen.planner[seen:]
    assert wait_for(lambda: any(s.values.get("plan_ns") == str(first) and s.values.get("phase") == "preempted"
                                for s in observer.seen.statuses), 60), node_log(ros_graph, "sequencer")[-2000:]
    second = latest_plan_ns(observer, plans + 1)
    assert second != first
    path = observer.seen.plans[-1]
    # from where it stopped, not from the old path's start at 0 kPa: the sensor read -5 kPa
    # while withdrawing, the cavity settles a little above (the tube's drop R q is gone);
    # s^{00} if Delta 2 let go before the stop (at -14 kPa)
    assert path.start_gauge_pressure < -1500.0 and path.start_state in (0, 1)
    status = wait_for(lambda: sequencer_status(observer, second, ("done", "safe")), 120)
    assert status and status.values["success"] == "true", status
    assert observer.seen.state.state == 1
    assert "preempting the running path" in node_log(ros_graph, "planner")
    assert_quiet(ros_graph)


def test_a_cancelled_goal_stops_the_pump_and_ends_safe(graph):
    ros_graph, observer, actuator = graph
    from action_msgs.msg import GoalStatus
    goal = Goal(observer, "11")
    assert wait_for(lambda: any(f.phase == "approach" for f in goal.feedback)
                    and observer.seen.state.pressure_kpa > 3.0, 60)
    commands_before = len(observer.seen.commands)
    cancel = goal.handle.cancel_goal_async()
    assert wait_for(cancel.done, 30)
    result = goal.result(60)
    assert result.status == GoalStatus.STATUS_CANCELED and result.result.outcome == "cancelled"
    status = wait_for(lambda: (s := observer.seen.status) is not None and s.values.get("phase") == "safe" and s, 120)
    assert status and status.values["fault_kind"] == "cancelled"
    assert any(c.mode == "stop" or c.flow_ml_min == 0.0 for c in observer.seen.commands[commands_before:])
    assert abs(observer.seen.state.pressure_kpa) < 3.0, observer.seen.state


def test_with_busy_policy_refuse_a_target_is_refused_on_the_planner_status_and_a_goal_rejected(graph):
    ros_graph, observer, actuator = graph
    from action_msgs.msg import GoalStatus
    seen = len(observer.seen.planner)
    codes = ros_graph.restart(("planner", "sequencer"), {"planner": {"busy_policy": "refuse"},
                                                         "sequencer": {"busy_policy": "refuse"}})
    assert codes == {"planner": 0, "sequencer": 0}
    assert wait_for(lambda: planner_event(observer, "ready", seen), 60), node_log(ros_graph, "planner")
    assert wait_for(lambda: "ready" in node_log(ros_graph, "sequencer"), 60)
    running = Goal(observer, "11")
    assert running.handle.accepted
    result = running.handle.get_result_async()
    assert wait_for(lambda: any(f.phase == "approach" for f in running.feedback) or result.done(), 60)
    assert not result.done(), (result.result().result.message, node_log(ros_graph, "sequencer")[-2000:],
                               node_log(ros_graph, "planner")[-2000:])
    plans, seen = len(observer.seen.plans), len(observer.seen.planner)
    assert publish_target(tip_m(actuator, 0)) >= 1
    refused = wait_for(lambda: planner_event(observer, "refused", seen), 30)
    assert refused and "busy_policy: refuse" in refused.message and refused.level == "warn", refused
    assert "refused" in node_log(ros_graph, "planner")
    assert not Goal(observer, "00").handle.accepted          # rejected as an action server does
    assert "reach goal rejected" in node_log(ros_graph, "sequencer")
    assert len(observer.seen.plans) == plans
    cancel = running.handle.cancel_goal_async()
    assert wait_for(cancel.done, 30)
    assert running.result(60).status == GoalStatus.STATUS_CANCELED


def test_ctrl_c_stops_every_node_with_exit_0_and_the_pump_stopped(graph):
    ros_graph, observer, _ = graph
    stops = sum(1 for c in observer.seen.commands if c.mode == "stop")
    codes = ros_graph.stop(signal.SIGINT)
    assert codes == {name: 0 for name in NODES}
    for node in ros_graph.nodes:
        assert "Traceback" not in node.log(), node.log()[-3000:]
    assert wait_for(lambda: sum(1 for c in observer.seen.commands if c.mode == "stop") > stops, 10)

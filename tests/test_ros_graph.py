"""The closed loop as a real ROS 2 graph: sim, estimator, planner and sequencer each in its own
process over DDS, on the sim's /clock at TIME_SCALE times the wall, with two busy processes
loading both cores all along. Targets come from a separate plain rclpy process (what
`ros2 topic pub --once` does) and through the reach action.

The tests of this module run in order on one graph (paper_2unit's scene, its planner tour off).
"""
import math
import signal

import pytest

from tests.ros_support import BusyLoad, Observer, isolate_domain, publish_target, require_ros, wait_for

pytestmark = pytest.mark.slow   # a real ROS 2 graph: minutes of wall clock
TIME_SCALE = 10.0
STATE_LABELS = {"00": 0, "10": 1, "01": 2, "11": 3}
STALE_S = 10.0   # simulated seconds: 1 s of wall at TIME_SCALE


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
    with BusyLoad(2):
        ros_graph = RosGraph("paper_2unit", folder, time_scale=TIME_SCALE,
                             overrides={"planner": {"target_states": ""},
                                        "sequencer": {"stale_after_s": STALE_S},
                                        "sim": {"stale_pressure_s": STALE_S}},
                             only=("sim", "estimator", "planner", "sequencer")).start()
        observer = Observer()
        try:
            yield ros_graph, observer, load_actuator("paper_2unit")
        finally:
            observer.close()
            ros_graph.stop()


def leg_timeout_s(plan_message) -> float:
    return 60.0 + 3.0 * plan_message.predicted_duration.sec / TIME_SCALE


def node_log(ros_graph, name):
    return ros_graph.node(name).log()


def test_every_node_comes_up_and_the_estimator_reports_rest(graph):
    ros_graph, observer, actuator = graph
    state = wait_for(lambda: observer.seen.state, 90)
    assert state is not None, {n.name: n.log()[-2000:] for n in ros_graph.nodes}
    assert ros_graph.running() == ["sim", "estimator", "planner", "sequencer"]
    assert state.state == 0 and state.probability > 0.99
    assert wait_for(lambda: observer.seen.pump, 30), "no pump status from the sim"


@pytest.mark.parametrize("frame, xyz, why", [
    ("muaori_base", (math.nan, 0.0, 0.04), "not finite"),
    ("map", (0.00348, -0.0061, 0.04319), "frame 'map'"),
    ("muaori_base", (1.0, 1.0, 1.0), "out of reach"),
])
def test_a_bad_target_is_refused_with_its_reason_and_nothing_moves(graph, frame, xyz, why):
    ros_graph, observer, _ = graph
    plans = len(observer.seen.plans)
    rejections = node_log(ros_graph, "planner").count("rejected")
    assert publish_target(xyz, frame) >= 1
    assert wait_for(lambda: node_log(ros_graph, "planner").count("rejected") > rejections, 30)
    line = [l for l in node_log(ros_graph, "planner").splitlines() if "rejected" in l][-1]
    assert why in line or (why == "not finite" and "finite" in line), line
    assert len(observer.seen.plans) == plans
    assert ros_graph.running() == ["sim", "estimator", "planner", "sequencer"]


@pytest.mark.parametrize("label", ["10", "01", "11", "00"])
def test_each_state_of_the_paper_2unit_tour_is_reached_from_a_published_point(graph, label):
    """The scene's tour 10, 01, 11, 00, each sent as the PointStamped of that state's tip."""
    ros_graph, observer, actuator = graph
    state = STATE_LABELS[label]
    tip_mm = actuator.pose(state, 0.0).tip_mm
    plans = len(observer.seen.plans)
    assert publish_target([v / 1000.0 for v in tip_mm]) >= 1
    assert wait_for(lambda: len(observer.seen.plans) > plans, 60), node_log(ros_graph, "planner")
    from muaori_ros.io import messages as m
    plan = observer.seen.plans[-1]
    plan_ns = str(m.stamp_ns(plan.header.stamp))
    status = wait_for(lambda: (s := observer.seen.status) is not None and s.values.get("plan_ns") == plan_ns
                      and s.values.get("phase") in ("done", "safe") and s, leg_timeout_s(plan))
    assert status, f"leg to s^{{{label}}} did not end:\n" + node_log(ros_graph, "sequencer")[-3000:]
    assert status.values["phase"] == "done", status.message
    belief = wait_for(lambda: (b := observer.seen.state) is not None and b.state == state and b, 10)
    assert belief, f"estimator believes {observer.seen.state.state}, not {state}"
    assert math.dist(belief.tip_mm, tip_mm) < 0.5
    for name in ("sequencer", "sim"):
        text = node_log(ros_graph, name)
        assert "stale" not in text and "missing_snap" not in text and "safety stop" not in text, text[-2000:]


def send_reach_goal(observer, target_state):
    """A ReachTarget goal from the observer node, accepted; its handle and the feedback list."""
    from muaori_msgs.action import ReachTarget
    from rclpy.action import ActionClient
    client = ActionClient(observer.node, ReachTarget, "/muaori/reach_target")
    assert client.wait_for_server(timeout_sec=30)
    feedback = []
    sent = client.send_goal_async(ReachTarget.Goal(target_state=target_state),
                                  feedback_callback=lambda f: feedback.append(f.feedback))
    handle = wait_for(lambda: sent.done() and sent.result(), 60)
    assert handle and handle.accepted
    return handle, feedback


def test_the_reach_action_gives_feedback_and_the_estimators_belief_as_result(graph):
    ros_graph, observer, actuator = graph
    from action_msgs.msg import GoalStatus
    handle, feedback = send_reach_goal(observer, "10")
    result = handle.get_result_async()
    assert wait_for(result.done, 60 + 300 / TIME_SCALE * 3), node_log(ros_graph, "sequencer")[-3000:]
    outcome = result.result()
    assert outcome.status == GoalStatus.STATUS_SUCCEEDED, outcome.result.message
    belief = observer.seen.state
    assert outcome.result.reached_state == belief.state == 1
    assert outcome.result.reached_label == "s^{10}"
    assert feedback and {f.phase for f in feedback} >= {"approach"}
    assert max(f.waypoints_total for f in feedback) >= 1


def test_a_cancelled_goal_stops_the_pump_and_ends_safe(graph):
    ros_graph, observer, actuator = graph
    from action_msgs.msg import GoalStatus
    handle, feedback = send_reach_goal(observer, "01")
    assert wait_for(lambda: any(f.phase == "approach" for f in feedback), 60)
    wait_for(lambda: False, 1.0)     # mid-sweep: a second of wall time later
    commands_before = len(observer.seen.commands)
    cancel = handle.cancel_goal_async()
    assert wait_for(cancel.done, 30)
    result = handle.get_result_async()
    assert wait_for(result.done, 60)
    assert result.result().status == GoalStatus.STATUS_CANCELED
    status = wait_for(lambda: (s := observer.seen.status) is not None and s.values.get("phase") == "safe" and s, 120)
    assert status and status.values["fault_kind"] == "cancelled"
    assert any(c.mode == "stop" or c.flow_ml_min == 0.0 for c in observer.seen.commands[commands_before:])
    assert abs(observer.seen.state.pressure_kpa) < 3.0, observer.seen.state


def test_ctrl_c_stops_every_node_with_exit_0_and_the_pump_stopped(graph):
    ros_graph, observer, _ = graph
    stops = sum(1 for c in observer.seen.commands if c.mode == "stop")
    codes = ros_graph.stop(signal.SIGINT)
    assert codes == {"sim": 0, "estimator": 0, "planner": 0, "sequencer": 0}
    for node in ros_graph.nodes:
        assert "Traceback" not in node.log(), node.log()[-3000:]
    assert wait_for(lambda: sum(1 for c in observer.seen.commands if c.mode == "stop") > stops, 10)

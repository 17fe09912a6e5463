"""RosRuntime against real rclpy (ROS 2 Jazzy with muaori_msgs built); skipped where rclpy is absent."""
import time

import pytest

from tests.ros_support import require_ros

rclpy = pytest.importorskip("rclpy")
# muaori_msgs built now (cached, under a lock), not skipped: on a fresh machine the first
# run of the suite collects this module before any ROS test has built it.
require_ros()

from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from muaori_ros.io import messages as m, topics  # noqa: E402
from muaori_ros.runtime.ros import RosRuntime  # noqa: E402


@pytest.fixture
def ros_node():
    rclpy.init()
    node = Node("muaori_test", parameter_overrides=[Parameter("period_s", value=0.05)])
    yield node
    node.destroy_node()
    rclpy.try_shutdown()


def spin_until(node, condition, timeout_s=5.0):
    end = time.monotonic() + timeout_s
    while not condition() and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)


def test_a_published_message_arrives_as_the_same_typestore_message(ros_node):
    rt = RosRuntime(ros_node)
    got = []
    rt.subscription(topics.PUMP_COMMAND, got.append)
    publisher = rt.publisher(topics.PUMP_COMMAND)
    sent = m.pump_command(1.0, "flow", 5.0)
    spin_until(ros_node, lambda: publisher._publisher.get_subscription_count() > 0)
    publisher.publish(sent)
    spin_until(ros_node, lambda: got)
    assert got and m.serialize(got[0]) == m.serialize(sent)


def test_parameters_timers_and_the_clock_use_rclpy(ros_node):
    rt = RosRuntime(ros_node)
    assert rt.parameter("period_s", 1.0, "test period") == 0.05
    ticks = []
    rt.timer(0.05, lambda: ticks.append(rt.now_s()))
    spin_until(ros_node, lambda: len(ticks) >= 3)
    assert len(ticks) >= 3 and ticks == sorted(ticks)


# -- services, actions and shutdown (two nodes on one executor spinning in the background) ----
import os  # noqa: E402
import select  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402

from action_msgs.msg import GoalStatus  # noqa: E402
from rclpy.executors import MultiThreadedExecutor  # noqa: E402
from muaori_ros.runtime.ros import interface_class as get_action  # noqa: E402

from muaori_ros.errors import MessageError  # noqa: E402
from muaori_ros.runtime.port import ServiceSpec  # noqa: E402
from tests.conftest import ROOT  # noqa: E402
from tests.ros_support import action_client_on_its_own_node  # noqa: E402

ACTION_RUNTIMES: list = []
EXECUTORS: list = []      # the fixture's, for action clients made on nodes of their own
NOBODY = ServiceSpec("/muaori/test_nobody_serves_this", m.PLAN_PATH)


@pytest.fixture
def two_nodes():
    rclpy.init()
    server, client = Node("muaori_test_server"), Node("muaori_test_client")
    executor = MultiThreadedExecutor(num_threads=4)
    executor.add_node(server)
    executor.add_node(client)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    EXECUTORS[:] = [executor]
    yield server, client
    for runtime in ACTION_RUNTIMES:   # their companion action nodes leave the graph too
        runtime.close_actions()
    ACTION_RUNTIMES.clear()
    executor.shutdown(timeout_sec=5.0)
    server.destroy_node()
    client.destroy_node()
    rclpy.try_shutdown()
    spinner.join(timeout=5.0)


def wait_for(condition, timeout_s=10.0):
    end = time.monotonic() + timeout_s
    while not condition() and time.monotonic() < end:
        time.sleep(0.02)
    return condition()


def test_a_service_call_gets_the_servers_answer(two_nodes):
    server, client = two_nodes
    RosRuntime(server).service(topics.PLAN_SERVICE,
                               lambda request: m.plan_response(False, f"no plan for {request.target_state}"))
    answers, failures = [], []
    RosRuntime(client).call_service(topics.PLAN_SERVICE, m.plan_request(target_state="01"),
                                    answers.append, failures.append)
    assert wait_for(lambda: answers)
    assert answers[0].success is False and answers[0].message == "no plan for 01" and not failures


def test_a_call_to_a_missing_service_fails_like_the_local_runtime(two_nodes):
    _, client = two_nodes
    rt = RosRuntime(client)
    answers, failures = [], []
    rt.call_service(NOBODY, m.plan_request(target_state="01"), answers.append, failures.append)
    assert failures == [f"service {NOBODY.name} has no server"] and not answers
    with pytest.raises(MessageError, match="has no server"):
        rt.call_service(NOBODY, m.plan_request(target_state="01"), answers.append)


def send_reach_goal(client, target_state="01", name=topics.REACH_ACTION.name):
    action_type = get_action(m.REACH_TARGET)
    action_client, _ = action_client_on_its_own_node(EXECUTORS[0], client.context, action_type, name,
                                                     f"{client.get_name()}_goals")
    assert action_client.wait_for_server(timeout_sec=10.0)
    sent = action_client.send_goal_async(action_type.Goal(target_state=target_state))
    assert wait_for(sent.done)
    goal_handle = sent.result()
    assert goal_handle.accepted
    return action_client, goal_handle.get_result_async()


def test_an_action_goal_finished_by_the_shell_reaches_the_client(two_nodes):
    server, client = two_nodes
    goals = []

    def on_goal(handle):
        goals.append(handle.goal.target_state)
        handle.succeed(m.reach_result(True, "reached"))
    rt = RosRuntime(server)
    ACTION_RUNTIMES.append(rt)
    rt.action_server(topics.REACH_ACTION, on_goal)
    _, result = send_reach_goal(client)
    assert wait_for(result.done)
    assert goals == ["01"]
    assert result.result().status == GoalStatus.STATUS_SUCCEEDED
    assert result.result().result.success and result.result().result.message == "reached"


def test_a_goal_the_shell_never_finishes_is_aborted_at_shutdown(two_nodes):
    server, client = two_nodes
    rt = RosRuntime(server)
    ACTION_RUNTIMES.append(rt)
    held = []
    rt.action_server(topics.REACH_ACTION, held.append)
    _, result = send_reach_goal(client)
    assert wait_for(lambda: held)
    assert not result.done()
    assert rt.abort_open_goals() == 1
    assert wait_for(result.done)
    assert result.result().status == GoalStatus.STATUS_ABORTED
    assert rt.abort_open_goals() == 0


NODE_PROGRAM = """
import sys
from muaori_ros.io import messages as m, topics
from muaori_ros.runtime.port import ActionSpec
from muaori_ros.runtime.ros import run_node

class Shell:
    def __init__(self, rt):
        self.publisher = rt.publisher(topics.PUMP_COMMAND)
        # an action of its own: the in-process servers of the tests before may linger in discovery
        rt.action_server(ActionSpec("/muaori/test_shutdown_reach", m.REACH_TARGET), self.on_goal)
        rt.on_shutdown(self.on_shutdown)
        print("ready", flush=True)

    def on_goal(self, handle):
        print("goal", flush=True)

    def on_shutdown(self):
        self.publisher.publish(m.pump_command(0.0, "stop"))   # raises if the context is gone
        print("stopped", flush=True)

sys.exit(run_node(Shell, "muaori_test_shutdown"))
"""


def read_line(process, timeout_s=20.0):
    ready, _, _ = select.select([process.stdout], [], [], timeout_s)
    return process.stdout.readline().strip() if ready else None


@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_a_node_cleanly_while_a_goal_runs(two_nodes, stop_signal):
    _, client = two_nodes
    env = dict(os.environ, PYTHONPATH=f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    process = subprocess.Popen([sys.executable, "-c", NODE_PROGRAM], stdout=subprocess.PIPE,
                               text=True, env=env)
    try:
        assert read_line(process) == "ready"
        _, result = send_reach_goal(client, name="/muaori/test_shutdown_reach")
        assert read_line(process) == "goal"
        process.send_signal(stop_signal)
        assert process.wait(timeout=30) == 0
        assert read_line(process, 1.0) == "stopped"   # the pump stop was published
        assert wait_for(result.done)
        assert result.result().status == GoalStatus.STATUS_ABORTED
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(timeout=10)

"""RosRuntime against real rclpy (ROS 2 Jazzy with muaori_msgs built); skipped where rclpy is absent."""
import time

import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("muaori_msgs")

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

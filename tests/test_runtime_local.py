"""LocalRuntime: deterministic scheduling, ROS QoS semantics, parameters, services, actions."""
import logging

import pytest

from muaori_ros.errors import MessageError, ParameterError
from muaori_ros.io import messages as m
from muaori_ros.runtime import COMMANDS, LATCHED, SENSOR_DATA, ActionSpec, ServiceSpec, Topic
from muaori_ros.runtime.local import LocalGraph

CMD = Topic("/t/cmd", m.PUMP_COMMAND, COMMANDS)
ACTION = ActionSpec("/t/reach", m.REACH_TARGET)
SERVICE = ServiceSpec("/t/plan", m.PLAN_PATH)


class Talker:
    def __init__(self, rt):
        self.rt = rt
        self.period = rt.parameter("period_s", 0.1, "publish period")
        self.pub = rt.publisher(CMD)
        rt.timer(self.period, self.tick)
        self.sent = 0

    def tick(self):
        self.sent += 1
        self.pub.publish(m.pump_command(self.rt.now_s(), "flow", float(self.sent)))


class Listener:
    def __init__(self, rt, topic=CMD):
        self.rt = rt
        self.got = []
        rt.subscription(topic, lambda msg: self.got.append((rt.now_s(), msg)))


def test_timer_ticks_at_exact_multiples_of_its_period_without_drift():
    graph = LocalGraph()
    graph.add_node(Talker, "talker")
    listener = graph.add_node(Listener, "listener")
    graph.run_until(1000.0)
    assert len(listener.got) == 10000
    stamps = [m.stamp_ns(msg.header.stamp) for _, msg in listener.got]
    assert stamps[-1] == 1000 * 10**9 and stamps[4999] == 500 * 10**9


def test_two_runs_of_the_same_graph_give_identical_messages():
    def run():
        graph = LocalGraph()
        graph.add_node(Talker, "a")
        graph.add_node(Talker, "b", )
        listener = graph.add_node(Listener, "listener")
        graph.run_until(3.0)
        return [(t, m.serialize(msg)) for t, msg in listener.got]
    assert run() == run()


def test_a_subscriber_gets_its_own_copy_after_the_publishing_callback_returns():
    order = []

    class Publisher:
        def __init__(self, rt):
            pub = rt.publisher(CMD)
            message = m.pump_command(0.0, "flow", 1.0)

            def tick():
                pub.publish(message)
                order.append("published")
                message.flow_rate = 99.0   # mutating after publish must not leak
            rt.timer(1.0, tick)

    class Sub:
        def __init__(self, rt):
            rt.subscription(CMD, lambda msg: order.append(msg.flow_rate))
    graph = LocalGraph()
    graph.add_node(Publisher, "p")
    graph.add_node(Sub, "s")
    graph.run_until(1.0)
    assert order[0] == "published" and order[1] == pytest.approx(1e-6 / 60)


def test_a_reliable_subscription_gets_nothing_from_a_best_effort_publisher(caplog):
    best_effort = Topic(CMD.name, CMD.type, SENSOR_DATA)

    class Sensorish:
        def __init__(self, rt):
            pub = rt.publisher(best_effort)
            rt.timer(1.0, lambda: pub.publish(m.pump_command(rt.now_s(), "stop")))
    graph = LocalGraph()
    graph.add_node(Sensorish, "p")
    reliable = graph.add_node(Listener, "reliable")
    tolerant = graph.add_node(lambda rt: Listener(rt, best_effort), "tolerant")
    with caplog.at_level(logging.WARNING):
        graph.run_until(2.0)
    assert reliable.got == [] and len(tolerant.got) == 2
    assert "best effort" in caplog.text


def test_a_late_transient_local_subscriber_gets_the_last_message_and_a_volatile_one_does_not():
    latched = Topic("/t/state", m.PUMP_STATUS, LATCHED)

    class State:
        def __init__(self, rt):
            pub = rt.publisher(latched)
            for volume in (1.0, 2.0):
                pub.publish(m.pump_status(0.0, "idle", 0.0, volume))
    graph = LocalGraph()
    graph.add_node(State, "state")
    graph.run_until(1.0)
    late = graph.add_node(lambda rt: Listener(rt, latched), "late")
    volatile = graph.add_node(lambda rt: Listener(rt, Topic(latched.name, latched.type, COMMANDS)), "volatile")
    graph.run_until(2.0)
    assert [m.read_pump_status(msg).pumped_volume_ml for _, msg in late.got] == pytest.approx([2.0])
    assert volatile.got == []


def test_publishing_the_wrong_type_on_a_topic_is_refused():
    class Wrong:
        def __init__(self, rt):
            rt.publisher(CMD).publish(m.pump_status(0.0, "idle", 0.0, 0.0))
    with pytest.raises(MessageError, match="carries"):
        LocalGraph().add_node(Wrong, "wrong")


def test_parameters_come_from_ros_yaml_overrides_with_rclpy_type_rules():
    graph = LocalGraph(parameters={"talker": {"period_s": 0.5}, "/**": {"period_s": 0.2}})
    assert graph.add_node(Talker, "talker").period == 0.5
    assert graph.add_node(Talker, "other").period == 0.2
    with pytest.raises(ParameterError, match="decimal point"):
        LocalGraph(parameters={"talker": {"period_s": 1}}).add_node(Talker, "talker")


def test_a_misspelt_parameter_is_reported_as_unknown():
    graph = LocalGraph(parameters={"talker": {"perod_s": 0.5}})
    graph.add_node(Talker, "talker")
    assert graph.unknown_parameters() == {"talker": ["perod_s"]}


def test_a_timer_with_a_bad_period_is_refused():
    with pytest.raises(ParameterError):
        LocalGraph(parameters={"t": {"period_s": 0.0}}).add_node(Talker, "t")


def test_a_service_call_is_answered_asynchronously():
    answers = []

    class Server:
        def __init__(self, rt):
            rt.service(SERVICE, lambda req: m.make(f"{m.PLAN_PATH}_Response", success=True,
                                                    message=req.target_state))
    graph = LocalGraph()
    graph.add_node(Server, "server")
    client = graph.add_node(lambda rt: rt, "client")
    client.call_service(SERVICE, m.make(f"{m.PLAN_PATH}_Request", target_state="01"), answers.append)
    assert answers == []
    graph.run_for(0.0)
    assert answers[0].success and answers[0].message == "01"


class Reacher:
    """A toy action server: three feedback steps one second apart, cancellable."""

    def __init__(self, rt):
        self.rt = rt
        self.handle = None
        rt.action_server(ACTION, self.on_goal)
        rt.timer(1.0, self.step)
        self.steps = 0

    def on_goal(self, handle):
        self.handle, self.steps = handle, 0

    def step(self):
        if self.handle is None or not self.handle.active:
            return
        if self.handle.cancel_requested:
            self.handle.canceled(m.make(f"{m.REACH_TARGET}_Result", message="canceled"))
            return
        self.steps += 1
        self.handle.publish_feedback(m.make(f"{m.REACH_TARGET}_Feedback", waypoint_index=self.steps))
        if self.steps == 3:
            self.handle.succeed(m.make(f"{m.REACH_TARGET}_Result", success=True))


def test_an_action_goal_gets_feedback_then_its_result():
    graph = LocalGraph()
    graph.add_node(Reacher, "reacher")
    feedback, results = [], []
    graph.send_goal(ACTION, m.make(f"{m.REACH_TARGET}_Goal", target_state="11"),
                    lambda status, result: results.append((status, result.success)),
                    lambda fb: feedback.append(fb.waypoint_index))
    graph.run_until(10.0)
    assert feedback == [1, 2, 3] and results == [("succeeded", True)]


def test_a_cancelled_goal_ends_canceled_without_further_feedback():
    graph = LocalGraph()
    graph.add_node(Reacher, "reacher")
    feedback, results = [], []
    handle = graph.send_goal(ACTION, m.make(f"{m.REACH_TARGET}_Goal"),
                             lambda status, result: results.append(status), feedback.append)
    graph.run_until(1.5)
    handle.request_cancel()
    graph.run_until(10.0)
    assert len(feedback) == 1 and results == ["canceled"]


def test_shutdown_runs_every_nodes_callbacks_last_node_first_and_drops_later_events():
    calls = []

    def shell(name):
        def make(rt):
            rt.on_shutdown(lambda: calls.append(name))
            rt.timer(1.0, lambda: calls.append(f"tick {name}"))
        return make
    graph = LocalGraph()
    graph.add_node(shell("a"), "a")
    graph.add_node(shell("b"), "b")
    graph.run_until(1.0)
    graph.shutdown()
    graph.run_until(5.0)
    assert calls == ["tick a", "tick b", "b", "a"]


class FakeTime:
    """A stand-in for the time module: sleeping (the clock's or a blocking callback's) moves
    time on by exactly that much, so wall-clock scheduling is checked without waiting."""

    def __init__(self):
        self.t_ns = 10**9   # small: the graph's float seconds keep every nanosecond
        self.slept = []

    def time_ns(self):
        return self.t_ns

    def monotonic_ns(self):
        return self.t_ns

    def sleep(self, seconds):
        self.slept.append(seconds)
        self.t_ns += round(seconds * 1e9)


def test_the_wall_clock_mode_sleeps_until_each_event_and_then_to_the_end():
    from muaori_ros.runtime.local import WallClock
    fake = FakeTime()
    graph = LocalGraph(clock=WallClock(fake))
    start = graph.now_s()
    listener = graph.add_node(Listener, "listener")
    graph.add_node(lambda rt: Talker(rt), "talker")
    graph.run_for(0.25)
    assert sum(fake.slept) == pytest.approx(0.25, abs=1e-9)     # 0.1, 0.1 to the ticks, 0.05 to the end
    assert fake.slept == pytest.approx([0.1, 0.1, 0.05], abs=1e-9)
    assert [t - start for t, _ in listener.got] == pytest.approx([0.1, 0.2], abs=1e-9)


def test_a_late_wall_clock_timer_skips_missed_ticks_instead_of_bursting():
    from muaori_ros.runtime.local import WallClock
    fake = FakeTime()
    ticks = []

    class Slow:
        def __init__(self, rt):
            def tick():
                ticks.append(rt.now_s())
                if len(ticks) == 1:
                    fake.sleep(0.32)   # a blocking device call, over six periods long
            rt.timer(0.05, tick)
    graph = LocalGraph(clock=WallClock(fake))
    start = graph.now_s()
    graph.add_node(Slow, "slow")
    graph.run_for(0.5)
    # The first tick (0.05) blocks until 0.37: the tick due at 0.10 runs late, once; those due
    # at 0.15 .. 0.35 are skipped, not fired in a burst; the original grid resumes at 0.40.
    assert [t - start for t in ticks] == pytest.approx([0.05, 0.37, 0.40, 0.45, 0.50], abs=1e-9)

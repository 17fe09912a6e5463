"""The `live` node in a real ROS 2 graph: sim, estimator, planner, sequencer, markers and live
each in its own process over DDS, on the sim's /clock at TIME_SCALE times the wall (the demo
scene, its tour off). A protocol client reaches the graph's topics through the live node only
(every channel with the schema the bag's would have, payloads that decode as their types) and
publishes a target, which the planner plans and the actuator reaches.
"""
from __future__ import annotations

import re
import signal
import time

import numpy as np
import pytest

from tests.ros_support import isolate_domain, require_ros, wait_for

pytest.importorskip("foxglove", reason="foxglove-sdk is not installed (pip install foxglove-sdk)")
pytest.importorskip("websockets", reason="websockets is not installed")

pytestmark = pytest.mark.slow   # a real ROS 2 graph: tens of seconds of wall clock
TIME_SCALE = 10.0
DEMO_TARGET_MM = (3.48, -6.1, 43.19)     # the demo's point (s^{10} under a light vacuum)
WATCHED = ("/muaori/pressure", "/muaori/state", "/muaori/markers", "/muaori/pump/status")
STALE_S = 10.0   # simulated seconds: 1 s of wall at TIME_SCALE


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    require_ros()
    isolate_domain()
    from muaori_ros.ros_graph import RosGraph
    folder = tmp_path_factory.mktemp("ros_live")
    # At 10x the wall a 0.5 s stale-pressure limit is 50 ms of wall clock: a loaded 2-core
    # machine held the sim's readings that long and the sequencer stopped safely (a CI run).
    # This test is about the live view; the limits are tested on their own (test_sequencer,
    # test_pump_guard).
    ros_graph = RosGraph("demo", folder, time_scale=TIME_SCALE,
                         overrides={"planner": {"targets_mm": "", "target_states": ""},
                                    "sequencer": {"stale_after_s": STALE_S},
                                    "sim": {"stale_pressure_s": STALE_S}},
                         only=("sim", "estimator", "planner", "sequencer", "markers"),
                         extra_nodes=(("live", "live", {"host": "127.0.0.1", "port": 0}),)).start()
    try:
        yield ros_graph
    finally:
        ros_graph.stop()


def live_url(ros_graph) -> str:
    found = wait_for(lambda: re.search(r"live view on (ws://[0-9.]+:[0-9]+)", ros_graph.node("live").log()), 120)
    assert found, ros_graph.node("live").log()[-3000:]
    return found.group(1)


def test_a_protocol_client_watches_the_ros_graph_and_its_target_is_reached(graph):
    from muaori_ros.io import messages, topics
    from muaori_ros.live import schemas
    from tests.live_client import ProtocolClient
    types = {t.name: t.type for t in topics.TOPICS}
    client = ProtocolClient(live_url(graph))
    try:
        client.subscribe(*WATCHED, topics.PLAN.name, topics.SEQUENCER_STATUS.name)
        assert client.wait(lambda: all(client.received(t) for t in WATCHED), 120), \
            {t: len(client.received(t)) for t in WATCHED}
        for name in WATCHED:
            channel = client.channels[name]
            assert (channel["schemaName"], channel["encoding"], channel["schemaEncoding"]) == \
                (types[name], "cdr", "ros2msg")
            assert channel["schema"] == schemas.definition(types[name])
            messages.deserialize(client.received(name)[-1].payload, types[name])
        # published by the graph's own nodes over DDS, taken by the live node as raw CDR
        state = messages.read_actuator_state(
            messages.deserialize(client.received(topics.STATE.name)[-1].payload, topics.STATE.type))
        assert state.state == 0

        client.advertise(1, topics.TARGET.name, topics.TARGET.type)
        target = messages.serialize(messages.point_stamped(0.0, "muaori_base", DEMO_TARGET_MM))

        def planned():
            return client.received(topics.PLAN.name)
        # a target the live node publishes before DDS has matched it with the planner is lost,
        # as a `ros2 topic pub` would be: send again (every 2 s of wall) until a plan comes
        deadline = time.monotonic() + 60
        while not planned() and time.monotonic() < deadline:
            client.publish(1, target)
            client.wait(planned, 2.0)
        assert planned(), graph.node("live").log()[-2000:] + graph.node("planner").log()[-2000:]

        def reached():
            latest = client.received(topics.STATE.name)[-1]
            tip = messages.read_actuator_state(messages.deserialize(latest.payload, topics.STATE.type)).tip_mm
            done = any(b"done" in m.payload and messages.read_diagnostic_status(messages.deserialize(
                m.payload, topics.SEQUENCER_STATUS.type)).values.get("phase") == "done"
                for m in client.received(topics.SEQUENCER_STATUS.name))
            return done and np.linalg.norm(np.asarray(tip) - DEMO_TARGET_MM) < 1.0
        assert client.wait(reached, 60 + 3 * 300 / TIME_SCALE), graph.node("sequencer").log()[-3000:]
    finally:
        client.close()
    codes = graph.stop(signal.SIGINT)
    assert codes == {name: 0 for name in codes}, {n.name: n.log()[-1500:] for n in graph.nodes}

"""Live mode end to end: `muaori run --live` against a real protocol client.

The runs are the shipped demo scene (or a copy without its tour, where a client's target
is the only one), in a background thread; the client speaks the protocol over a socket on
the loopback. Nothing here waits on wall-clock luck: every wait is on a condition (a
message, an answer, the run's end), with a generous limit.
"""
from __future__ import annotations

import re
import socket
import threading
from concurrent.futures import Future
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("foxglove", reason="foxglove-sdk is not installed (pip install foxglove-sdk)")
pytest.importorskip("websockets", reason="websockets is not installed")

from websockets.exceptions import ConnectionClosed  # noqa: E402

from muaori_ros.io import messages, topics  # noqa: E402
from muaori_ros.io.bag import bag_topics, read_bag  # noqa: E402
from muaori_ros.live import schemas  # noqa: E402
from muaori_ros.runner import LiveOptions, run_scene  # noqa: E402
from muaori_ros.scene import load_scene  # noqa: E402
from tests.conftest import ROOT  # noqa: E402
from tests.ros_support import wait_for  # noqa: E402
from tests.live_client import ProtocolClient, bag_schemas, raw_handshake, stalled_subscriber  # noqa: E402

DEMO_TARGET_MM = (3.48, -6.1, 43.19)     # the demo's point (s^{10} under a light vacuum)
# every topic of the stack, the graph's time, and the target states viewers send
ADVERTISED = {t.name for t in topics.TOPICS} | {"/clock", "/muaori/target_state"}


class LiveRun:
    """run_scene in a thread; `url` once the server listens, `report()` when it ends.

    `stop()` ends the run as Ctrl-C does, at its next slice: a test that has seen what it
    waits for need not sit out the scene's length (which is then only a backstop)."""

    def __init__(self, scene, out: Path, *, duration_s: float, speed: float, host="127.0.0.1"):
        self._listening = threading.Event()
        self._stop = threading.Event()
        self.url = None
        self._report: Future = Future()

        def announce(text: str) -> None:
            self.url = text.split(" on ", 1)[1].split(" ")[0]
            self._listening.set()

        def interrupt_when_stopped(_progress) -> None:
            if self._stop.is_set():
                raise KeyboardInterrupt

        def run() -> None:
            try:
                self._report.set_result(run_scene(scene, out, duration_s=duration_s, announce=announce,
                                                  live=LiveOptions(host, 0, speed),
                                                  progress=interrupt_when_stopped))
            except BaseException as exc:  # noqa: BLE001 - handed to the test
                self._report.set_exception(exc)
                self._listening.set()

        self.thread = threading.Thread(target=run, daemon=True)
        self.thread.start()
        assert self._listening.wait(120), "the live server never started"
        if self._report.done():
            self._report.result()

    def report(self, timeout: float = 600) -> dict:
        return self._report.result(timeout=timeout)

    def stop(self) -> dict:
        """End the run now (as Ctrl-C) and return its report."""
        self._stop.set()
        return self.report()


def sequencer_done(client: ProtocolClient) -> bool:
    """The sequencer has said, on a status a client received, that a path is done."""
    return any(messages.read_diagnostic_status(
        messages.deserialize(m.payload, topics.SEQUENCER_STATUS.type)).values.get("phase") == "done"
        for m in client.received(topics.SEQUENCER_STATUS.name) if b"done" in m.payload)


def tourless_demo(tmp_path: Path, duration_s: float) -> Path:
    """The demo scene with no tour of its own: a client's target is the only one."""
    raw = yaml.safe_load((ROOT / "config" / "scenes" / "demo.yaml").read_text())
    raw["name"] = "demo_live"
    raw["duration_s"] = duration_s
    raw.pop("until")
    raw["nodes"]["planner"]["parameters"].pop("targets_mm")
    raw["nodes"]["planner"]["parameters"].pop("target_states")
    raw["nodes"]["sim"]["parameter_files"] = [str(ROOT / "config" / "params" / "sim.yaml")]
    path = tmp_path / "demo_live.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def bag_messages(bag: Path) -> list[tuple[str, int, bytes]]:
    return [(m.topic, m.t_ns, m.data) for m in read_bag(bag)]


@pytest.fixture(scope="module")
def plain_demo_60(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("plain")
    run_scene(load_scene("demo"), out, duration_s=60.0)
    return out / "bag"


def test_a_watched_run_serves_every_topic_with_the_bags_schema_and_bytes_and_leaves_the_same_bag(
        tmp_path, plain_demo_60):
    run = LiveRun(load_scene("demo"), tmp_path, duration_s=60.0, speed=10.0)
    client = ProtocolClient(run.url)
    client.subscribe(*(t.name for t in topics.TOPICS), "/clock")
    report = run.report()
    client.close()
    bag = tmp_path / "bag"
    assert bag_messages(bag) == bag_messages(plain_demo_60)
    assert {t.name: t.count for t in bag_topics(bag)} == {t.name: t.count for t in bag_topics(plain_demo_60)}
    # advertise: every topic of the stack (so every topic of the bag), each with the bag's schema
    assert set(client.channels) == ADVERTISED
    for topic, (typename, definition) in bag_schemas(bag).items():
        channel = client.channels[topic]
        assert (channel["schemaName"], channel["schemaEncoding"], channel["encoding"]) == \
            (typename, "ros2msg", "cdr")
        assert channel["schema"] == definition
    assert client.channels["/clock"]["schemaName"] == schemas.CLOCK
    # what arrived is what the bag holds: same bytes at the same (simulated) time
    in_bag = set(bag_messages(bag))
    for name in (topics.PRESSURE.name, topics.STATE.name, topics.MARKERS.name):
        got = client.received(name)
        assert got, f"nothing received on {name}"
        assert {(m.topic, m.t_ns, m.payload) for m in got} <= in_bag
        messages.deserialize(got[-1].payload, {t.name: t.type for t in topics.TOPICS}[name])
    # every message but the few the nodes publish while the graph shuts down
    total = sum(t.count for t in bag_topics(bag))
    assert total - 10 <= report["live"]["forwarded"] <= total
    # the viewer's clock follows the simulated one
    assert client.times and max(client.times) <= 60 * 10**9
    assert "time" in client.server_info["capabilities"]


def point_target(xyz_mm, frame="muaori_base") -> bytes:
    return messages.serialize(messages.point_stamped(0.0, frame, xyz_mm))


def test_a_target_published_by_a_client_is_planned_and_reached(tmp_path):
    run = LiveRun(load_scene(tourless_demo(tmp_path, 400.0)), tmp_path, duration_s=400.0, speed=40.0)
    client = ProtocolClient(run.url)
    client.subscribe(topics.SEQUENCER_STATUS.name)
    client.advertise(1, topics.TARGET.name, topics.TARGET.type)
    # the planner needs the estimator's belief first; the target waits for /muaori/state
    client.subscribe(topics.STATE.name)
    assert client.wait(lambda: client.received(topics.STATE.name))   # the planner has a belief
    client.publish(1, point_target(DEMO_TARGET_MM))
    assert client.wait(lambda: sequencer_done(client), 300)
    report = run.stop()
    client.close()
    assert not report["failed"], report["faults"]
    [path] = report["paths"]
    assert path["phase"] == "done" and path["snaps_confirmed"] == path["snaps_expected"] == 1
    targets = [m.decode() for m in read_bag(tmp_path / "bag") if m.topic == topics.TARGET.name]
    assert len(targets) == 1 and targets[0].header.frame_id == "muaori_base"
    last_state = [m for m in read_bag(tmp_path / "bag") if m.topic == topics.STATE.name][-1].decode()
    tip = messages.read_actuator_state(last_state).tip_mm
    assert np.linalg.norm(tip - np.array(DEMO_TARGET_MM)) < 1.0


def test_a_viewer_hears_why_its_target_is_refused_and_a_refused_target_goes_nowhere(tmp_path):
    """The planner's reasons (out of reach, another frame) and a running path come back to the
    viewer as status messages; only the target that was taken reaches /muaori/target."""
    run = LiveRun(load_scene(tourless_demo(tmp_path, 400.0)), tmp_path, duration_s=400.0, speed=40.0)
    client = ProtocolClient(run.url)
    client.subscribe(topics.STATE.name, topics.SEQUENCER_STATUS.name)
    client.advertise(1, topics.TARGET.name, topics.TARGET.type)
    assert client.wait(lambda: client.received(topics.STATE.name))   # the planner has a belief

    def status_saying(*words):
        return lambda: any(all(w in s["message"] for w in words) for s in client.statuses)

    def next_target_allowed():   # the gate takes one target per control_interval_s (0.5 s)
        wait_for(lambda: False, 0.6)

    client.publish(1, point_target((1000.0, 1000.0, 1000.0)))
    assert client.wait(status_saying("rejected by the planner", "out of reach"), 60), client.statuses
    next_target_allowed()
    client.publish(1, point_target(DEMO_TARGET_MM, frame="map"))
    assert client.wait(status_saying("rejected by the planner", "frame 'map'"), 60), client.statuses
    next_target_allowed()
    client.publish(1, point_target(DEMO_TARGET_MM))

    def running():
        return any(b"approach" in m.payload for m in client.received(topics.SEQUENCER_STATUS.name))
    assert client.wait(running, 60)
    next_target_allowed()
    client.publish(1, point_target(DEMO_TARGET_MM))
    assert client.wait(status_saying("refused", "running a path"), 60), client.statuses
    assert client.wait(lambda: sequencer_done(client), 300)
    report = run.stop()
    client.close()
    [path] = report["paths"]
    assert path["phase"] == "done"
    targets = [m.decode() for m in read_bag(tmp_path / "bag") if m.topic == topics.TARGET.name]
    assert len(targets) == 1 and targets[0].header.frame_id == "muaori_base"


def test_a_target_state_from_a_client_is_planned_by_the_planner_and_sent_to_the_sequencer(tmp_path):
    run = LiveRun(load_scene(tourless_demo(tmp_path, 60.0)), tmp_path, duration_s=60.0, speed=20.0)
    client = ProtocolClient(run.url)
    client.subscribe(topics.STATE.name, "/muaori/target_state")
    assert client.wait(lambda: client.received(topics.STATE.name))   # the planner has a belief
    # the channel's schema is what a viewer builds the message from
    assert client.channels["/muaori/target_state"]["schemaName"] == schemas.STRING
    client.advertise(2, "/muaori/target_state", schemas.STRING)
    client.publish(2, messages.serialize(messages.make(schemas.STRING, data="s^{01}"), schemas.STRING))
    assert client.wait(lambda: client.received("/muaori/target_state"))
    report = run.report()
    client.close()
    [sent] = client.received("/muaori/target_state")   # the label the graph took, for the viewers
    assert messages.deserialize(sent.payload, schemas.STRING).data == "s^{01}"
    plans = [m.decode() for m in read_bag(tmp_path / "bag") if m.topic == topics.PLAN.name]
    assert [p.goal_label for p in plans] == ["s^{01}"]
    # from rest (s^{00}): out past p+_4 (both groups snap), back in past p-_2
    assert report["paths"] and report["paths"][0]["snaps_expected"] == 3


def test_plan_path_is_callable_from_the_viewer_and_answers_as_the_planner_does(tmp_path):
    run = LiveRun(load_scene(tourless_demo(tmp_path, 60.0)), tmp_path, duration_s=60.0, speed=5.0)
    client = ProtocolClient(run.url)
    client.subscribe(topics.STATE.name)
    assert client.wait(lambda: client.received(topics.STATE.name))   # the planner has a belief
    service = client.services[topics.PLAN_SERVICE.name]
    assert service["type"] == topics.PLAN_SERVICE.type
    assert service["request"]["schema"] == schemas.definition(f"{topics.PLAN_SERVICE.type}_Request")
    kind, answer = client.call_service(topics.PLAN_SERVICE.name, messages.serialize(
        messages.plan_request(target_state="01")))
    assert kind == "response"
    response = messages.deserialize(answer, f"{topics.PLAN_SERVICE.type}_Response")
    assert response.success and response.path.goal_label == "s^{01}" and len(response.path.waypoints) == 3
    target = messages.point_stamped(0.0, "elsewhere", DEMO_TARGET_MM)
    kind, answer = client.call_service(topics.PLAN_SERVICE.name, messages.serialize(
        messages.plan_request(target=target)))
    response = messages.deserialize(answer, f"{topics.PLAN_SERVICE.type}_Response")
    assert not response.success and "frame" in response.message
    kind, answer = client.call_service(topics.PLAN_SERVICE.name, b"\x00\x01\x00\x00garbage")
    assert kind == "failure" and "PlanPath_Request" in answer
    report = run.stop()
    client.close()
    assert not report["failed"] and report["paths"] == []   # planned, never executed


def test_the_stop_service_halts_the_pump_mid_path_and_holds_until_a_reset(tmp_path):
    run = LiveRun(load_scene("demo"), tmp_path, duration_s=80.0, speed=10.0)
    client = ProtocolClient(run.url)
    client.subscribe(topics.PUMP_STATUS.name)

    def infusing():
        return any(messages.read_pump_status(messages.deserialize(m.payload, topics.PUMP_STATUS.type)).state
                   == "infusing" for m in client.received(topics.PUMP_STATUS.name))
    assert client.wait(infusing)
    kind, answer = client.call_service("/muaori/stop_pump", b"anything at all")
    assert kind == "response"
    done, text = schemas.read_trigger_response(answer)
    assert done and "halt" in text

    def held_for(seconds):   # the pump's statuses say safety_stop for `seconds` of the run
        received = client.received(topics.PUMP_STATUS.name)
        stopped = [m.t_ns for m in received if messages.read_pump_status(
            messages.deserialize(m.payload, topics.PUMP_STATUS.type)).state == "safety_stop"]
        return bool(stopped) and received[-1].t_ns - stopped[0] >= seconds * 1e9
    assert client.wait(lambda: held_for(30.0))
    report = run.stop()
    client.close()
    bag = list(read_bag(tmp_path / "bag"))
    [halt] = [m for m in bag if m.topic == topics.PUMP_COMMAND.name and m.decode().mode == 3]
    after = [messages.read_pump_status(m.decode()) for m in bag
             if m.topic == topics.PUMP_STATUS.name and m.t_ns > halt.t_ns]
    assert after and all(s.state == "safety_stop" and s.flow_ml_min == 0.0 for s in after)
    assert report["failed"] and "halt commanded" in report["stopped"]
    assert report["paths"][0]["fault"]["kind"] == "pump_fault"


# besides these: a client that subscribes to everything and never reads, 20 that come and go,
# a handshake without the protocol's name, and one that sends a frame over the size limit
HOSTILE_JSON = ["not json {", "[]", '{"op": "subscribe"}', '{"op": "advertise", "channels": "x"}',
                '{"op": "no_such_op"}', '{"op": "unsubscribe", "subscriptionIds": [99]}']


def test_hostile_clients_are_refused_and_the_run_is_the_same_as_without_them(tmp_path, plain_demo_60):
    run = LiveRun(load_scene("demo"), tmp_path, duration_s=60.0, speed=10.0)
    watcher = ProtocolClient(run.url)
    watcher.subscribe(topics.PRESSURE.name)
    assert watcher.wait(lambda: set(watcher.channels) == ADVERTISED)
    stalled = stalled_subscriber(run.url, [c["id"] for c in watcher.channels.values()])
    hostile = ProtocolClient(run.url)
    for text in HOSTILE_JSON:
        hostile.send_raw(text)
    hostile.advertise(1, topics.TARGET.name, schemas.STRING)                  # wrong schema
    hostile.advertise(2, topics.TARGET.name, topics.TARGET.type, encoding="json")
    hostile.advertise(3, topics.PUMP_COMMAND.name, topics.PUMP_COMMAND.type)  # not for clients
    hostile.advertise(4, "/muaori/target_state", schemas.STRING)
    for channel in (1, 2, 3):
        hostile.publish(channel, point_target(DEMO_TARGET_MM))
    hostile.publish(77, point_target(DEMO_TARGET_MM))                           # unknown channel
    hostile.publish(4, b"\x00\x01\x00\x00" + b"\xff" * (1 << 20))              # huge payload
    hostile.publish(4, b"\x00\x01\x00")                                        # cut CDR
    hostile.publish(4, messages.serialize(messages.make(schemas.STRING, data="x" * 100), schemas.STRING))
    hostile.call_service(topics.PLAN_SERVICE.name, b"\x00" * 5000)
    assert hostile.wait(lambda: len(hostile.statuses) >= 8)
    for _ in range(20):                                                       # come and go
        ProtocolClient(run.url).close()
    reply, sock = raw_handshake(run.url, ["Sec-WebSocket-Protocol: chat"])    # not the protocol
    sock.close()
    assert reply.startswith(b"HTTP/1.1 400")
    giant = ProtocolClient(run.url)
    try:
        giant.send_raw(b"\x01" + b"\x00" * (20 << 20))                        # over the frame limit
    except (OSError, ConnectionClosed):
        pass   # the server may drop the connection before the frame is through
    assert giant.wait(lambda: giant.closed)
    report = run.report()
    watcher.close()
    hostile.close()
    stalled.close()
    assert not report["failed"] and report["stopped"] == "duration"
    assert report["live"]["refused"] >= 8
    assert bag_messages(tmp_path / "bag") == bag_messages(plain_demo_60)
    assert watcher.received(topics.PRESSURE.name)
    refused = " ".join(s["message"] for s in hostile.statuses)
    for reason in ("carries geometry_msgs/msg/PointStamped", "takes cdr", "clients may publish only",
                   "over the 4096-byte limit", "not a valid std_msgs/msg/String", "state label"):
        assert reason in refused


def test_the_server_listens_only_on_the_address_it_was_given(tmp_path):
    run = LiveRun(load_scene("demo"), tmp_path, duration_s=60.0, speed=1.0)
    port = int(run.url.rsplit(":", 1)[1])
    assert run.url.startswith("ws://127.0.0.1:")
    with socket.create_connection(("127.0.0.1", port), timeout=10):
        pass
    with pytest.raises(OSError):   # another loopback address of this machine: nothing there
        socket.create_connection(("127.0.0.2", port), timeout=10).close()
    run.stop()


@pytest.fixture(scope="module")
def plain_demo(tmp_path_factory) -> tuple[Path, dict]:
    """`muaori run demo` as it runs without --live: to the end of its tour."""
    out = tmp_path_factory.mktemp("plain_demo")
    report = run_scene(load_scene("demo"), out)
    assert report["stopped"] == "planner finished"
    return out / "bag", report


def plan_done(client: ProtocolClient, wanted) -> bool:
    """The sequencer is done with the last plan a client saw that `wanted(plan)` picks."""
    # /muaori/plan is latched one deep: a client that joins late sees only the last plan
    plans = [messages.deserialize(p.payload, topics.PLAN.type) for p in client.received(topics.PLAN.name)]
    picked = [p for p in plans if wanted(p)]
    if not picked:
        return False
    plan_ns = str(messages.stamp_ns(picked[-1].header.stamp))
    for m in client.received(topics.SEQUENCER_STATUS.name):
        if b"done" in m.payload:   # decode only the few that can say so
            values = messages.read_diagnostic_status(
                messages.deserialize(m.payload, topics.SEQUENCER_STATUS.type)).values
            if values.get("phase") == "done" and values.get("plan_ns") == plan_ns:
                return True
    return False


@pytest.mark.slow   # the demo's whole tour twice, once paced to the wall
def test_muaori_run_demo_live_serves_the_demo_takes_a_viewers_target_and_keeps_the_plain_runs_bag(
        tmp_path, plain_demo):
    """The command as a user runs it: the demo's own tour watched, then a target from the
    viewer, reached; until the viewer sent it, the bag is message for message the bag of
    `muaori run demo` (which ends with the tour)."""
    import json
    import signal
    import subprocess
    import sys
    process = subprocess.Popen(
        [sys.executable, "-m", "muaori_ros.cli", "run", "demo", "--live", "127.0.0.1:0", "--speed", "100",
         "--duration", "5000", "--out", str(tmp_path), "--json"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = None
        for line in process.stderr:
            if "live view on " in line:
                url = line.split(" on ", 1)[1].split(" ")[0]
                break
        assert url, "no live server announced"
        progress = []    # the pipe kept drained; the progress lines kept
        threading.Thread(target=lambda: progress.extend(process.stderr), daemon=True).start()
        viewer = ProtocolClient(url)
        viewer.subscribe(topics.PRESSURE.name, topics.STATE.name, topics.MARKERS.name)
        assert viewer.wait(lambda: all(viewer.received(t) for t in
                                       (topics.PRESSURE.name, topics.STATE.name, topics.MARKERS.name)))
        viewer.close()
        client = ProtocolClient(url)
        client.subscribe(topics.PLAN.name, topics.SEQUENCER_STATUS.name)
        # the tour's second path (to s^{01}) done
        assert client.wait(lambda: plan_done(client, lambda p: p.goal_label == "s^{01}"), timeout=300)
        client.advertise(1, topics.TARGET.name, topics.TARGET.type)
        client.publish(1, point_target(DEMO_TARGET_MM))
        # the viewer's path (back to s^{10}), planned after the tour's last, done: then Ctrl-C
        tour_end_ns = max(messages.stamp_ns(messages.deserialize(p.payload, topics.PLAN.type).header.stamp)
                          for p in client.received(topics.PLAN.name))
        assert client.wait(lambda: plan_done(client, lambda p: p.goal_label == "s^{10}" and
                                             messages.stamp_ns(p.header.stamp) > tour_end_ns), timeout=300)
        process.send_signal(signal.SIGINT)
        out, _ = process.communicate(timeout=120)
        client.close()
    finally:
        if process.poll() is None:
            process.kill()
    report = json.loads(out)
    assert process.returncode == 130 and report["stopped"] == "interrupted"
    assert [p.get("phase") for p in report["paths"]] == ["done", "done", "done"], report["paths"]
    # after the tour, progress counts towards the run's length (what ends a live run)
    counted = [int(m.group(1)) for line in progress
               if (m := re.search(r"(\d+) of 5000 simulated s of the scene's length", line))]
    assert any(done > 0 for done in counted), progress[-5:]
    bag = list(read_bag(tmp_path / "bag"))
    last_state = [m for m in bag if m.topic == topics.STATE.name][-1].decode()
    assert np.linalg.norm(messages.read_actuator_state(last_state).tip_mm - np.array(DEMO_TARGET_MM)) < 1.0
    # the plain run's bag, up to its end (before its shutdown) or the viewer's target
    plain_bag, plain_report = plain_demo
    [viewer_target] = [m.t_ns for m in bag if m.topic == topics.TARGET.name]
    cut_ns = min(viewer_target, round(plain_report["sim_seconds"] * 1e9))
    live_part = [(m.topic, m.t_ns, m.data) for m in bag if m.t_ns < cut_ns]
    plain_part = [(m.topic, m.t_ns, m.data) for m in read_bag(plain_bag) if m.t_ns < cut_ns]
    assert len(plain_part) > 1000 and live_part == plain_part

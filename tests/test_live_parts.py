"""The parts of live mode that need no socket: addresses, the paced clock, raw subscriptions,
the client gate's rules, the pump's halt, and the CLI's options."""
from __future__ import annotations

import socket
import threading

import pytest

from muaori_ros.drivers.pump_guard import PumpGuard, SafetyLimits
from muaori_ros.errors import ParameterError
from muaori_ros.io import messages as m
from muaori_ros.live.address import DEFAULT_HOST, DEFAULT_PORT, parse_address
from muaori_ros.live.gate import ClientGate, GateSettings, MAX_PAYLOAD_BYTES, Refused
from muaori_ros.live import schemas
from muaori_ros.runtime import COMMANDS, LATCHED, Topic
from muaori_ros.runtime.local import LocalGraph
from muaori_ros.runtime.paced_clock import PacedSimClock
from tests.cli import muaori
from tests.test_runtime_local import FakeTime as FakeWall   # sleeping advances its own time

CMD = Topic("/t/cmd", m.PUMP_COMMAND, COMMANDS)
LATCHED_CMD = Topic("/t/latched", m.PUMP_COMMAND, LATCHED)


@pytest.mark.parametrize("text, expected", [
    (None, (DEFAULT_HOST, DEFAULT_PORT)), ("", (DEFAULT_HOST, DEFAULT_PORT)),
    ("9000", (DEFAULT_HOST, 9000)), ("0.0.0.0:8766", ("0.0.0.0", 8766)),
    ("localhost", ("localhost", DEFAULT_PORT)), (":9001", (DEFAULT_HOST, 9001)),
    ("[::1]:9002", ("::1", 9002)), ("[::1]", ("::1", DEFAULT_PORT))])
def test_live_addresses_default_to_the_loopback_on_8765(text, expected):
    assert parse_address(text) == expected


@pytest.mark.parametrize("text", ["host:99999", "host:port", "::1:8765", "[::1", "[::1]x", "h:-1"])
def test_bad_live_addresses_are_refused_with_the_form_to_use(text):
    with pytest.raises(ParameterError, match="live address"):
        parse_address(text)


@pytest.mark.parametrize("host, loopback", [("127.0.0.1", True), ("127.0.0.5", True), ("::1", True),
                                             ("localhost", True), ("0.0.0.0", False), ("::", False),
                                             ("192.0.2.7", False), ("lab-pc.example", False)])
def test_only_loopback_hosts_count_as_this_machine_only(host, loopback):
    from muaori_ros.live.address import is_loopback
    assert is_loopback(host) is loopback


def test_the_paced_clock_keeps_simulated_time_and_waits_for_the_wall():
    wall = FakeWall()
    clock = PacedSimClock(speed=4.0, source=wall)
    clock.wait_until(8 * 10**9)                 # 8 simulated s at 4x: 2 s of wall
    assert clock.now_ns == 8 * 10**9 and wall.slept == [2.0]
    wall.t_ns += 5 * 10**9                      # the run fell behind by 3 s of wall
    clock.wait_until(12 * 10**9)                # due at 3 s of wall: already past, no sleep
    assert clock.now_ns == 12 * 10**9 and wall.slept == [2.0]


@pytest.mark.parametrize("speed", [0.0, -1.0, float("nan"), float("inf")])
def test_a_nonsense_speed_factor_is_refused(speed):
    with pytest.raises(ParameterError, match="speed"):
        PacedSimClock(speed)


def test_a_paced_graph_gives_the_same_messages_as_an_unpaced_one():
    def run(clock):
        graph = LocalGraph(clock=clock)
        got = []

        class Node:
            def __init__(self, rt):
                pub = rt.publisher(CMD)
                rt.timer(0.5, lambda: pub.publish(m.pump_command(rt.now_s(), "stop")))
                rt.subscription(CMD, lambda msg: got.append((rt.now_s(), m.serialize(msg))))
        graph.add_node(Node, "n")
        graph.run_until(10.0)
        return got
    assert run(PacedSimClock(2.0, source=FakeWall())) == run(None)


class RawListener:
    def __init__(self, rt, topic=CMD):
        self.got = []
        rt.raw_subscription(topic, lambda data: self.got.append((rt.now_s(), data)))


class Recorder:
    def __init__(self):
        self.written = []

    def add_topic(self, topic):
        pass

    def write(self, topic, t_ns, data):
        self.written.append((topic.name, t_ns, data))


def test_a_raw_subscription_gets_the_very_bytes_the_recorder_writes():
    recorder = Recorder()
    graph = LocalGraph(recorder=recorder)

    class Talker:
        def __init__(self, rt):
            pub = rt.publisher(CMD)
            rt.timer(0.1, lambda: pub.publish(m.pump_command(rt.now_s(), "flow", 2.5)))
    graph.add_node(Talker, "talker")
    raw = graph.add_node(RawListener, "raw")
    graph.run_until(1.0)
    assert [data for _, data in raw.got] == [data for _, _, data in recorder.written]
    assert [round(t * 1e9) for t, _ in raw.got] == [t for _, t, _ in recorder.written]
    assert all(isinstance(data, bytes) for _, data in raw.got)


def test_a_late_raw_subscription_to_a_latched_topic_gets_the_last_message_as_bytes():
    graph = LocalGraph()

    class Latcher:
        def __init__(self, rt):
            self.pub = rt.publisher(LATCHED_CMD)
            self.pub.publish(m.pump_command(0.0, "reset"))
    graph.add_node(Latcher, "latcher")
    graph.run_until(1.0)
    raw = graph.add_node(lambda rt: RawListener(rt, LATCHED_CMD), "raw")
    graph.run_until(2.0)
    [(_, data)] = raw.got
    assert m.read_pump_command(m.deserialize(data, m.PUMP_COMMAND)).mode == "reset"


# -- the client gate ----------------------------------------------------------------------------
class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def target_bytes():
    return m.serialize(m.point_stamped(0.0, "muaori_base", (1.0, 2.0, 40.0)))


def test_the_gate_takes_one_target_per_interval_and_refuses_the_rest():
    clock = Clock()
    gate = ClientGate(GateSettings(control_interval_s=0.5), clock=clock)
    assert gate.advertise(1, 7, "/muaori/target", "cdr", m.POINT_STAMPED) is None
    assert gate.message(1, 7, target_bytes()) is None
    clock.t = 0.2
    assert "too soon" in gate.message(1, 7, target_bytes())
    clock.t = 0.6
    assert gate.message(1, 7, target_bytes()) is None
    taken = gate.take()
    assert [r.kind for r in taken] == ["target", "target"] and gate.take() == []
    assert m.point_mm(taken[0].message.point).tolist() == pytest.approx([1.0, 2.0, 40.0])


def test_the_gate_refuses_what_is_not_a_target_and_remembers_refused_channels():
    gate = ClientGate(clock=Clock())
    assert "carries" in gate.advertise(1, 1, "/muaori/target", "cdr", "std_msgs/msg/String")
    assert "publish only" in gate.advertise(1, 2, "/muaori/pump/command", "cdr", m.PUMP_COMMAND)
    assert "refused" in gate.message(1, 1, target_bytes())
    assert "no accepted channel" in gate.message(2, 1, target_bytes())       # another client's id
    gate.advertise(1, 3, "/muaori/target", "cdr", m.POINT_STAMPED)
    assert "limit" in gate.message(1, 3, b"\x00\x01\x00\x00" + bytes(MAX_PAYLOAD_BYTES))
    assert "not a valid" in gate.message(1, 3, target_bytes()[:-9])
    gate.unadvertise(1, 3)
    assert "no accepted channel" in gate.message(1, 3, target_bytes())
    assert gate.take() == [] and gate.refusals == 7


def test_stops_jump_the_queue_and_a_closed_gate_answers_every_waiting_request():
    gate = ClientGate(GateSettings(control_interval_s=0.0, stop_confirm_s=30.0), clock=Clock())
    gate.advertise(1, 1, "/muaori/target_state", "cdr", schemas.STRING)
    gate.message(1, 1, m.serialize(m.make(schemas.STRING, data="01"), schemas.STRING))
    answers = []
    stopper = threading.Thread(target=lambda: answers.append(gate.stop_pump()))
    stopper.start()
    while True:
        taken = gate.take()
        if any(r.kind == "stop" for r in taken):
            break
        for request in taken:       # the state goal came first in time; put it back in line
            gate._queue.append(request)
    assert [r.kind for r in taken] == ["stop", "target_state"]
    taken[0].reply.set_result("pump halt sent")
    stopper.join()
    assert answers == [(True, "pump halt sent")]
    gate.close("the run has ended")
    assert gate.stop_pump() == (False, "not sent: the run has ended")
    with pytest.raises(Refused, match="run has ended"):
        gate.call_plan(m.serialize(m.plan_request(target_state="01")))


def test_a_plan_call_the_graph_never_answers_fails_instead_of_hanging():
    gate = ClientGate(GateSettings(plan_timeout_s=0.01), clock=Clock())
    with pytest.raises(Refused, match="no answer"):
        gate.call_plan(m.serialize(m.plan_request(target_state="01")))


# -- the pump's halt ----------------------------------------------------------------------------
def test_a_halt_stops_the_pump_and_latches_until_a_reset():
    guard = PumpGuard(SafetyLimits())
    guard.on_pressure(0.0, "valid", 1.0)
    decision = guard.command(0.0, "halt", 0.0)
    assert decision.flow_ml_min == 0.0 and "halt" in decision.trip
    guard.trip(decision.trip)
    assert guard.command(0.1, "flow", 5.0).refused
    guard.command(0.2, "reset", 0.0)
    assert guard.command(0.2, "flow", 5.0).flow_ml_min == 5.0
    assert m.read_pump_command(m.pump_command(0.0, "halt")).mode == "halt"


# -- the CLI ------------------------------------------------------------------------------------
def test_speed_without_live_is_refused():
    result = muaori("run", "demo", "--speed", "5")
    assert result.returncode == 2 and "--live" in result.stderr


def test_a_bad_live_address_is_refused_before_anything_runs(tmp_path):
    result = muaori("run", "demo", "--live", "localhost:70000", "--out", tmp_path / "out")
    assert result.returncode == 2 and "0..65535" in result.stderr
    assert not (tmp_path / "out").exists()


def test_a_port_already_taken_is_reported_in_one_line(tmp_path):
    pytest.importorskip("foxglove")
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        result = muaori("run", "demo", "--live", f"127.0.0.1:{port}", "--duration", "5",
                        "--out", tmp_path / "out")
        assert result.returncode == 2
        assert f"cannot listen on 127.0.0.1:{port}" in result.stderr and "Traceback" not in result.stderr
        assert not (tmp_path / "out").exists()     # no empty bag left to block the same --out
        kept = tmp_path / "kept"
        kept.mkdir()
        (kept / "notes.txt").write_text("the user's")
        result = muaori("run", "demo", "--live", f"127.0.0.1:{port}", "--duration", "5", "--out", kept)
        assert result.returncode == 2
        assert sorted(p.name for p in kept.iterdir()) == ["notes.txt"]   # their folder and file stay


def test_without_foxglove_sdk_live_mode_says_how_to_install_it(monkeypatch):
    from muaori_ros.live.server import import_sdk
    monkeypatch.setitem(__import__("sys").modules, "foxglove", None)   # as if not installed
    with pytest.raises(ParameterError, match=r"pip install -e '\.\[live\]'"):
        import_sdk()


def test_a_run_without_live_never_imports_foxglove(tmp_path):
    import subprocess
    import sys
    code = ("import sys; from muaori_ros import cli; "
            f"status = cli.main(['run', 'demo', '--duration', '1', '--out', {str(tmp_path)!r}]); "
            "print(status, 'foxglove' in sys.modules)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.stdout.split()[-2:] == ["0", "False"], result.stderr

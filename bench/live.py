"""Live mode against the control loop: does serving a viewer slow the sequencer?

The demo scene runs paced to the wall (as `muaori run demo --live` runs it) in five ways,
each for the same simulated span: the baseline (paced clock, no live node), the live node
with no client, the live node with a client subscribed to every topic (through the front
door that takes both protocol names, as every viewer connects; and once straight at the
SDK's own loopback port, which shows what the door costs), and the same with a
hostile client beside it (bad JSON, a wrong schema, a channel not for clients, an unknown
channel, oversized and cut payloads, connections opened and dropped, handshakes without the
protocol's name, and a subscriber to everything that never reads, for the whole run). The
clients run in processes of their own, as a viewer does. For every sequencer tick the
benchmark records how late it ran against its due wall time (and counts the ticks later than
a whole period) and how long its callback took (the sequencer class's tick is wrapped for
the measurement); for the whole run the CPU time of the graph's own thread (the control
loop: every node's callbacks, the live node's included) and of the whole process (the
server's threads too). Each live run's bag is compared with the baseline's. A second part
measures, at 1x, how long a client that connects as the server starts waits for its first
message on /muaori/pressure, /muaori/state and /muaori/markers.

The machine is shared (other jobs run beside it), so the ways take turns, round after
round, and each row pools its rounds (`round_p99_ms`: the median round's p99, which a burst
of other work in one round does not move); the load average is printed with the table.

    python3 bench/live.py [--speed 5] [--sim-seconds 60] [--rounds 3]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from bench.common import print_table, write_results  # noqa: E402
from muaori_ros.io import messages, topics  # noqa: E402
from muaori_ros.io.bag import BagRecorder, read_bag  # noqa: E402
from muaori_ros.live import schemas  # noqa: E402
from muaori_ros.nodes.sequencer import SequencerNode  # noqa: E402
from muaori_ros.runner import LiveOptions, build_graph  # noqa: E402
from muaori_ros.runtime.paced_clock import PacedSimClock  # noqa: E402
from muaori_ros.scene import load_scene  # noqa: E402
from tests.live_client import ProtocolClient, raw_handshake, stalled_subscriber  # noqa: E402

CONFIGS = ("baseline", "live, no client", "live, watching client", "live, watching client at the SDK's port",
           "live, watching + hostile client")
PERIOD_MS = 50.0                      # the sequencer's default period_s, which the demo keeps
SDK_SUBPROTOCOL = "foxglove.sdk.v1"   # what the SDK's own port takes (no front door there)
TICKS: list[tuple[int, int]] = []      # (lateness ns, duration ns) of each sequencer tick
_original_tick = SequencerNode._on_tick


def _timed_tick(self):
    start = time.monotonic_ns()
    due = self.rt._graph.clock.wall_due_ns(self.rt._graph.now_ns)
    _original_tick(self)
    TICKS.append((start - due, time.monotonic_ns() - start))


def hostile(client: ProtocolClient, url: str, until: float) -> int:
    """Bad traffic until the monotonic time `until` (loopback only); returns frames sent.
    A second connection subscribes to every channel and never reads."""
    stalled = stalled_subscriber(url, [c["id"] for c in client.channels.values()])
    client.advertise(1, topics.TARGET.name, schemas.STRING)
    client.advertise(2, "/muaori/target_state", schemas.STRING)
    client.advertise(3, topics.PUMP_COMMAND.name, topics.PUMP_COMMAND.type)
    halt = messages.serialize(messages.pump_command(0.0, "halt"))
    bad = [("data", (3, halt)), ("json", "not json {"), ("json", '{"op": "advertise", "channels": "x"}'),
           ("data", (1, b"\x00\x01\x00\x00abcd")), ("data", (2, b"\x00\x01\x00\x00" + bytes(100_000))),
           ("data", (2, b"\x00\x01")), ("data", (99, b"x"))]
    sent = 0
    while time.monotonic() < until and not client.closed:
        for kind, item in bad:
            if kind == "json":
                client.send_raw(item)
            else:
                client.publish(*item)
            sent += 1
        ProtocolClient(url).close()                                  # come and go
        raw_handshake(url, ["Sec-WebSocket-Protocol: chat"])[1].close()   # refused at the door
        sent += 2
        time.sleep(0.01)
    stalled.close()
    return sent


def client_main(url: str, mode: str, seconds: float) -> int:
    """A viewer in a process of its own: `watch` subscribes to everything (`watch-sdk`: at the
    SDK's own port, under its subprotocol name), `hostile` attacks."""
    import json
    client = ProtocolClient(url, subprotocols=(SDK_SUBPROTOCOL,)) if mode == "watch-sdk" else ProtocolClient(url)
    sent = 0
    client.wait(lambda: client.channels and client.services)
    print("ready", flush=True)
    sys.stdin.readline()            # the run starts
    if mode.startswith("watch"):
        client.subscribe(*(t.name for t in topics.TOPICS), "/clock")
        client.wait(lambda: False, timeout=seconds)
    else:
        sent = hostile(client, url, time.monotonic() + seconds)
    received = len(client.messages)
    client.close()
    print(json.dumps({"received": received, "sent": sent}))
    return 0


def start_client(url: str, mode: str, seconds: float):
    """A client process, connected and waiting for `go` (its start-up is not the loop's cost)."""
    import subprocess
    process = subprocess.Popen([sys.executable, __file__, "--client", url, "--mode", mode,
                                "--seconds", str(seconds)], stdin=subprocess.PIPE,
                               stdout=subprocess.PIPE, text=True)
    assert process.stdout.readline().strip() == "ready", f"client {mode} did not connect"
    return process


def go(process) -> None:
    process.stdin.write("go\n")
    process.stdin.flush()


def run(config: str, speed: float, sim_seconds: float, out: Path) -> dict:
    scene = load_scene("demo")
    live = LiveOptions("127.0.0.1", 0, speed) if config != "baseline" else None
    recorder = BagRecorder(out / "bag")
    graph = build_graph(scene, recorder, None, live)
    if live is None:
        graph.clock = PacedSimClock(speed)     # the same pacing, without the live node
    processes = []
    if "client" in config and "no client" not in config:
        url = f"ws://{graph.nodes['live'][0].address}"
        seconds = sim_seconds / speed
        if "SDK's port" in config:   # the front door's cost: the same client, past it
            sdk_url = f"ws://127.0.0.1:{graph.nodes['live'][0].server.backend_port}"
            processes.append(start_client(sdk_url, "watch-sdk", seconds + 2))
        else:
            processes.append(start_client(url, "watch", seconds + 2))
        if "hostile" in config:
            processes.append(start_client(url, "hostile", seconds))
        for process in processes:
            go(process)
    cpu0, thread0, wall0 = time.process_time(), time.thread_time(), time.monotonic()
    graph.run_until(sim_seconds)     # on this thread: thread_time is the control loop's CPU
    cpu, loop_cpu = time.process_time() - cpu0, time.thread_time() - thread0
    wall = time.monotonic() - wall0
    counts = [json.loads(p.communicate(timeout=120)[0].strip().splitlines()[-1]) for p in processes]
    graph.shutdown()
    recorder.close()
    return {"cpu_s": cpu, "loop_cpu_s": loop_cpu, "wall_s": wall, "received": sum(c.get("received", 0) for c in counts),
            "hostile_sent": sum(c.get("sent", 0) for c in counts),
            "bag": [(m.topic, m.t_ns, m.data) for m in read_bag(out / "bag")]}


def pooled(config: str, runs: list[dict], ticks: list[tuple[int, int]], baseline_bag) -> dict:
    late = np.array([t[0] for t in ticks]) / 1e6
    took = np.array([t[1] for t in ticks]) / 1e3
    return {"config": config, "runs": len(runs), "ticks": len(ticks),
            "late_p50_ms": float(np.median(late)), "late_p99_ms": float(np.percentile(late, 99)),
            # a burst of the machine's other work spoils one round's tail, not the median round's
            "round_p99_ms": float(np.median([r["late_p99_ms"] for r in runs])),
            "late_max_ms": float(late.max()), "late_over_period": int((late > PERIOD_MS).sum()),
            "tick_p50_us": float(np.median(took)),
            "tick_p99_us": float(np.percentile(took, 99)),
            "cpu_s": float(np.mean([r["cpu_s"] for r in runs])),
            "loop_cpu_s": float(np.mean([r["loop_cpu_s"] for r in runs])),
            "wall_s": float(np.mean([r["wall_s"] for r in runs])),
            "received": int(np.mean([r["received"] for r in runs])),
            "hostile_sent": int(np.mean([r["hostile_sent"] for r in runs])),
            "bag_same": all(r["bag"] == baseline_bag for r in runs)}


def first_messages(timeout_s: float = 30.0) -> dict:
    """Wall seconds from the server listening to a fresh client's first message per topic (1x)."""
    scene = load_scene("demo")
    with tempfile.TemporaryDirectory() as folder:
        recorder = BagRecorder(Path(folder) / "bag")
        graph = build_graph(scene, recorder, None, LiveOptions("127.0.0.1", 0, 1.0))
        started = time.monotonic()
        wanted = (topics.PRESSURE.name, topics.STATE.name, topics.MARKERS.name)
        result: dict = {}

        def watch():
            client = ProtocolClient(f"ws://{graph.nodes['live'][0].address}")
            client.subscribe(*wanted)
            for name in wanted:
                client.wait(lambda: bool(client.received(name)), timeout_s)
                result[name] = time.monotonic() - started if client.received(name) else None
            client.close()
        watcher = threading.Thread(target=watch)
        watcher.start()
        while watcher.is_alive() and graph.now_s() < timeout_s:
            graph.run_until(graph.now_s() + 0.1)
        watcher.join()
        graph.shutdown()
        recorder.close()
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speed", type=float, default=5.0, help="simulated seconds per wall second")
    parser.add_argument("--sim-seconds", type=float, default=60.0, help="simulated span of each run")
    parser.add_argument("--rounds", type=int, default=3, help="runs of each way, taking turns")
    parser.add_argument("--client", metavar="URL", help=argparse.SUPPRESS)   # a client process
    parser.add_argument("--mode", default="watch", help=argparse.SUPPRESS)
    parser.add_argument("--seconds", type=float, default=10.0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.client:
        return client_main(args.client, args.mode, args.seconds)
    SequencerNode._on_tick = _timed_tick
    load = os.getloadavg()
    runs: dict[str, list[dict]] = {c: [] for c in CONFIGS}
    ticks: dict[str, list] = {c: [] for c in CONFIGS}
    with tempfile.TemporaryDirectory() as folder:
        for round_ in range(args.rounds):
            for i, config in enumerate(CONFIGS):
                print(f"live: round {round_ + 1}: {config} ...", file=sys.stderr, flush=True)
                out = Path(folder) / f"{round_}-{i}"
                out.mkdir()
                TICKS.clear()
                runs[config].append(run(config, args.speed, args.sim_seconds, out))
                runs[config][-1]["late_p99_ms"] = float(np.percentile([t[0] for t in TICKS], 99)) / 1e6
                ticks[config] += TICKS
    baseline_bag = runs[CONFIGS[0]][0]["bag"]
    rows = [pooled(c, runs[c], ticks[c], baseline_bag) for c in CONFIGS]
    print(f"demo scene, {args.sim_seconds:g} s simulated at {args.speed:g}x the wall, {args.rounds} "
          f"round(s); sequencer period {PERIOD_MS / 1000:g} s; {os.cpu_count()} cores; load average at start "
          f"{load[0]:.1f}")
    print_table(rows, [("config", ""), ("runs", "d"), ("ticks", "d"), ("late_p50_ms", ".2f"), ("late_p99_ms", ".2f"), ("round_p99_ms", ".2f"),
                       ("late_max_ms", ".1f"), ("late_over_period", "d"), ("tick_p50_us", ".0f"), ("tick_p99_us", ".0f"),
                       ("loop_cpu_s", ".2f"), ("cpu_s", ".2f"), ("wall_s", ".1f"), ("received", "d"), ("hostile_sent", "d"),
                       ("bag_same", "")])
    first = first_messages()
    print("\nfirst message after the server starts listening (1x, wall seconds)")
    print_table([{"topic": k, "seconds": v if v is not None else float("nan")} for k, v in first.items()],
                [("topic", ""), ("seconds", ".2f")])
    path = write_results("live", rows, {"speed": args.speed, "sim_seconds": args.sim_seconds,
                                        "rounds": args.rounds, "load_average": load,
                                        "first_message_s": first})
    print(f"\nwritten {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

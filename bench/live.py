"""Live mode against the control loop: does serving a viewer slow the sequencer?

The demo scene runs paced to the wall (as `muaori run demo --live` runs it) in four ways,
each for the same simulated span: the baseline (paced clock, no live node), the live node
with no client, the live node with a client subscribed to every topic, and the same with a
hostile client beside it (bad JSON, refused channels, oversized and cut payloads, targets
too soon, connections opened and dropped, for the whole run). For every sequencer tick the
benchmark records how late it ran against its due wall time and how long its callback took
(the sequencer class's tick is wrapped for the measurement); for the whole run the CPU
time of the process. Each live run's bag is compared with the baseline's. A second part
measures, at 1x, how long a client that connects as the server starts waits for its first
message on /muaori/pressure, /muaori/state and /muaori/markers.

The machine is shared (other jobs run beside it), so the four ways take turns, round after
round, and each row pools its rounds; the load average is printed with the table.

    python3 bench/live.py [--speed 5] [--sim-seconds 60] [--rounds 3]
"""
from __future__ import annotations

import argparse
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
from tests.live_client import ProtocolClient  # noqa: E402

CONFIGS = ("baseline", "live, no client", "live, watching client", "live, watching + hostile client")
TICKS: list[tuple[int, int]] = []      # (lateness ns, duration ns) of each sequencer tick
_original_tick = SequencerNode._on_tick


def _timed_tick(self):
    start = time.monotonic_ns()
    due = self.rt._graph.clock.wall_due_ns(self.rt._graph.now_ns)
    _original_tick(self)
    TICKS.append((start - due, time.monotonic_ns() - start))


def hostile(url: str, stop: threading.Event, sent: list[int]) -> None:
    """Bad traffic for as long as the run lasts (bounded by the run; loopback only)."""
    client = ProtocolClient(url)
    client.advertise(1, topics.TARGET.name, schemas.STRING)
    client.advertise(2, "/muaori/target_state", schemas.STRING)
    bad = [("json", "not json {"), ("json", '{"op": "advertise", "channels": "x"}'),
           ("data", (1, b"\x00\x01\x00\x00abcd")), ("data", (2, b"\x00\x01\x00\x00" + bytes(100_000))),
           ("data", (2, b"\x00\x01")), ("data", (99, b"x"))]
    while not stop.is_set():
        for kind, item in bad:
            if kind == "json":
                client.send_raw(item)
            else:
                client.publish(*item)
            sent[0] += 1
        ProtocolClient(url).close()
        sent[0] += 1
        stop.wait(0.01)
    client.close()


def run(config: str, speed: float, sim_seconds: float, out: Path) -> dict:
    scene = load_scene("demo")
    live = LiveOptions("127.0.0.1", 0, speed) if config != "baseline" else None
    recorder = BagRecorder(out / "bag")
    graph = build_graph(scene, recorder, None, live)
    if live is None:
        graph.clock = PacedSimClock(speed)     # the same pacing, without the live node
    clients, stop, sent, threads = [], threading.Event(), [0], []
    if "client" in config and "no client" not in config:
        url = f"ws://{graph.nodes['live'][0].address}"
        watcher = ProtocolClient(url)
        watcher.subscribe(*(t.name for t in topics.TOPICS), "/clock")
        clients.append(watcher)
        if "hostile" in config:
            threads.append(threading.Thread(target=hostile, args=(url, stop, sent), daemon=True))
            threads[-1].start()
    cpu0, wall0 = time.process_time(), time.monotonic()
    graph.run_until(sim_seconds)
    cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
    stop.set()
    for thread in threads:
        thread.join(timeout=30)
    graph.shutdown()
    recorder.close()
    received = sum(len(c.messages) for c in clients)
    for client in clients:
        client.close()
    return {"cpu_s": cpu, "wall_s": wall, "received": received, "hostile_sent": sent[0],
            "bag": [(m.topic, m.t_ns, m.data) for m in read_bag(out / "bag")]}


def pooled(config: str, runs: list[dict], ticks: list[tuple[int, int]], baseline_bag) -> dict:
    late = np.array([t[0] for t in ticks]) / 1e6
    took = np.array([t[1] for t in ticks]) / 1e3
    return {"config": config, "runs": len(runs), "ticks": len(ticks),
            "late_p50_ms": float(np.median(late)), "late_p99_ms": float(np.percentile(late, 99)),
            "late_max_ms": float(late.max()), "tick_p50_us": float(np.median(took)),
            "tick_p99_us": float(np.percentile(took, 99)),
            "cpu_s": float(np.mean([r["cpu_s"] for r in runs])),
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
    args = parser.parse_args(argv)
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
                ticks[config] += TICKS
    baseline_bag = runs[CONFIGS[0]][0]["bag"]
    rows = [pooled(c, runs[c], ticks[c], baseline_bag) for c in CONFIGS]
    print(f"demo scene, {args.sim_seconds:g} s simulated at {args.speed:g}x the wall, {args.rounds} "
          f"round(s); sequencer period 0.05 s; {os.cpu_count()} cores; load average at start "
          f"{load[0]:.1f}")
    print_table(rows, [("config", ""), ("runs", "d"), ("ticks", "d"), ("late_p50_ms", ".2f"), ("late_p99_ms", ".2f"),
                       ("late_max_ms", ".1f"), ("tick_p50_us", ".0f"), ("tick_p99_us", ".0f"),
                       ("cpu_s", ".2f"), ("wall_s", ".1f"), ("received", "d"), ("hostile_sent", "d"),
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

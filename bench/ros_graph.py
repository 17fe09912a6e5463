"""The closed loop over DDS against the same scene in one process.

Runs a scene's tour (default: demo) twice: with `muaori run` (the local runtime, as fast as
the machine allows) as the baseline, and as a real ROS 2 graph -- sim, estimator, planner and
sequencer each in its own process, on the sim's /clock at `--time-scale` times the wall. For
the graph it reports the time to each target (wall and simulated), the pressure-to-command
latency (from the receipt of the newest pressure sample a command could have used to the
receipt of the command, both at an observer node, p50 and p99) and the CPU time of every node
process. Prints a table and writes bench/results/ros_graph.json.

Needs rclpy and muaori_msgs (`pip install -e '.[ros]'`, then `muaori ros setup`).

    python bench/ros_graph.py [--scene demo] [--time-scale 10]
"""
from __future__ import annotations

import argparse
import bisect
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from muaori_ros.io import messages as m, topics  # noqa: E402


def baseline(scene: str) -> dict:
    with tempfile.TemporaryDirectory() as folder:
        done = subprocess.run([sys.executable, "-m", "muaori_ros.cli", "run", scene, "--out",
                               str(Path(folder) / "run"), "--json"], capture_output=True, text=True)
    report = json.loads(done.stdout)
    return {"wall_s": report["wall_seconds"], "sim_s": report["sim_seconds"],
            "legs": [(t.get("reached_state"), t.get("seconds")) for t in report.get("targets", [])]}


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def percentile(values, q):
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))] if ordered else float("nan")


def graph_run(scene: str, time_scale: float, legs: int, timeout_s: float) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from muaori_ros.ros_graph import RosGraph
    from muaori_ros.runtime.ros import RosRuntime
    from muaori_ros.ros_setup import build_interfaces
    build_interfaces()
    os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 80))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    folder = Path(tempfile.mkdtemp(prefix="ros_graph_bench_"))
    graph = RosGraph(scene, folder, time_scale=time_scale,
                     only=("sim", "estimator", "planner", "sequencer")).start()
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node("muaori_bench_observer", context=context,
                parameter_overrides=[Parameter("use_sim_time", value=True)])
    rt = RosRuntime(node)
    pressures: list[tuple[float, float]] = []     # (stamp, receipt)
    commands: list[tuple[float, float]] = []
    finished: dict[str, tuple[float, float]] = {}  # plan_ns -> (wall, sim) when done
    started = time.monotonic()
    first_state = []

    def on_status(message):
        status = m.read_diagnostic_status(message)
        if status.values.get("phase") in ("done", "safe") and status.values["plan_ns"] not in finished:
            finished[status.values["plan_ns"]] = (time.monotonic(), rt.now_s(), status.values["phase"])

    rt.subscription(topics.PRESSURE, lambda message: pressures.append(
        (m.read_gauge_pressure(message).t_s, time.monotonic())))
    rt.subscription(topics.PUMP_COMMAND, lambda message: commands.append(
        (m.read_pump_command(message).t_s, time.monotonic())))
    rt.subscription(topics.SEQUENCER_STATUS, on_status)
    rt.subscription(topics.STATE, lambda message: first_state or first_state.append(
        (time.monotonic(), rt.now_s())))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        while len(finished) < legs and time.monotonic() - started < timeout_s:
            executor.spin_once(timeout_sec=0.05)
        cpu = {n.name: cpu_seconds(n.process.pid) for n in graph.nodes if n.process.poll() is None}
        wall = time.monotonic() - started
        sim = rt.now_s()
    finally:
        graph.stop()
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
    stamps = [p[0] for p in pressures]
    latencies = []
    for stamp, received in commands:
        i = bisect.bisect_right(stamps, stamp) - 1
        if i >= 0:
            latencies.append(received - pressures[i][1])
    start_wall, start_sim = first_state[0] if first_state else (started, 0.0)
    ends = sorted(finished.values())
    legs, (last_wall, last_sim) = [], (start_wall, start_sim)
    for w, s, phase in ends:      # each leg from the end of the one before (as muaori run counts)
        legs.append({"phase": phase, "wall_s": w - last_wall, "sim_s": s - last_sim})
        last_wall, last_sim = w, s
    return {"time_scale": time_scale, "wall_s": wall, "sim_s": sim, "startup_s": start_wall - started,
            "legs": legs,
            "latency_ms_p50": 1e3 * percentile(latencies, 0.5), "latency_ms_p99": 1e3 * percentile(latencies, 0.99),
            "commands": len(commands), "cpu_s": cpu,
            "cpu_s_per_sim_s": {k: v / max(sim, 1e-9) for k, v in cpu.items()}}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="demo")
    parser.add_argument("--time-scale", type=float, default=10.0)
    parser.add_argument("--timeout", type=float, default=600.0, help="give the graph this long (wall s)")
    args = parser.parse_args()
    base = baseline(args.scene)
    ros = graph_run(args.scene, args.time_scale, len(base["legs"]) or 1, args.timeout)
    rows = [("muaori run (one process)", f"{base['wall_s']:.1f}", f"{base['sim_s']:.0f}",
             f"{base['sim_s'] / base['wall_s']:.0f}", "-", "-")]
    rows.append((f"ROS graph over DDS at {args.time_scale:g}x", f"{ros['wall_s']:.1f}", f"{ros['sim_s']:.0f}",
                 f"{ros['sim_s'] / ros['wall_s']:.1f}", f"{ros['latency_ms_p50']:.2f}", f"{ros['latency_ms_p99']:.2f}"))
    headers = ("run", "wall_s", "sim_s", "sim/wall", "p50_ms", "p99_ms")
    widths = [max(len(str(r[i])) for r in rows + [headers]) for i in range(len(headers))]
    for row in [headers, tuple("-" * w for w in widths)] + rows:
        print("  ".join(str(c).rjust(w) for c, w in zip(row, widths)))
    print()
    for i, leg in enumerate(ros["legs"]):
        local = base["legs"][i][1] if i < len(base["legs"]) else None
        print(f"leg {i + 1}: {leg['phase']}, {leg['wall_s']:.1f} s wall, {leg['sim_s']:.1f} s simulated "
              f"(muaori run: {local} s simulated)")
    print("CPU s per node:", ", ".join(f"{k} {v:.1f} ({ros['cpu_s_per_sim_s'][k] * 100:.1f} ms per sim s)"
                                        for k, v in ros["cpu_s"].items()))
    out = ROOT / "bench" / "results" / "ros_graph.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"scene": args.scene, "baseline": base, "ros": ros}, indent=2) + "\n")
    print(f"results: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

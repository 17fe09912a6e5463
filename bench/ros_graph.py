"""The closed loop over DDS against the same scene in one process; and the graph as a lab runs it.

Part 1 (default): runs a scene's tour (default: demo) twice: with `muaori run` (the local
runtime, as fast as the machine allows) as the baseline, and as a real ROS 2 graph -- sim,
estimator, planner and sequencer each in its own process, on the sim's /clock at
`--time-scale` times the wall. For the graph it reports the time to each target (wall and
simulated), the pressure-to-command latency (from the receipt of the newest pressure sample a
command could have used to the receipt of the command, both at an observer node, p50 and p99)
and the CPU time of every node process.

Part 2 (`--idle`): the demo's nodes as `ros2 launch muaori_ros sim.launch.py tour:=false` starts
them (sim, estimator, planner, sequencer, markers, each its own process, on the wall clock):
seconds from the start to each node's first log line and its `ready` line, and to the first
/muaori/state at an observer; then one short path (a point 3 kPa up from rest); then, with
nothing to do, each node's CPU (% of one core) over `--idle-seconds` and its memory (RSS, and
PSS, which shares the common libraries out). `--against REF` measures REF's code
(`git archive`, e.g. main) the same way in the same run, first, as the baseline.

Prints tables and writes bench/results/ros_graph.json (part 1) or ros_graph_idle.json.
Needs rclpy and muaori_msgs (`pip install -e '.[ros]'`, then `muaori ros setup`).

    python bench/ros_graph.py [--scene demo] [--time-scale 10]
    python bench/ros_graph.py --idle [--against main] [--idle-seconds 20]
"""
from __future__ import annotations

import argparse
import bisect
import json
import os
import re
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


IDLE_NODES = ("sim", "estimator", "planner", "sequencer", "markers")
LOG_LINE = re.compile(r"\[(?:INFO|WARN|ERROR|DEBUG)\] \[(\d+\.\d+)\] \[([a-z_]+)\]: (.*)")


def memory_kib(pid: int) -> tuple[int, int]:
    """(RSS, PSS) of a process in KiB."""
    rss = int(re.search(r"VmRSS:\s+(\d+)", Path(f"/proc/{pid}/status").read_text()).group(1))
    try:
        pss = int(re.search(r"^Pss:\s+(\d+)", Path(f"/proc/{pid}/smaps_rollup").read_text(), re.M).group(1))
    except (OSError, AttributeError):
        pss = -1
    return rss, pss


def log_times(text: str) -> tuple[float | None, float | None]:
    """(epoch of the first log line, epoch of the `ready` line) in a node's log."""
    first = ready = None
    for match in LOG_LINE.finditer(text):
        stamp = float(match.group(1))
        first = stamp if first is None else first
        if ready is None and match.group(3).startswith("ready"):
            ready = stamp
    return first, ready


def idle_run(tree: Path | None, idle_s: float, settle_s: float, timeout_s: float = 180.0) -> dict:
    """Start-up, one short path, then idle CPU and memory of the demo's graph on the wall clock,
    with the node code of `tree` (None: this checkout)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from muaori_ros.model.actuator import load_actuator
    from muaori_ros.ros_graph import RosGraph
    from muaori_ros.runtime.ros import RosRuntime
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = str(tree)
    folder = Path(tempfile.mkdtemp(prefix="ros_graph_idle_"))
    context = rclpy.Context()
    rclpy.init(context=context)
    node = Node("muaori_bench_idle_observer", context=context)
    rt = RosRuntime(node)
    seen: dict[str, list] = {"state": [], "status": []}
    rt.subscription(topics.STATE, lambda message: seen["state"].append(time.monotonic()))
    rt.subscription(topics.SEQUENCER_STATUS, lambda message: seen["status"].append(
        m.read_diagnostic_status(message)))
    target = rt.publisher(topics.TARGET)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)

    def spin_until(condition, limit_s):
        end = time.monotonic() + limit_s
        while not condition() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        return condition()

    epoch0, start = time.time(), time.monotonic()
    graph = RosGraph("demo", folder, env=env, cwd=tree, only=IDLE_NODES,
                     overrides={"planner": {"targets_mm": "", "target_states": ""}}).start()
    result: dict = {"tree": "this checkout" if tree is None else str(tree)}
    try:
        spin_until(lambda: seen["state"], timeout_s)
        result["first_state_s"] = seen["state"][0] - start if seen["state"] else None
        spin_until(lambda: all(log_times(n.log())[0] for n in graph.nodes), 30)
        spin_until(lambda: False, 3.0)   # the rest of the start-up lines
        result["first_line_s"], result["ready_s"] = {}, {}
        for n in graph.nodes:
            first, ready = log_times(n.log())
            result["first_line_s"][n.name] = None if first is None else first - epoch0
            result["ready_s"][n.name] = None if ready is None else ready - epoch0
        # one short path, so that the idle that follows is the idle after a goal
        tip = load_actuator("paper_2unit").pose(0, 3.0).tip_mm
        statuses = len(seen["status"])
        target.publish(m.point_stamped(0.0, "muaori_base", tuple(tip)))
        result["path"] = "done" if spin_until(lambda: any(
            s.values.get("phase") in ("done", "safe") for s in seen["status"][statuses:]), 120) else "not ended"
        spin_until(lambda: False, settle_s)
        before = {n.name: cpu_seconds(n.process.pid) for n in graph.nodes}
        t0 = time.monotonic()
        spin_until(lambda: False, idle_s)
        spent = time.monotonic() - t0
        result["idle_cpu_percent"] = {n.name: 100.0 * (cpu_seconds(n.process.pid) - before[n.name]) / spent
                                      for n in graph.nodes}
        result["memory_kib"] = {n.name: memory_kib(n.process.pid) for n in graph.nodes}
        result["running"] = graph.running()
    finally:
        graph.stop()
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()
    return result


def idle_main(args) -> int:
    from muaori_ros.ros_setup import build_interfaces
    build_interfaces()
    os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 80))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    runs = []
    with tempfile.TemporaryDirectory() as folder:
        if args.against:
            base = Path(folder) / "base"
            base.mkdir()
            archive = subprocess.run(["git", "archive", args.against], cwd=ROOT, capture_output=True, check=True)
            subprocess.run(["tar", "-x", "-C", str(base)], input=archive.stdout, check=True)
            print(f"measuring {args.against} ...", file=sys.stderr, flush=True)
            runs.append((args.against, idle_run(base, args.idle_seconds, args.settle_seconds)))
        print("measuring this checkout ...", file=sys.stderr, flush=True)
        runs.append(("this", idle_run(None, args.idle_seconds, args.settle_seconds)))

    def cell(value, form="{:.1f}"):
        return "-" if value is None else form.format(value)
    headers = ["node"] + [f"{label}: {what}" for label, _ in runs
                          for what in ("first line s", "ready s", "idle % core", "RSS MiB", "PSS MiB")]
    rows = []
    for name in IDLE_NODES:
        row = [name]
        for _, run in runs:
            rss, pss = run["memory_kib"].get(name, (None, None))
            row += [cell(run["first_line_s"].get(name)), cell(run["ready_s"].get(name)),
                    cell(run["idle_cpu_percent"].get(name), "{:.2f}"), cell(rss and rss / 1024),
                    cell(pss and pss / 1024)]
        rows.append(row)
    total = ["whole graph"]
    for _, run in runs:
        total += [cell(max(v for v in run["first_line_s"].values() if v is not None)),
                  cell(max((v for v in run["ready_s"].values() if v is not None), default=None)),
                  cell(sum(run["idle_cpu_percent"].values()), "{:.2f}"),
                  cell(sum(r for r, _ in run["memory_kib"].values()) / 1024),
                  cell(sum(p for _, p in run["memory_kib"].values()) / 1024)]
    rows.append(total)
    widths = [max(len(str(r[i])) for r in rows + [headers]) for i in range(len(headers))]
    for row in [headers, ["-" * w for w in widths]] + rows:
        print("  ".join(str(c).rjust(w) for c, w in zip(row, widths)))
    for label, run in runs:
        print(f"{label}: first /muaori/state {cell(run['first_state_s'])} s after the start; "
              f"short path {run['path']}; idle over {args.idle_seconds:g} s after {args.settle_seconds:g} s")
    out = ROOT / "bench" / "results" / "ros_graph_idle.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({label: run for label, run in runs}, indent=2) + "\n")
    print(f"results: {out}")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="demo")
    parser.add_argument("--time-scale", type=float, default=10.0)
    parser.add_argument("--timeout", type=float, default=600.0, help="give the graph this long (wall s)")
    parser.add_argument("--idle", action="store_true", help="part 2: start-up, idle CPU and memory")
    parser.add_argument("--against", metavar="REF", help="with --idle: measure REF's code too (e.g. main)")
    parser.add_argument("--idle-seconds", type=float, default=20.0)
    parser.add_argument("--settle-seconds", type=float, default=5.0)
    args = parser.parse_args()
    if args.idle:
        return idle_main(args)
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

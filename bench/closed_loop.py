"""Closed loop against the open-loop plan, the whole stack's speed per scene, the CLI's start.

1. Time to target and target error for the scenes' targets, and planning latency per target
   for the discrete and the continuous configurations (below).
2. The whole stack as `muaori run` runs it (every node, the local graph, CDR, the bag) for
   every shipped sim scene: simulated seconds per wall second, and CPU time per sensor
   sample split by node (the local graph's accounting; "bus" is publishing: CDR, bag,
   fan-out). Simulated seconds per CPU second of the process too: on a machine other jobs
   keep busy, the wall ratio measures the machine, the CPU ratio the code. The scenes' outcomes are listed too, so a speed-up that changed them shows.
3. The CLI's start: `muaori --help` and `muaori states paper_2unit` against a bare
   `python3 -c "import numpy"`, best of several runs each, in the same run.
4. With `--against REF` (a git revision, e.g. main): every stack scene as `muaori run SCENE
   --json` in a subprocess, this tree and REF's (exported with `git archive`) taking turns,
   best of `--repeats`: simulated seconds per wall second -- the issue's measure -- and per CPU
   second for both, their ratio, whether the two runs' outcomes (stop reason, targets, snaps,
   faults) are the same, and which topics of the two bags differ (every message, byte for
   byte). The machine's load average is printed with it: other jobs on a shared machine slow
   the wall ratio, not the CPU one.

Each scene's design, targets, order, syringe and flow come from its file in config/scenes/
(the planner's parameters there); the loop is the sequencer against the simulator's Plant
with the real Estimator fed the sensor stream (run_on_plant, no ROS graph: the figures are
the controller's, not the runtime's). The baseline in the same run is the plan itself: its
predicted seconds and predicted error, which an open-loop pump program would trust.

    python3 bench/closed_loop.py [--scenes paper_2unit,paper_3unit] [--period 0.1]
                                 [--stack-scenes demo,sweep] [--skip-plan] [--cli-repeats 5]
                                 [--against main [--repeats 2]]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from bench.common import best_time, print_table, write_results  # noqa: E402
from muaori_ros.model.actuator import load_actuator  # noqa: E402
from muaori_ros.commands.plan import parse_point  # noqa: E402
from muaori_ros.control.closed_loop import run_on_plant  # noqa: E402
from muaori_ros.estimation.estimator import Estimator  # noqa: E402
from muaori_ros.estimation.detector import DetectorConfig  # noqa: E402
from muaori_ros.control.planner import Planner, PlannerSettings, PointGoal, StateGoal, Syringe  # noqa: E402
from muaori_ros.control.sequencer import SequencerSettings  # noqa: E402
from muaori_ros.scene import load_scene  # noqa: E402
from sim_driver.parameters import PlantParameters  # noqa: E402
from sim_driver.plant import Plant  # noqa: E402

SCENES = ("paper_2unit", "paper_3unit", "paper_12unit")
STACK_SCENES = ("demo", "paper_2unit", "paper_3unit", "paper_12unit", "sweep", "fault_dropout",
                "fault_leak", "fault_no_snap", "fault_stall")
ROOT = Path(__file__).resolve().parent.parent


def scene_setup(name: str):
    scene = load_scene(name)
    params = {node.kind.name: node.parameters for node in scene.nodes}
    planner_p, sim_p = params["planner"], params["sim"]
    actuator = load_actuator(scene.design, scene.library)
    goals = [PointGoal(parse_point(t)) for t in planner_p.get("targets_mm", "").split(";") if t.strip()]
    goals += [StateGoal(actuator.diagram.parse_state(s))
              for s in planner_p.get("target_states", "").split(",") if s.strip()]
    flow = float(planner_p.get("flow_ml_min", 10.0))
    plant_parameters = PlantParameters(syringe_capacity_ml=sim_p["syringe_capacity_ml"],
                                       syringe_fill_ml=sim_p["syringe_fill_ml"], mode=sim_p.get("mode", "auto"))
    return scene, actuator, goals, flow, planner_p, plant_parameters, params


def run_scene(name: str, period_s: float) -> tuple[list[dict], dict]:
    scene, actuator, goals, flow, planner_p, plant_parameters, params = scene_setup(name)
    # the estimator and the sequencer get the tube resistance the scene gives their nodes
    detector = DetectorConfig(tube_resistance_kpa_per_ml_min=float(
        params["estimator"].get("tube_resistance_kpa_per_ml_min", 0.0)))
    sequencer_settings = SequencerSettings(flow_ml_min=flow, tube_resistance_kpa_s_per_ml=float(
        params["sequencer"].get("tube_resistance_kpa_s_per_ml", 0.0)))
    planner = Planner(actuator, PlannerSettings(flow_ml_min=flow))
    plant = Plant(actuator, plant_parameters, seed=scene.seed)
    syringe = Syringe(plant_parameters.syringe_capacity_ml, plant.syringe_remaining_ml)
    plan = planner.plan(goals, 0, 0.0, syringe, order=planner_p.get("order", "given"),
                        cycles=int(planner_p.get("cycles", 1)))
    wall = time.perf_counter()
    result = run_on_plant(plan, actuator, plant, sequencer_settings,
                          period_s=period_s, believed_state=Estimator(actuator, detector))
    wall = time.perf_counter() - wall
    rows, previous_t = [], 0.0
    for outcome, leg in zip(result.legs, plan.legs):
        rows.append({"scene": name, "leg": outcome.leg + 1,
                     "state": actuator.diagram.label(leg.goal.state),
                     "predicted_s": leg.seconds, "closed_loop_s": outcome.t_s - previous_t,
                     "time_ratio": (outcome.t_s - previous_t) / leg.seconds if leg.seconds else math.nan,
                     "predicted_error_mm": leg.error_mm if leg.error_mm is not None else math.nan,
                     "error_mm": outcome.error_mm if outcome.error_mm is not None else math.nan,
                     # where the tip ended against where the model put it (named states too)
                     "tip_deviation_mm": (float(math.dist(outcome.tip_mm, leg.goal.tip_mm))
                                          if outcome.tip_mm is not None else math.nan)})
        previous_t = outcome.t_s
    fault = result.progress.fault
    summary = {"scene": name, "legs_planned": len(plan.legs), "legs_reached": len(result.legs),
               "snaps_expected": plan.snaps_expected, "snaps_confirmed": result.progress.snaps_confirmed,
               "sim_seconds": result.sim_seconds, "wall_seconds": wall,
               "fault": None if fault is None else f"{fault.kind}: {fault.message}"}
    return rows, summary


def planning_latency(name: str) -> list[dict]:
    _, actuator, goals, flow, _, plant_parameters, _ = scene_setup(name)
    syringe = Syringe(plant_parameters.syringe_capacity_ml, plant_parameters.initial_fill_ml)
    points = [g for g in goals if isinstance(g, PointGoal)] or [
        PointGoal(tuple(actuator.pose(s, 0.0).tip_mm + 1.0)) for s in actuator.diagram.states]
    rows = []
    for continuum in (False, True):
        planner = Planner(actuator, PlannerSettings(flow_ml_min=flow, continuum=continuum, max_error_mm=1e3))
        seconds = best_time(lambda: [planner.plan([g], 0, 0.0, syringe) for g in points], repeats=3)
        errors = [planner.plan([g], 0, 0.0, syringe).predicted_error_mm for g in points]
        rows.append({"scene": name, "configurations": "continuum" if continuum else "discrete",
                     "targets": len(points), "ms_per_target": 1e3 * seconds / len(points),
                     "mean_error_mm": float(np.mean(errors))})
    return rows


def stack_run(name: str) -> tuple[dict, list[dict]]:
    """One `muaori run` of a scene in-process, with the graph's per-node CPU accounting."""
    from muaori_ros.runner import run_scene as run_stack
    scene = load_scene(name)
    with tempfile.TemporaryDirectory() as folder:
        report = run_stack(scene, Path(folder) / "run", measure_nodes=True)
    samples = max(1, report["topics"].get("/muaori/pressure", 0))
    row = {"scene": name, "sim_seconds": report["sim_seconds"], "wall_seconds": report["wall_seconds"],
           "sim_per_wall": report["sim_seconds"] / report["wall_seconds"],
           "sim_per_cpu": report["sim_seconds"] / report["cpu_seconds"],
           "startup_seconds": report["startup_seconds"], "samples": samples,
           "us_per_sample": 1e6 * sum(report["node_cpu_seconds"].values()) / samples,
           "stopped": report["stopped"][:60],
           "targets": [(t.get("reached_state"), round(t["error_mm"], 3) if "error_mm" in t else None)
                       for t in report.get("targets", [])],
           "snaps": f"{report.get('snaps_confirmed', '-')}/{report.get('snaps_expected', '-')}"}
    split = [{"scene": name, "node": node, "us_per_sample": 1e6 * seconds / samples,
              "share": seconds / sum(report["node_cpu_seconds"].values())}
             for node, seconds in report["node_cpu_seconds"].items()]
    return row, split


OUTCOME_KEYS = ("stopped", "targets", "snaps_expected", "snaps_confirmed", "faults", "topics",
                "sim_seconds")


def muaori_run(tree: Path, scene: str, out: Path) -> dict:
    """`muaori run SCENE --json` with the code of `tree`, as a user runs it."""
    done = subprocess.run([sys.executable, "-m", "muaori_ros.cli", "run", scene, "--out", str(out),
                           "--json"], cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)},
                          capture_output=True, text=True)
    if not done.stdout.strip():
        raise RuntimeError(f"muaori run {scene} ({tree}) printed no report: {done.stderr[-500:]}")
    return json.loads(done.stdout)


def bag_messages(path: str) -> dict[str, list[tuple[int, bytes]]]:
    """Every message of a bag by topic: (time, CDR bytes), in order."""
    from muaori_ros.io.bag import read_bag
    topics: dict[str, list[tuple[int, bytes]]] = {}
    for m in read_bag(path):
        topics.setdefault(m.topic, []).append((m.t_ns, m.data))
    return topics


def bag_difference(ref_bag: str, this_bag: str) -> str:
    """"same" if the two bags hold the same messages byte for byte, else the topics that differ."""
    ref, this = bag_messages(ref_bag), bag_messages(this_bag)
    differ = sorted(name for name in set(ref) | set(this) if ref.get(name) != this.get(name))
    return "same" if not differ else "differ: " + " ".join(differ)


def against(ref: str, scenes: list[str], repeats: int) -> list[dict]:
    """Every scene with this tree and with `ref`'s, in turns (part 4 of the docstring)."""
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        base = Path(folder) / "base"
        base.mkdir()
        archive = subprocess.run(["git", "archive", ref], cwd=ROOT, capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(base)], input=archive.stdout, check=True)
        for name in scenes:
            print(f"against {ref}: {name} ...", file=sys.stderr, flush=True)
            best, reports = {}, {}
            for k in range(repeats):
                for label, tree in (("ref", base), ("this", ROOT)):
                    report = muaori_run(tree, name, Path(folder) / f"{name}-{label}-{k}")
                    ratio = (report["sim_seconds"] / report["wall_seconds"],
                             report["sim_seconds"] / report["cpu_seconds"])
                    best[label] = max(best.get(label, (0.0, 0.0)), ratio)
                    reports[label] = report
            same_outcome = all(reports["ref"].get(key) == reports["this"].get(key) for key in OUTCOME_KEYS)
            bag = bag_difference(reports["ref"]["bag"], reports["this"]["bag"])
            rows.append({"scene": name, "ref_sim_per_wall": best["ref"][0], "sim_per_wall": best["this"][0],
                         "ref_sim_per_cpu": best["ref"][1], "sim_per_cpu": best["this"][1],
                         "cpu_speedup": best["this"][1] / best["ref"][1],
                         "at_least_300x": best["this"][0] >= 300.0,
                         "same_outcome": same_outcome, "bag": bag})
    return rows


def cli_start_times(repeats: int) -> list[dict]:
    """Best wall time of each command over `repeats` runs, and its ratio to bare numpy."""
    commands = {"python3 -c 'import numpy'": [sys.executable, "-c", "import numpy"],
                "muaori --help": [sys.executable, "-m", "muaori_ros.cli", "--help"],
                "muaori states paper_2unit": [sys.executable, "-m", "muaori_ros.cli", "states",
                                              "paper_2unit"]}
    best = {}
    for _ in range(repeats):        # interleaved, so a busy moment hits all of them alike
        for label, command in commands.items():
            start = time.perf_counter()
            subprocess.run(command, cwd=ROOT, stdout=subprocess.DEVNULL, check=True)
            best[label] = min(best.get(label, math.inf), time.perf_counter() - start)
    baseline = best["python3 -c 'import numpy'"]
    return [{"command": label, "best_s": seconds, "ratio_to_numpy": seconds / baseline}
            for label, seconds in best.items()]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", default=",".join(SCENES))
    parser.add_argument("--period", type=float, default=0.1, help="control period (s)")
    parser.add_argument("--stack-scenes", default=",".join(STACK_SCENES),
                        help="scenes to run as `muaori run` does ('' = none)")
    parser.add_argument("--skip-plan", action="store_true",
                        help="skip part 1 (closed loop on the bare plant, planning latency)")
    parser.add_argument("--cli-repeats", type=int, default=5)
    parser.add_argument("--against", metavar="REF", default="",
                        help="also run every stack scene as `muaori run --json` with git revision "
                             "REF's code, in turns with this tree's (part 4)")
    parser.add_argument("--repeats", type=int, default=2, help="with --against: runs per tree, best kept")
    args = parser.parse_args(argv)
    if args.against:
        scenes = list(filter(None, args.stack_scenes.split(",")))
        load = os.getloadavg()
        rows = against(args.against, scenes, args.repeats)
        load_after = os.getloadavg()
        print(f"muaori run --json, this tree against {args.against} (best of {args.repeats}; load average "
              f"{load[0]:.1f} before, {load_after[0]:.1f} after, {os.cpu_count()} CPUs)")
        print_table(rows, [("scene", ""), ("ref_sim_per_wall", ".0f"), ("sim_per_wall", ".0f"),
                           ("ref_sim_per_cpu", ".0f"), ("sim_per_cpu", ".0f"), ("cpu_speedup", ".2f"),
                           ("at_least_300x", ""), ("same_outcome", ""), ("bag", "")])
        path = write_results("closed_loop_against", rows, {"against": args.against, "repeats": args.repeats,
                                                           "load_average": [load, load_after]})
        print(f"\nwritten {path}")
        if args.skip_plan and not args.cli_repeats:
            return 0
    stack, split = [], []
    for name in filter(None, args.stack_scenes.split(",")):
        print(f"whole stack: {name} ...", file=sys.stderr, flush=True)
        row, parts = stack_run(name)
        stack.append(row)
        split += parts
    cli = cli_start_times(args.cli_repeats) if args.cli_repeats > 0 else []
    if stack:
        print("whole stack (muaori run): simulated seconds per wall second")
        print_table(stack, [("scene", ""), ("sim_seconds", ".0f"), ("wall_seconds", ".2f"),
                            ("sim_per_wall", ".0f"), ("sim_per_cpu", ".0f"), ("startup_seconds", ".2f"),
                            ("samples", "d"),
                            ("us_per_sample", ".0f"), ("snaps", ""), ("targets", ""), ("stopped", "")])
        print("\nCPU time per sensor sample, by node")
        print_table(split, [("scene", ""), ("node", ""), ("us_per_sample", ".1f"), ("share", ".2f")])
    if cli:
        print("\nCLI start against a bare numpy import (best of %d)" % args.cli_repeats)
        print_table(cli, [("command", ""), ("best_s", ".3f"), ("ratio_to_numpy", ".2f")])
    if args.skip_plan:
        path = write_results("closed_loop", [], {"stack": stack, "stack_by_node": split,
                                                 "cli_start": cli})
        print(f"\nwritten {path}")
        return 0
    legs, summaries, latency = [], [], []
    for name in filter(None, args.scenes.split(",")):
        print(f"closed loop: {name} ...", file=sys.stderr, flush=True)
        rows, summary = run_scene(name, args.period)
        legs += rows
        summaries.append(summary)
        latency += planning_latency(name)
    print("time to target and target error, closed loop against the plan's prediction")
    print_table(legs, [("scene", ""), ("leg", "d"), ("state", ""), ("predicted_s", ".1f"),
                       ("closed_loop_s", ".1f"), ("time_ratio", ".2f"), ("predicted_error_mm", ".3f"),
                       ("error_mm", ".3f"), ("tip_deviation_mm", ".3f")])
    print("\nruns")
    print_table(summaries, [("scene", ""), ("legs_planned", "d"), ("legs_reached", "d"),
                            ("snaps_expected", "d"), ("snaps_confirmed", "d"), ("sim_seconds", ".0f"),
                            ("wall_seconds", ".1f"), ("fault", "")])
    print("\nplanning latency per target")
    print_table(latency, [("scene", ""), ("configurations", ""), ("targets", "d"),
                          ("ms_per_target", ".2f"), ("mean_error_mm", ".3f")])
    path = write_results("closed_loop", legs, {"runs": summaries, "planning": latency,
                                               "period_s": args.period, "stack": stack,
                                               "stack_by_node": split, "cli_start": cli})
    print(f"\nwritten {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Closed loop against the open-loop plan: time to target and target error for the scenes'
targets, and planning latency per target for the discrete and the continuous configurations.

Each scene's design, targets, order, syringe and flow come from its file in config/scenes/
(the planner's parameters there); the loop is the sequencer against the simulator's Plant
with the real Estimator fed the sensor stream (run_on_plant, no ROS graph: the figures are
the controller's, not the runtime's). The baseline in the same run is the plan itself: its
predicted seconds and predicted error, which an open-loop pump program would trust.

    python3 bench/closed_loop.py [--scenes paper_2unit,paper_3unit] [--period 0.1]
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from bench.common import best_time, print_table, write_results  # noqa: E402
from muaori_ros.model.actuator import load_actuator  # noqa: E402
from muaori_ros.commands.plan import parse_point  # noqa: E402
from muaori_ros.control.closed_loop import run_on_plant  # noqa: E402
from muaori_ros.control.estimator import Estimator  # noqa: E402
from muaori_ros.control.snap_detector import DetectorConfig  # noqa: E402
from muaori_ros.control.planner import Planner, PlannerSettings, PointGoal, StateGoal, Syringe  # noqa: E402
from muaori_ros.control.sequencer import SequencerSettings  # noqa: E402
from muaori_ros.scene import load_scene  # noqa: E402
from sim_driver.parameters import PlantParameters  # noqa: E402
from sim_driver.plant import Plant  # noqa: E402

SCENES = ("paper_2unit", "paper_3unit", "paper_12unit")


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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", default=",".join(SCENES))
    parser.add_argument("--period", type=float, default=0.1, help="control period (s)")
    args = parser.parse_args(argv)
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
                                               "period_s": args.period})
    print(f"\nwritten {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

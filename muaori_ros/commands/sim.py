"""`muaori sim DESIGN`: simulate a pressure cycle on the hydraulic plant and report the snaps."""
from __future__ import annotations

import argparse
import csv
import math
import sys

from ..errors import SimulationError
from ..pump_rates import check_rate
from .common import actuator_from_args, add_design_arguments, check_option, format_table, print_json
from .help import add_verb
from .output import DONE, FAILED, add_force_argument, check_output_file, files_read


MAX_LEAK_ML_MIN = 1e6
# An explicit method's step is held near the tube's time constant on a stiff scene: it gets
# this many right-hand sides a segment, not the implicit methods' 2 million (a soft tube's
# cycle needs about 10,000 a segment; rigid water would take minutes to reach 2 million).
EXPLICIT_RHS_BUDGET = 200_000


def register(subparsers) -> None:
    parser = add_verb(
        subparsers, "sim", help="simulate inflation/deflation cycles with snapping", doc=__doc__,
        notes="Runs inflation to PMAX, deflation to PMIN and back to 0 kPa at the sensor, "
              "reversing when the sensor pressure reaches each level. A cycle that a fault "
              "cut short (the syringe ran dry or full, the pump stalled, a structural limit "
              "was reached) exits 1, as does an ODE solver that gives up (one line says "
              "why). The run checks its own volume balance and, for an ODE "
              "method on piecewise-linear cavity curves, its end times and snaps against the "
              "exact engine's, and warns past 1e-6 of the volume moved or of the run's "
              "length (docs/numerics.md).",
        examples=["muaori sim paper_3unit --cycle 45,-36 --rate 10 --seed 3 --csv trace.csv"])
    add_design_arguments(parser)
    parser.add_argument("--cycle", metavar="PMAX_KPA,PMIN_KPA", type=_cycle,
                        help="turn-around pressures (default: clear every threshold by 4 sigma "
                             "+ 3 kPa)")
    parser.add_argument("--rate", metavar="ML_MIN", type=float, default=10.0,
                        help="pump rate in mL/min (default 10, the paper's)")
    parser.add_argument("--seed", metavar="S", type=int, default=0,
                        help="seed of the per-unit thresholds (default 0)")
    parser.add_argument("--csv", metavar="FILE", help="write the trace (one row per sample)")
    add_force_argument(parser)
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    parser.add_argument("--syringe-ml", metavar="ML", type=float,
                        help="syringe capacity (default: one that holds enough for the cycle); "
                             "it starts as full as the cycle wants, up to its capacity")
    parser.add_argument("--mode", choices=("auto", "quasi-static", "dynamic"), default="auto",
                        help="force the plant's mode (default: chosen from R C and the period)")
    parser.add_argument("--method", default="auto",
                        choices=("auto", "exact", "LSODA", "Radau", "BDF", "RK45"),
                        help="dynamic engine (default: exact for piecewise-linear cavity "
                             "curves, else LSODA)")
    parser.add_argument("--resistance", metavar="KPA_S_PER_ML", type=float,
                        help="tube resistance (default: 1 m of 1/16 inch ID tube with water)")
    parser.add_argument("--compliance", metavar="ML_PER_KPA", type=float,
                        help="pump-side compliance: syringe, tube wall, water (default 0.004)")
    parser.add_argument("--period", metavar="S", type=float, default=0.01,
                        help="sensor/output sample period (default 0.01 s)")
    parser.add_argument("--sensor-position", choices=("pump", "cavity"), default="pump",
                        help="where the sensor reads: at the pump, behind the tube's drop R q, "
                             "or in the cavity")
    parser.add_argument("--leak", metavar="ML_MIN", type=float, default=0.0,
                        help="fault: water lost from the cavity at this rate (default 0)")
    parser.add_argument("--stall-at", metavar="ML", type=float,
                        help="fault: the pump stalls (occlusion) at this net pumped volume "
                             "(default: no stall)")
    parser.set_defaults(func=run)


def _cycle(text: str) -> tuple[float, float]:
    try:
        high, low = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected PMAX_KPA,PMIN_KPA such as 40,-35, "
                                         f"got {text!r}") from None
    return high, low


def simulate(args: argparse.Namespace) -> dict:
    """Run the scene the arguments describe; the report as plain data (and the trace)."""
    check_output_file(args.csv, "--csv", force=args.force, reads=files_read(args))
    from sim_driver.cycle import (check_cycle, check_cycle_run, default_cycle_kpa, run_cycle,
                                  syringe_for_cycle)
    from sim_driver.parameters import Faults, PlantParameters
    from sim_driver.plant import Plant

    from ..control.planner import structural_limits_kpa

    # far beyond any leak (the cavity empties in milliseconds), and beyond it the solver's
    # numbers overflow
    check_option("--leak", args.leak, at_least=0.0, at_most=MAX_LEAK_ML_MIN)
    actuator = actuator_from_args(args)
    pmax, pmin = args.cycle if args.cycle else default_cycle_kpa(actuator)
    check_rate("--rate", args.rate)
    check_cycle(pmax, pmin, args.rate, structural_limits_kpa(actuator))
    options = {"mode": args.mode, "method": args.method, "output_period_s": args.period,
               "sensor_position": args.sensor_position,
               "faults": Faults(stall_at_pumped_ml=args.stall_at, leak_ml_min=args.leak)}
    if args.method == "RK45":
        options["max_rhs_evaluations"] = EXPLICIT_RHS_BUDGET
    if args.resistance is not None:
        options["tube_resistance_kpa_s_per_ml"] = args.resistance
    if args.compliance is not None:
        options["node_compliance_ml_per_kpa"] = args.compliance
    base = PlantParameters(**options)
    base.check(len(actuator.design))
    capacity, fill = syringe_for_cycle(actuator, base, pmax, pmin, args.rate)
    if args.syringe_ml is not None:
        if not args.syringe_ml > 0:
            raise SimulationError(f"--syringe-ml must be > 0, got {args.syringe_ml}")
        capacity, fill = args.syringe_ml, min(fill, args.syringe_ml)
    params = PlantParameters(**options, syringe_capacity_ml=capacity, syringe_fill_ml=fill)
    plant = Plant(actuator, params, seed=args.seed)
    result = run_cycle(plant, pmax, pmin, args.rate,
                       record_period_s=args.period if args.csv else None,
                       progress=lambda line: print(f"muaori sim: {line}", file=sys.stderr))
    if args.csv:
        _write_csv(args.csv, result.trace)
    check = check_cycle_run(plant, result, pmax, pmin, args.rate)
    for warning in check.warnings:
        print(f"muaori sim: warning: {warning}", file=sys.stderr)
    description = plant.describe()
    sim_seconds = plant.t_s
    return {
        "design": str(actuator.design), "mode": description["mode"],
        "engine": description["engine"], "mode_reason": description["reason"],
        "events": description["events"],
        "tube_time_constant_s": description["tube_time_constant_s"],
        "sim_seconds": sim_seconds, "wall_seconds": result.wall_seconds,
        "sim_to_wall_ratio": sim_seconds / result.wall_seconds if result.wall_seconds else None,
        "seed": args.seed, "cycle_kpa": {"max": pmax, "min": pmin}, "rate_ml_min": args.rate,
        "sensor_position": args.sensor_position,
        "syringe": {"capacity_ml": capacity, "fill_ml": fill,
                    "remaining_ml": plant.syringe_remaining_ml},
        "snaps": [{"t_s": s.t_s, "unit": s.unit, "delta_mm": s.delta_mm,
                   "direction": s.direction, "pressure_kpa": s.pressure_kpa,
                   "sensor_pressure_kpa": s.sensor_pressure_kpa,
                   "pressure_after_kpa": s.pressure_after_kpa} for s in result.snaps],
        "max_pressure_kpa": result.extremes_kpa[1], "min_pressure_kpa": result.extremes_kpa[0],
        "phases": [{"name": p.name, "flow_ml_min": p.flow_ml_min, "target_kpa": p.target_kpa,
                    "t_start_s": p.t_start_s, "t_end_s": p.t_end_s, "outcome": p.outcome,
                    "sensor_pressure_kpa": p.sensor_pressure_kpa} for p in result.phases],
        "faults": [{"t_s": f.t_s, "kind": f.kind, "detail": f.detail} for f in result.faults],
        "ran_dry": any(f.kind == "stall" and "syringe" in f.detail for f in result.faults),
        "thresholds_kpa": [{"unit": k, "delta_mm": plant.delta_mm[k], "plus": a, "minus": b}
                           for k, (a, b) in enumerate(plant.thresholds_kpa)
                           if plant.bistable[k]],
        "unit_states": list(plant.unit_states),
        "pumped_volume_ml": plant.pumped_volume_ml,
        "volume_balance_error_ml": plant.volume_balance_error_ml,
        "self_check": {"volume_balance_error_ml": check.volume_balance_error_ml,
                       "volume_tolerance_ml": check.volume_tolerance_ml,
                       "reference": check.reference,
                       "end_time_error_s": _finite_or_none(check.end_time_error_s),
                       "time_tolerance_s": _finite_or_none(check.time_tolerance_s),
                       "snaps_match": check.snaps_match, "warnings": check.warnings},
        "solver": dict(plant.stats),
        "csv": args.csv,
    }


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _write_csv(path: str, trace) -> None:
    n = trace["unit_states"].shape[1] if trace["unit_states"].ndim == 2 else 0
    try:
        with open(path, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["t_s", "pumped_volume_ml", "sensor_pressure_kpa",
                             "cavity_pressure_kpa", "unit_states"])
            for t, v, p, pa, states in zip(trace["t_s"], trace["pumped_volume_ml"],
                                           trace["sensor_pressure_kpa"],
                                           trace["cavity_pressure_kpa"], trace["unit_states"]):
                writer.writerow([f"{t:.6f}", f"{v:.9f}", f"{p:.6f}", f"{pa:.6f}",
                                 "".join(str(int(b)) for b in states[:n])])
    except OSError as exc:
        raise SimulationError(f"cannot write {path}: {exc.strerror}") from exc


def run(args: argparse.Namespace) -> int:
    from sim_driver.engines import SolverGaveUp
    try:
        report = simulate(args)
    except SolverGaveUp as exc:   # tried and not finished: a fault of the run, not bad input
        print(f"muaori sim: error: {exc}", file=sys.stderr)
        return FAILED
    status = FAILED if report["faults"] else DONE
    if args.json:
        print_json(report)
        return status
    print(f"design {report['design']}: {report['mode']} ({report['engine']}; "
          f"{report['mode_reason']}), {report['sim_seconds']:.2f} s simulated in "
          f"{report['wall_seconds']:.3f} s")
    print(f"pressure {report['min_pressure_kpa']:.2f} .. {report['max_pressure_kpa']:.2f} kPa "
          f"at the {report['sensor_position']} sensor; syringe {report['syringe']['capacity_ml']:.1f}"
          f" mL, started with {report['syringe']['fill_ml']:.1f} mL")
    print("\nphases")
    print(format_table(["phase", "target kPa", "outcome", "end s", "sensor kPa"],
                       [(p["name"], f"{p['target_kpa']:.1f}", p["outcome"], f"{p['t_end_s']:.2f}",
                         f"{p['sensor_pressure_kpa']:.2f}") for p in report["phases"]]))
    if report["snaps"]:
        print("\nsnaps")
        print(format_table(["t s", "unit", "Delta mm", "dir", "cavity kPa", "sensor kPa",
                            "after kPa"],
                           [(f"{s['t_s']:.3f}", s["unit"], s["delta_mm"], s["direction"],
                             f"{s['pressure_kpa']:.2f}", f"{s['sensor_pressure_kpa']:.2f}",
                             f"{s['pressure_after_kpa']:.2f}") for s in report["snaps"]]))
    for fault in report["faults"]:
        print(f"fault at {fault['t_s']:.2f} s: {fault['kind']} ({fault['detail']})")
    if report["ran_dry"]:
        print("the syringe ran dry (or full) before the cycle finished")
    if args.csv:
        print(f"\ntrace written to {args.csv}")
    return status

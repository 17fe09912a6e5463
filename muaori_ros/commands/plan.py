"""`muaori plan DESIGN --target X,Y,Z [--from STATE]`: a pressure plan to a target, not run."""
from __future__ import annotations

import argparse
import math

from ..control.planner import ORDERS, Planner, PlannerSettings, PointGoal, StateGoal, Syringe
from ..design.objectives import MAX_TARGET_DISTANCE_MM
from ..errors import PlanError
from ..pump_rates import check_rate
from .help import add_verb
from .common import actuator_from_args, add_design_arguments, format_table, print_json

# The simulator's bench defaults (sim_driver.parameters): a 60 mL syringe, half full, so the
# pump can both inflate and pull a vacuum. The paper characterised modules at 10 mL/min.
DEFAULT_SYRINGE_ML = 60.0
DEFAULT_FLOW_ML_MIN = 10.0


def register(subparsers) -> None:
    parser = add_verb(subparsers, "plan", help="plan the pressure path to a target point or state",
                      doc=__doc__, examples=["muaori plan paper_2unit --target 6.86,-12.06,33.98",
                                             "muaori plan paper_2unit --state 01 --syringe-fill-ml 45"])
    add_design_arguments(parser)
    parser.add_argument("--target", action="append", default=[], metavar="X,Y,Z",
                        help="target tip position in mm, base frame (repeat for a tour; write "
                             "--target=-3,1,37 when X is negative)")
    parser.add_argument("--state", action="append", default=[], metavar="STATE",
                        help="a named goal state, s^{01} or 01, held at 0 kPa (repeat for a tour)")
    parser.add_argument("--from", dest="from_state", default=None, metavar="STATE",
                        help="believed start state (default: all panels in)")
    parser.add_argument("--from-pressure", type=float, default=0.0, metavar="KPA",
                        help="pressure at the start (default 0)")
    parser.add_argument("--order", choices=ORDERS, default="given",
                        help="tour order: as given, quickest, or along decreasing pressure "
                             "(the paper's ordered targets); default given")
    parser.add_argument("--cycles", type=int, default=1, metavar="N",
                        help="repeat the target sequence N times (a closed loop; default 1)")
    parser.add_argument("--flow", type=float, default=DEFAULT_FLOW_ML_MIN, metavar="ML_MIN",
                        help=f"pump rate the time cost assumes (default {DEFAULT_FLOW_ML_MIN:g} mL/min)")
    parser.add_argument("--margin-sigma", type=float, default=2.0, metavar="K",
                        help="safety margin around thresholds, in threshold spreads (default 2)")
    parser.add_argument("--max-error-mm", type=float, default=5.0, metavar="MM",
                        help="reject targets farther than this from every configuration (default 5)")
    parser.add_argument("--discrete", action="store_true",
                        help="only the paper's discrete configurations, not the continuum")
    parser.add_argument("--syringe-ml", type=float, default=DEFAULT_SYRINGE_ML, metavar="ML",
                        help=f"syringe capacity (default {DEFAULT_SYRINGE_ML:g} mL)")
    parser.add_argument("--syringe-fill-ml", type=float, default=None, metavar="ML",
                        help="water in the syringe now (default: half the capacity)")
    parser.add_argument("--min-pressure-kpa", type=float, default=None, metavar="KPA",
                        help="lowest pressure allowed (default: the modules' structural limit)")
    parser.add_argument("--max-pressure-kpa", type=float, default=None, metavar="KPA",
                        help="highest pressure allowed (default: the modules' structural limit)")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    parser.set_defaults(func=run)


def parse_point(text: str) -> tuple[float, float, float]:
    """`X,Y,Z` in mm as three finite numbers."""
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise PlanError(f"target {text!r}: expected X,Y,Z in mm, e.g. 5,-10,35") from None
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise PlanError(f"target {text!r}: expected three finite numbers X,Y,Z in mm")
    if math.hypot(*values) > MAX_TARGET_DISTANCE_MM:
        raise PlanError(f"target {text!r} is {math.hypot(*values):.3g} mm from the base: targets "
                        f"are in mm (is this in another unit?)")
    return values


def planner_from_args(args: argparse.Namespace):
    check_rate("--flow", args.flow, PlanError)
    actuator = actuator_from_args(args)
    limits = None
    if args.min_pressure_kpa is not None or args.max_pressure_kpa is not None:
        # an unset side stays at the structural limit (Planner intersects with it)
        limits = (args.min_pressure_kpa if args.min_pressure_kpa is not None else -math.inf,
                  args.max_pressure_kpa if args.max_pressure_kpa is not None else math.inf)
    settings = PlannerSettings(k_sigma=args.margin_sigma, flow_ml_min=args.flow,
                               pressure_limits_kpa=limits, max_error_mm=args.max_error_mm,
                               continuum=not args.discrete)
    return actuator, Planner(actuator, settings)


def run(args: argparse.Namespace) -> int:
    actuator, planner = planner_from_args(args)
    diagram = actuator.diagram
    goals = [PointGoal(parse_point(t)) for t in args.target]
    goals += [StateGoal(diagram.parse_state(s)) for s in args.state]
    if not goals:
        raise PlanError("give at least one --target X,Y,Z or --state STATE")
    if args.target and args.state and args.order == "given":
        raise PlanError("with both --target and --state the order is ambiguous: use one kind, "
                        "or --order shortest/decreasing")
    start = diagram.parse_state(args.from_state) if args.from_state is not None else 0
    fill = args.syringe_fill_ml if args.syringe_fill_ml is not None else args.syringe_ml / 2.0
    plan = planner.plan(goals, start, args.from_pressure, Syringe(args.syringe_ml, fill),
                        order=args.order, cycles=args.cycles)
    report = plan.to_dict(actuator)
    if args.json:
        print_json(report)
        return 0
    print(f"design {report['design']}: from {report['start_state']} at "
          f"{report['start_pressure_kpa']:g} kPa, {len(report['legs'])} leg(s), order {report['order']}")
    for index, leg in enumerate(report["legs"], 1):
        target = ("target (" + ", ".join(f"{v:.2f}" for v in leg["target_mm"]) + ") mm"
                  if leg["target_mm"] else "state goal")
        error = f", predicted error {leg['predicted_error_mm']:.2f} mm" if leg["predicted_error_mm"] is not None else ""
        print(f"\nleg {index}: {target} -> {leg['goal_state']} at {leg['goal_pressure_kpa']:.2f} kPa "
              f"({leg['configuration']}){error}, {leg['predicted_seconds']:.1f} s")
        for step in leg["steps"]:
            print(f"  {step}")
        for reason in leg["rejected"]:
            print(f"  (rejected {reason})")
    print("\nwaypoints")
    print(format_table(["#", "p kPa", "expected state", "snaps", "volume mL"],
                       [(i, f"{w['pressure_kpa']:.2f}", w["expected_state"],
                         " ".join(f"{s['direction']}{s['delta_mm']}" for s in w["snaps"]) or "-",
                         f"{w['volume_ml']:.2f}") for i, w in enumerate(report["waypoints"], 1)]))
    error = report["predicted_error_mm"]
    print(f"\ngoal {report['goal_state']}, predicted "
          + (f"error {error:.2f} mm, " if error is not None else "")
          + f"{report['predicted_seconds']:.1f} s at {report['flow_ml_min']:g} mL/min")
    for note in report["notes"]:
        print(note)
    return 0

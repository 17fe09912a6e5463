"""`muaori states DESIGN`: groups, states, transitions and configurations of a design.

Only what can occur from rest is listed: with thresholds that are not nested (a lab's own
library) some states cannot occur; they are named apart, each with the reason."""
from __future__ import annotations

import argparse

from ..model.actuator import Actuator
from ..model.kinematics import tip_metrics
from ..model.pressure_path import plan_pressure_path
from .common import actuator_from_args, add_design_arguments, check_option, format_table, print_json
from .help import add_verb
from .output import add_force_argument, check_plot_file, files_read


def register(subparsers) -> None:
    parser = add_verb(subparsers, "states", help="state diagram and configurations of a design",
                      doc=__doc__, examples=["muaori states '[2//3;4//6]' --plot fig2.png"])
    add_design_arguments(parser)
    parser.add_argument("--margin-sigma", type=float, default=2.0, metavar="K",
                        help="safety margin around thresholds for the paths from rest (default 2)")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    parser.add_argument("--plot", metavar="FILE",
                        help="draw the state diagram and configurations (.png, .pdf, .svg, ...)")
    add_force_argument(parser)
    parser.set_defaults(func=run)


def describe_states(actuator: Actuator, margin_sigma: float = 2.0) -> dict:
    """Everything `muaori states` reports, as plain data."""
    diagram = actuator.diagram
    points = diagram.configurations()
    _, tips = actuator.poses([p.state for p in points], [p.pressure_kpa for p in points])
    deployment, theta_act = tip_metrics(tips, actuator.library.height_mm)
    configurations = [{"state": diagram.label(p.state), "kind": p.kind,
                       "pressure_kpa": p.pressure_kpa, "tip_mm": tip,
                       "deployment": dep, "theta_act_deg": th}
                      for p, tip, dep, th in zip(points, tips, deployment, theta_act)]
    transitions = [{"from": diagram.label(t.source), "to": diagram.label(t.target),
                    "threshold_kpa": t.threshold_kpa, "direction": t.direction,
                    "groups_mm": [diagram.groups[g].delta_mm for g in t.groups]}
                   for t in diagram.transitions]
    paths = {}
    for state in diagram.reachable_states:
        path = plan_pressure_path(diagram, 0, 0.0, state, 0.0, k_sigma=margin_sigma)
        paths[diagram.label(state)] = {
            "setpoints_kpa": [s.setpoint_kpa for s in path.sweeps],
            "steps": path.describe(diagram), "pressure_travel_kpa": path.cost}
    return {"design": str(actuator.design),
            "n_modules": len(actuator.design),
            "groups": [g.delta_mm for g in diagram.groups],
            "thresholds_kpa": [{"delta_mm": g.delta_mm, "plus": g.p_plus.mean_kpa,
                                "plus_spread": g.p_plus.spread_kpa, "minus": g.p_minus.mean_kpa,
                                "minus_spread": g.p_minus.spread_kpa} for g in diagram.groups],
            "states": [diagram.label(s) for s in diagram.reachable_states],
            "unreachable": [{"state": diagram.label(s), "reason": diagram.unreachable_reason(s)}
                            for s in diagram.states if not diagram.is_reachable(s)],
            "transitions": transitions,
            "configurations": configurations,
            "paths_from_rest": paths,
            "margin_sigma": margin_sigma}


def run(args: argparse.Namespace) -> int:
    check_option("--margin-sigma", args.margin_sigma, at_least=0.0)
    check_plot_file(args.plot, "--plot", force=args.force, reads=files_read(args))
    actuator = actuator_from_args(args)
    report = describe_states(actuator, args.margin_sigma)
    if args.plot:
        from ..plots.states import plot_states
        plot_states(report, args.plot)
    if args.json:
        print_json(report)
        return 0
    groups = (f"groups Delta = {', '.join(f'{g:g}' for g in report['groups'])} mm"
              if report["groups"] else "no bistable group (every module is K)")
    print(f"design {report['design']}: {report['n_modules']} modules, {groups}, "
          f"{len(report['states'])} states from rest, "
          f"{len(report['transitions'])} transitions"
          + (f" ({len(report['unreachable'])} cannot occur)" if report["unreachable"] else ""))
    for entry in report["unreachable"]:
        print(f"  {entry['reason']}")
    if report["transitions"]:
        print("\ntransitions")
        print(format_table(["from", "to", "snap", "threshold kPa"],
                           [(t["from"], t["to"], t["direction"], f"{t['threshold_kpa']:.1f}")
                            for t in report["transitions"]]))
    print("\nconfigurations")
    print(format_table(["state", "kind", "p kPa", "tip x mm", "tip y mm", "tip z mm", "||d||/h",
                        "theta_act deg"],
                       [(c["state"], c["kind"], f"{c['pressure_kpa']:.1f}",
                         *(f"{v:.2f}" for v in c["tip_mm"]), f"{c['deployment']:.3f}",
                         f"{c['theta_act_deg']:.2f}") for c in report["configurations"]]))
    print(f"\npaths from {report['states'][0]} at 0 kPa (margin {args.margin_sigma:g} sigma)")
    for label, path in report["paths_from_rest"].items():
        print(f"  {label}: " + ("; ".join(path["steps"]) or "already there"))
    if args.plot:
        print(f"\nplot written to {args.plot}")
    return 0

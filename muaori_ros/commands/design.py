"""`muaori design --target X,Y,Z ...`: inverse design of an actuator for targets (paper S4)."""
from __future__ import annotations

import argparse
import re
import sys

from ..design.configurations import CONFIGURATION_SETS
from ..design.genetic import GeneticSettings
from ..design.objectives import OBJECTIVES, parse_target
from ..design.search import METHODS, describe_result, make_evaluator, run_search
from ..model.library import load_library
from .common import check_option, format_table, print_json
from .help import add_verb
from .output import DONE, FAILED, add_force_argument, check_plot_file, files_read

# What the figure of merit is, per objective: its name and unit, and its sign against Psi
# (theta and deployment are maximised as Psi = -value).
MERIT = {"psi": ("Psi", "", 1.0), "ordered": ("Psi", "", 1.0),
         "theta": ("lean theta_act", " deg", -1.0), "deployment": ("||d||/h", "", -1.0)}
DEFAULT_TOLERANCE_MM = 5.0   # as `muaori plan --max-error-mm`: farther is not meeting a target

# argparse takes `--target -20,5,40` for an unknown option, since "-20,5,40" is not a plain
# negative number; widen its test of "negative number" so targets need no `=`.
_NEGATIVE_NUMBERS = re.compile(r"^-\d+$|^-\d*\.\d+$|^-[\d.eE+-]*,")


def register(subparsers) -> None:
    parser = add_verb(
        subparsers, "design", help="design an actuator for targets (greedy, beam, GA, random, "
                                   "exhaustive)", doc=__doc__,
        notes="A best design that misses a target by more than --tolerance-mm (or a target "
              "out of reach) is reported with a warning and exits 1.",
        examples=["muaori design --target 30,10,60 --target -20,25,55 --plot psi.png",
                  "muaori design --objective theta --method exhaustive --n-max 3"])
    parser._negative_number_matcher = _NEGATIVE_NUMBERS
    parser.add_argument("--target", action="append", default=[], metavar="X,Y,Z",
                        help="target tip position in mm, base frame (repeat for more targets)")
    parser.add_argument("--objective", choices=OBJECTIVES, default="psi",
                        help="psi: target error; ordered: targets met in order on one fall of "
                             "pressure (Fig. S17); theta: maximise the lean; deployment: "
                             "maximise ||d||/h (default psi)")
    parser.add_argument("--method", choices=METHODS, default="greedy", help="default greedy")
    parser.add_argument("--n-u", type=int, default=3, metavar="N",
                        help="modules per super-cell (1..3, default 3)")
    parser.add_argument("--n-max", type=int, default=None, metavar="N",
                        help="most modules (default 15; 4 for exhaustive)")
    parser.add_argument("--beam-width", type=int, default=4, metavar="B",
                        help="designs kept per step by the beam search (1 = greedy; default 4)")
    parser.add_argument("--seed", type=int, default=0, metavar="S",
                        help="seed of the GA and random search (default 0)")
    parser.add_argument("--population", type=int, default=200, metavar="N",
                        help="GA population (default 200, the paper's)")
    parser.add_argument("--generations", type=int, default=1000, metavar="N",
                        help="GA generation limit (default 1000, the paper's)")
    parser.add_argument("--stall-generations", type=int, default=500, metavar="N",
                        help="GA stops after this many generations without improvement "
                             "(default 500, the paper's)")
    parser.add_argument("--budget", type=int, default=None, metavar="N",
                        help="random search: evaluations per n (default 38^n_u, the greedy's)")
    parser.add_argument("--configurations", choices=CONFIGURATION_SETS, default="discrete",
                        help="discrete: the paper's configurations; continuous: also pressures "
                             "along every branch (default discrete)")
    parser.add_argument("--samples-per-state", type=int, default=9, metavar="K",
                        help="continuous: pressures sampled per state (default 9)")
    parser.add_argument("--library", metavar="FILE", default=None,
                        help="module library YAML (default: the shipped config/modules.yaml)")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    parser.add_argument("--tolerance-mm", type=float, default=DEFAULT_TOLERANCE_MM, metavar="MM",
                        help="a target is met when the best design's tip comes this close "
                             f"(default {DEFAULT_TOLERANCE_MM:g})")
    parser.add_argument("--plot", metavar="FILE",
                        help="draw Psi against n (the paper's Fig. 3b; .png, .pdf, .svg, ...)")
    add_force_argument(parser)
    parser.set_defaults(func=run)


def _progress(message: str) -> None:
    sys.stderr.write(message + "\n")
    sys.stderr.flush()


def run(args: argparse.Namespace) -> int:
    check_option("--tolerance-mm", args.tolerance_mm, above=0.0)
    check_plot_file(args.plot, "--plot", force=args.force, reads=files_read(args))
    library = load_library(args.library)
    targets = [parse_target(text, i) for i, text in enumerate(args.target, start=1)] or None
    evaluator = make_evaluator(library, args.objective, targets, args.configurations,
                               args.samples_per_state)
    genetic = GeneticSettings(population=args.population, max_generations=args.generations,
                              stall_generations=args.stall_generations)
    result = run_search(evaluator, args.method, n_u=args.n_u, n_max=args.n_max,
                        beam_width=args.beam_width, seed=args.seed, genetic=genetic,
                        budget_per_n=args.budget, progress=_progress)
    report = describe_result(result, evaluator)
    report["configurations"] = args.configurations
    report["tolerance_mm"] = args.tolerance_mm
    report["missed"] = [k for k, m in enumerate(report["matches"])
                        if m.get("distance_mm", 0.0) > args.tolerance_mm]
    status = FAILED if report["missed"] or report.get("out_of_reach") else DONE
    if args.plot:
        from ..plots.design import plot_psi_against_n
        plot_psi_against_n([report], args.plot)
    if args.json:
        print_json(report)
        for warning in _warnings(report, args.tolerance_mm):   # exit 1 says why on stderr too
            print(f"muaori design: {warning}", file=sys.stderr)
        return status
    merit, unit, sign = MERIT[report["objective"]]
    print(f"{report['method']} search, objective {report['objective']}: best {report['design']} "
          f"(n = {report['n']}), {merit} = {sign * report['psi']:.4g}{unit}")
    print(f"{report['evaluations']:,} evaluations of {merit} in {report['seconds']:.2f} s\n")
    print(format_table(["n", f"{merit}{unit}", "design"],
                       [(b["n"], f"{sign * b['psi']:.4f}", b["design"]) for b in report["per_n"]]))
    print("\nconfigurations used by the best design")
    rows = []
    for k, match in enumerate(report["matches"], start=1):
        where = (f"T{k} ({', '.join(f'{v:.1f}' for v in match['target_mm'])})"
                 if "target_mm" in match else report["objective"])
        distance = f"{match['distance_mm']:.2f}" if "distance_mm" in match else "-"
        rows.append((where, match["state"], match["kind"], f"{match['pressure_kpa']:.1f}",
                     ", ".join(f"{v:.1f}" for v in match["tip_mm"]), distance))
    print(format_table(["for", "state", "kind", "p kPa", "tip mm", "distance mm"], rows))
    for warning in _warnings(report, args.tolerance_mm):
        print(warning)
    if args.plot:
        print(f"\nplot written to {args.plot}")
    return status


def _warnings(report: dict, tolerance_mm: float) -> list[str]:
    """Why the command exits 1: each target out of reach or missed by the best design."""
    lines = [f"warning: target T{index + 1} is out of reach: no actuator of up to "
             f"{max(b['n'] for b in report['per_n'])} modules gets within "
             f"{report['reach_bound_mm']:.0f} mm of the base, and it is farther"
             for index in report.get("out_of_reach", [])]
    lines += [f"warning: the best design misses T{k + 1} by "
              f"{report['matches'][k]['distance_mm']:.1f} mm (more than --tolerance-mm "
              f"{tolerance_mm:g})" for k in report["missed"]]
    return lines

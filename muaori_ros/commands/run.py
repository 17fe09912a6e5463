"""`muaori run SCENE`: run a scene's nodes in-process (simulated or real hardware), record a bag."""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from ..runner import run_scene
from ..scene import load_scene
from .common import check_option, format_table, print_json
from .help import add_verb
from .output import DONE, FAILED, INTERRUPTED, check_output_folder

# Exit status of a run that a node fault ended (2 stays for bad input, as everywhere).
RUN_FAILED = FAILED


def register(subparsers) -> None:
    parser = add_verb(subparsers, "run", help="run a scene (the whole stack in one process)",
                      doc=__doc__,
                      notes="A run that a node fault ended (a safety stop, a lost device, a "
                            "sequencer fault) exits 1; Ctrl-C ends it with 130 after every "
                            "node's shutdown, the bag complete.",
                      examples=["muaori run demo --out runs/a"])
    parser.add_argument("scene", metavar="SCENE",
                        help="scene YAML file or the name of a shipped scene (e.g. demo)")
    parser.add_argument("--out", metavar="DIR", type=Path, default=None,
                        help="output folder for the bag (default runs/<scene>-<UTC time>)")
    parser.add_argument("--duration", metavar="S", type=float, default=None,
                        help="run this long instead of the scene's duration_s")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    parser.set_defaults(func=run)


def _progress(done_s: float, total_s: float, last=[-1]) -> None:
    tenth = int(10 * done_s / total_s)
    if tenth != last[0]:
        last[0] = tenth
        print(f"muaori run: {done_s:7.1f} / {total_s:g} s", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    scene = load_scene(args.scene)
    check_option("--duration", args.duration, above=0.0)
    out = args.out or Path("runs") / f"{scene.name}-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}"
    check_output_folder(out, "--out", holds="bag")
    report = run_scene(scene, out, duration_s=args.duration, progress=_progress)
    status = RUN_FAILED if report["failed"] else INTERRUPTED if report["stopped"] == "interrupted" \
        else DONE
    if args.json:
        print_json(report)
    else:
        print_report(report)
    if status == INTERRUPTED:
        print("interrupted: every node shut down (the pump stopped) and the bag is complete",
              file=sys.stderr)
    return status


def print_report(report: dict) -> None:
    """The run's report for people: time, topics, each target as planned and reached, faults."""
    print(f"scene {report['scene']} ({report['hardware']}): {report['sim_seconds']:.1f} s of "
          f"{'simulated' if report['hardware'] == 'sim' else 'wall'} time in "
          f"{report['wall_seconds']:.1f} s, stopped by {report['stopped']}")
    print(format_table(["topic", "messages"], sorted(report["topics"].items())))
    if report.get("targets"):
        print()
        print(format_table(["target", "planned", "reached", "tip mm", "error mm", "seconds"],
                           [_target_row(t) for t in report["targets"]]))
        print("error: the believed tip to the target point (for a state goal, to the tip the "
              "planner predicted)\n")
    if report["faults"]:
        print(format_table(["t (s)", "node", "fault", "message"],
                           [(f"{f.get('t_s', 0.0):.2f}", f["node"], f["kind"], f["message"])
                            for f in report["faults"]]))
    print(f"bag: {report['bag']}")


def _target_row(target: dict) -> tuple:
    """One target of a run's tour, as planned and as reached (what the estimator believed)."""
    goal = ("(" + ", ".join(f"{v:.2f}" for v in target["target_mm"]) + ") mm"
            if target.get("target_mm") else f"state {target.get('planned_state', '-')}")
    reached = target.get("reached_state") or "not reached"
    tip = target.get("reached_tip_mm")
    error = target.get("error_mm")
    if error is None and tip is not None and target.get("predicted_tip_mm") is not None:
        error = math.dist(tip, target["predicted_tip_mm"])
    return (goal, target.get("planned_state", "-"), reached,
            "-" if tip is None else ", ".join(f"{v:.2f}" for v in tip),
            "-" if error is None else f"{error:.2f}",
            "-" if target.get("seconds") is None else f"{target['seconds']:.1f}")

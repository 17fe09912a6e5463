"""`muaori run SCENE`: run a scene's nodes in-process (simulated or real hardware), record a bag."""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from ..runner import LiveOptions, run_scene
from ..scene import load_scene, shipped_scenes, with_library
from ..errors import MuaoriError
from ..live.address import parse_address
from .common import check_option, format_table, print_json
from .help import add_verb
from .output import DONE, FAILED, INTERRUPTED, check_output_folder
from .progress import ProgressDisplay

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
                        help="scene YAML file or the name of a shipped scene: "
                             + ", ".join(shipped_scenes()))
    parser.add_argument("--out", metavar="DIR", type=Path, default=None,
                        help="output folder for the bag (default runs/<scene>-<UTC time>)")
    parser.add_argument("--library", metavar="FILE", default=None,
                        help="module library for every node of the scene, the simulator's plant "
                             "included (default: the scene's)")
    parser.add_argument("--duration", metavar="S", type=float, default=None,
                        help="run this long instead of the scene's duration_s")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    parser.add_argument("--live", metavar="HOST:PORT", nargs="?", const="", default=None,
                        help="serve the run on the Foxglove WebSocket protocol for a live view and "
                             "control (default 127.0.0.1:8765, this machine only; needs "
                             "foxglove-sdk); the run then goes on after the scene's own targets")
    parser.add_argument("--speed", metavar="X", type=float, default=None,
                        help="with --live, run a simulated scene X times as fast as the wall "
                             "clock (default 1)")
    parser.set_defaults(func=run)


class RunProgress:
    """The run's progress (runner.Progress) on the progress display: the share done of the
    end that will stop the run -- the `until` node's own measure when it has one (the
    planner's predicted seconds for the tour, the sweep's planned volume), else the scene's
    length -- on the clock it is counted in (simulated seconds on a simulated scene)."""

    def __init__(self, scene, display: ProgressDisplay):
        self.display = display
        self.clock_name = "simulated s" if scene.hardware == "sim" else "wall s"
        self.until = scene.until
        self.counted_until = False    # the until node has told its total at least once

    def __call__(self, at) -> None:
        if at.until is not None:
            self.counted_until = True
            done, total, what = at.until
            if what.startswith("s "):       # seconds: say of which clock
                what = self.clock_name + what[1:]
        elif self.until and not self.counted_until and at.elapsed_s == 0:
            # the start: the planner has not planned yet, so no total to show a share of
            self.display.update(0.0, f"starting (the {self.until} gives the total once it "
                                     f"has planned); 0 {self.clock_name} run")
            return
        else:
            done, total, what = at.elapsed_s, at.duration_s, f"{self.clock_name} of the scene's length"
        share = done / total if total > 0 else 0.0
        self.display.update(share, f"{done:.0f} of {total:.0f} {what}; "
                                   f"{at.elapsed_s:.0f} {self.clock_name} run")


def _live_options(args: argparse.Namespace, scene) -> LiveOptions | None:
    if args.live is None:
        if args.speed is not None:
            raise MuaoriError("--speed paces a live run: give it with --live")
        return None
    if args.speed is not None and scene.hardware != "sim":
        raise MuaoriError(f"--speed applies to simulated scenes; {scene.name} runs on "
                          f"{scene.hardware} hardware in real time")
    host, port = parse_address(args.live)
    return LiveOptions(host, port, 1.0 if args.speed is None else args.speed)


def run(args: argparse.Namespace) -> int:
    scene = load_scene(args.scene)
    if args.library is not None:
        from ..model.library import load_library
        load_library(args.library)          # a bad library is bad input, before the run
        scene = with_library(scene, args.library)
    check_option("--duration", args.duration, above=0.0)
    check_option("--speed", args.speed, above=0.0)
    live = _live_options(args, scene)
    out = args.out or Path("runs") / f"{scene.name}-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}"
    check_output_folder(out, "--out", holds="bag")
    display = ProgressDisplay(f"muaori run {scene.name}")
    finished = False
    try:
        report = run_scene(scene, out, duration_s=args.duration, progress=RunProgress(scene, display),
                           live=live, announce=lambda text: print(f"muaori run: {text}",
                                                                  file=sys.stderr, flush=True))
        finished = not report["failed"] and report["stopped"] != "interrupted"
    finally:
        display.close(finished)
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
        probabilities = {p.get("started_s"): p.get("probability") for p in report.get("paths") or []}
        print(format_table(["target", "planned", "believed", "tip mm", "error mm", "seconds", "outcome"],
                           [_target_row(t, probabilities.get(t.get("started_s")))
                            for t in report["targets"]]))
        print("believed: the estimator's most probable state at the leg's end (with its "
              "probability), not a measurement; tip and error are of that belief: the believed tip "
              "to the target point (for a state goal, to the tip the planner predicted); outcome: "
              "reached only if the estimator believes the planned state with at least "
              "min_success_probability and its belief carried no fault, else what stopped the leg\n")
    paths = report.get("paths") or []
    if len(paths) > len(report.get("targets") or []):   # targets from a viewer or from ROS too
        print(format_table(["path started (s)", "waypoints", "ended", "snaps", "fault", "outcome"],
                           [_path_row(p) for p in paths]))
        print("every path the sequencer ran: the scene's and those of targets sent to the graph\n")
    if report["faults"]:
        print(format_table(["t (s)", "node", "fault", "message"],
                           [(f"{f.get('t_s', 0.0):.2f}", f["node"], f["kind"], f["message"])
                            for f in report["faults"]]))
    print(f"bag: {report['bag']}")


def _path_row(path: dict) -> tuple:
    fault = path.get("fault")
    return (f"{path.get('started_s', 0.0):.1f}", path.get("waypoints", "-"), path.get("phase", "not ended"),
            f"{path.get('snaps_confirmed', 0)}/{path.get('snaps_expected', '-')}",
            fault["kind"] if fault else "-", path.get("outcome", "-"))


def _target_row(target: dict, probability: float | None = None) -> tuple:
    """One target of a run's tour, as planned and as the estimator believed it ended (with the
    belief's probability, when the sequencer's path gave it): a belief, so never called reached
    here; the outcome says whether the leg reached its state."""
    goal = ("(" + ", ".join(f"{v:.2f}" for v in target["target_mm"]) + ") mm"
            if target.get("target_mm") else f"state {target.get('planned_state', '-')}")
    believed = target.get("reached_state") or "-"
    if target.get("reached_state") and isinstance(probability, (int, float)) and math.isfinite(probability):
        believed += f" (p {probability:.2f})"
    tip = target.get("reached_tip_mm")
    error = target.get("error_mm")
    if error is None and tip is not None and target.get("predicted_tip_mm") is not None:
        error = math.dist(tip, target["predicted_tip_mm"])
    return (goal, target.get("planned_state", "-"), believed,
            "-" if tip is None else ", ".join(f"{v:.2f}" for v in tip),
            "-" if error is None else f"{error:.2f}",
            "-" if target.get("seconds") is None else f"{target['seconds']:.1f}",
            target.get("outcome", "-"))

"""`muaori plot RUN --out FILE`: pressure and state against time, tip path and targets of a run."""
from __future__ import annotations

import argparse
import math
from pathlib import Path

from ..errors import BagError
from ..io import messages, topics
from ..io.bag import is_complete, read_bag, recorded_design
from .common import print_json
from .help import add_verb
from .output import add_force_argument, check_plot_file, files_read


def register(subparsers) -> None:
    parser = add_verb(subparsers, "plot", help="plot a recorded run (a bag of `muaori run`)",
                      doc=__doc__, examples=["muaori plot runs/a --out a.pdf"])
    parser.add_argument("run", metavar="RUN", type=Path,
                        help="the run folder `muaori run --out` wrote, or its bag folder")
    parser.add_argument("--out", metavar="FILE", default=None,
                        help="figure file, .png, .pdf, .svg, ... (default RUN/run.png)")
    add_force_argument(parser)
    parser.add_argument("--json", action="store_true", help="a JSON summary of what was plotted")
    parser.set_defaults(func=run)


# A point goal counts as reached when the believed tip came this close to the tip the planner
# aimed for (`muaori plan --max-error-mm`'s default).
REACHED_MM = 5.0


def bag_folder(folder: Path) -> Path:
    """The bag of a run folder (`RUN/bag`), or RUN when it is the bag."""
    return folder / "bag" if (folder / "bag").is_dir() else folder


def read_run(folder: Path) -> dict:
    """The series a run figure needs, decoded from its bag."""
    bag = bag_folder(folder)
    if not bag.is_dir():
        raise BagError(f"{folder} holds no bag (give the folder of `muaori run --out`)")
    run = {"name": folder.name, "design": "", "pressure_t_s": [], "pressure_kpa": [], "snaps": [],
           "state_t_s": [], "state_bits": [], "state_labels": {}, "state_tips_mm": [], "tips_mm": [], "targets_mm": [],
           "plans": [], "phases": []}
    labels: dict[int, str] = {}
    for record in read_bag(bag):
        t = record.t_ns * 1e-9
        if record.topic == topics.PRESSURE.name:
            reading = messages.read_gauge_pressure(record.decode())
            if reading.valid:
                run["pressure_t_s"].append(t)
                run["pressure_kpa"].append(reading.pressure_kpa)
        elif record.topic == topics.STATE.name:
            message = record.decode()
            belief = messages.read_actuator_state(message)
            run["design"] = message.design
            labels[belief.state] = message.label
            run["state_t_s"].append(t)
            run["state_bits"].append(belief.state)
            finite = all(math.isfinite(v) for v in belief.tip_mm)
            run["state_tips_mm"].append(belief.tip_mm.tolist() if finite else None)
            if finite:
                run["tips_mm"].append(belief.tip_mm.tolist())
        elif record.topic == topics.SIM_SNAP_EVENTS.name:
            snap = messages.read_snap_event(record.decode())
            run["snaps"].append((snap.t_s, snap.pressure_kpa, snap.direction))
        elif record.topic == topics.TARGET.name:
            try:
                run["targets_mm"].append(messages.read_point_stamped(record.decode())[1].tolist())
            except messages.MessageError:
                pass   # a rejected (non-finite) target has nothing to draw
        elif record.topic == topics.SEQUENCER_STATUS.name:
            message = record.decode()
            values = {kv.key: kv.value for kv in message.values}
            phase = values.get("phase", message.message)
            if not run["phases"] or run["phases"][-1][1] != phase:
                run["phases"].append((t, phase, values.get("setpoint_kpa", "")))
        elif record.topic == topics.PLAN.name:
            message = record.decode()
            tip = messages.point_mm(message.predicted_tip)
            run["plans"].append({"t_s": t, "goal_state": message.goal_state,
                                 "goal_label": message.goal_label,
                                 "point_goal": math.isfinite(message.predicted_error),
                                 "tip_mm": tip.tolist() if all(map(math.isfinite, tip)) else None})
    run["state_labels"] = dict(sorted(labels.items()))   # only the states the run believed
    run["design"] = run["design"] or recorded_design(bag) or ""
    # a bag left open: the run was killed, and what it did after its last flush is unknown
    run["cut_short"] = not is_complete(bag)
    run["end_s"] = max([run["pressure_t_s"][-1] if run["pressure_t_s"] else 0.0,
                        run["state_t_s"][-1] if run["state_t_s"] else 0.0])
    _mark_reached(run)
    run["holds"] = hunting_holds(run["phases"])
    return run


# A set-point the sequencer approached this many times or more is a limit cycle, not a hold.
HUNTING_APPROACHES = 5


def hunting_holds(phases: list[tuple]) -> list[dict]:
    """Stretches where the sequencer went back and forth between settle and approach at one
    set-point (each re-approach a burst of the pump, the sensor showing the tube's R q with
    it): from the first settle to the last re-approach's end, the set-point and how many
    re-approaches."""
    holds: list[dict] = []
    current: dict | None = None
    for k, (t, phase, setpoint) in enumerate(phases):
        end = phases[k + 1][0] if k + 1 < len(phases) else t
        if current is not None and (setpoint != current["setpoint_kpa"]
                                    or phase not in ("approach", "settle")):
            holds.append(current)
            current = None
        if phase == "settle" and current is None:
            current = {"start_s": t, "end_s": end, "setpoint_kpa": setpoint, "approaches": 0}
        elif phase == "approach" and current is not None:
            current["approaches"] += 1
            current["end_s"] = end
    if current is not None:
        holds.append(current)
    return [hold for hold in holds if hold["approaches"] >= HUNTING_APPROACHES]


def _mark_reached(run: dict) -> None:
    """For each plan: whether the believed state reached its goal before the next plan, and
    how close the believed tip came to the tip it aimed for meanwhile."""
    ends = [p["t_s"] for p in run["plans"][1:]] + [math.inf]
    for plan, end in zip(run["plans"], ends):
        window = [k for k, t in enumerate(run["state_t_s"]) if plan["t_s"] <= t < end]
        plan["state_reached"] = any(run["state_bits"][k] == plan["goal_state"] for k in window)
        tips = [run["state_tips_mm"][k] for k in window if run["state_tips_mm"][k] is not None]
        plan["closest_mm"] = (min(math.dist(tip, plan["tip_mm"]) for tip in tips)
                              if tips and plan["tip_mm"] is not None else None)
        # a point goal is reached when the believed tip came to the tip planned for it
        plan["reached"] = plan["state_reached"] and (
            not plan["point_goal"] or plan["closest_mm"] is not None
            and plan["closest_mm"] <= REACHED_MM)
        # the last plan of a killed run: the recording ends before it could finish
        plan["cut_short"] = run.get("cut_short", False) and end == math.inf


def run(args: argparse.Namespace) -> int:
    if not args.run.is_dir():
        raise BagError(f"{args.run} is not a folder (give the folder of `muaori run --out`)")
    bag = bag_folder(args.run)
    run_folder = bag.parent if bag == args.run else args.run   # RUN may be the bag itself
    out = str(check_plot_file(args.out or run_folder / "run.png", "--out", force=args.force,
                              reads=files_read(args, bag)))
    data = read_run(args.run)
    from ..plots.run import plot_run
    plot_run(data, out)
    summary = {"figure": out, "design": data["design"], "pressure_samples": len(data["pressure_kpa"]),
               "states": len(data["state_bits"]), "snaps": len(data["snaps"]),
               "targets": len(data["targets_mm"]), "plans": len(data["plans"]),
               "plans_reached": sum(p["reached"] for p in data["plans"]),
               "seconds": (data["pressure_t_s"][-1] - data["pressure_t_s"][0]) if data["pressure_t_s"] else 0.0,
               "cut_short": data["cut_short"], "end_s": data["end_s"]}
    if args.json:
        print_json(summary)
    else:
        print(f"figure written to {out}: {summary['pressure_samples']} pressure samples, "
              f"{summary['snaps']} snaps, {summary['plans']} plans ({summary['plans_reached']} "
              f"reached their goal state), {summary['targets']} targets received over "
              f"{summary['seconds']:.1f} s")
        if data["cut_short"]:
            print(f"the run was cut short: its bag was not closed (the process was killed) and "
                  f"the recording ends at {data['end_s']:.1f} s; what the run did after that, and "
                  f"whether its last goal was reached, is unknown")
    return 0

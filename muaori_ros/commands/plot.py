"""`muaori plot RUN --out FILE`: pressure and state against time, tip path and targets of a run."""
from __future__ import annotations

import argparse
import math
from pathlib import Path

from ..errors import BagError
from ..io import messages, topics
from ..io.bag import read_bag
from .common import print_json


def register(subparsers) -> None:
    parser = subparsers.add_parser("plot", help="plot a recorded run (a bag of `muaori run`)",
                                   description=__doc__)
    parser.add_argument("run", metavar="RUN", type=Path,
                        help="the run folder `muaori run --out` wrote, or its bag folder")
    parser.add_argument("--out", metavar="FILE", default=None, help="figure file (default RUN/run.png)")
    parser.add_argument("--json", action="store_true", help="a JSON summary of what was plotted")
    parser.set_defaults(func=run)


def read_run(folder: Path) -> dict:
    """The series a run figure needs, decoded from its bag."""
    bag = folder / "bag" if (folder / "bag").is_dir() else folder
    if not bag.is_dir():
        raise BagError(f"{folder} holds no bag (give the folder of `muaori run --out`)")
    run = {"name": folder.name, "design": "", "pressure_t_s": [], "pressure_kpa": [], "snaps": [],
           "state_t_s": [], "state_bits": [], "state_labels": [], "tips_mm": [], "targets_mm": []}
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
            if all(math.isfinite(v) for v in belief.tip_mm):
                run["tips_mm"].append(belief.tip_mm.tolist())
        elif record.topic == topics.SIM_SNAP_EVENTS.name:
            snap = messages.read_snap_event(record.decode())
            run["snaps"].append((snap.t_s, snap.pressure_kpa, snap.direction))
        elif record.topic == topics.TARGET.name:
            try:
                run["targets_mm"].append(messages.read_point_stamped(record.decode())[1].tolist())
            except messages.MessageError:
                pass   # a rejected (non-finite) target has nothing to draw
        elif record.topic == topics.PLAN.name:
            tip = messages.point_mm(record.decode().predicted_tip)
            if all(math.isfinite(v) for v in tip):
                run["targets_mm"].append(tip.tolist())
    n_states = max(labels, default=0) + 1
    run["state_labels"] = [labels.get(s, str(s)) for s in range(n_states)]
    return run


def run(args: argparse.Namespace) -> int:
    data = read_run(args.run)
    out = args.out or str(args.run / "run.png")
    from ..plots.run import plot_run
    plot_run(data, out)
    summary = {"figure": out, "design": data["design"], "pressure_samples": len(data["pressure_kpa"]),
               "states": len(data["state_bits"]), "snaps": len(data["snaps"]),
               "targets": len(data["targets_mm"]),
               "seconds": (data["pressure_t_s"][-1] - data["pressure_t_s"][0]) if data["pressure_t_s"] else 0.0}
    if args.json:
        print_json(summary)
    else:
        print(f"figure written to {out}: {summary['pressure_samples']} pressure samples, "
              f"{summary['snaps']} snaps, {summary['targets']} targets over {summary['seconds']:.1f} s")
    return 0

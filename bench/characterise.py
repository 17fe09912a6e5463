"""Characterisation proved on the twin: a hidden batch of modules, characterised, then used.

1. A hidden "true" library is drawn about the shipped one (sim_driver.batch: thresholds
   within +-1.5 kPa, compliance +-20 %, volumes +-10 %, keys shifted; specimen-to-specimen
   spreads and a unit's own scatter from cycle to cycle).
2. `muaori characterise DESIGN --truth-library ...` runs on the simulator and on the serial
   twins, as a user runs it; its fits are scored against the true mean of the specimens it
   characterised (the plants' own draws): thresholds (kPa), compliance, rest volume,
   stiffening and pop volume (%). Each rig twice: with the tube's R its scene declares, and
   refitted with R estimated from each run's own log (`--tube-resistance estimate`).
   The twins run on the wall clock (2x): on a busy machine run that part on its own,
   unniced (`--part twins`); `--part sim` does the rest.
3. A tracker twin records each simulated specimen's tip (sim_driver.tracker), and
   `muaori characterise --refit ... --tip-track ...` fits the keys from it: their error
   against the truth.
4. Closed loop: for targets the true modules can reach, the planner, estimator and
   sequencer run on the specimens characterised first and on `--new-specimens` new ones of
   the batch (seeds the characterisation never saw), once with the shipped library, once with
   each characterised one (on the simulator, with its keys from tracking, and on the serial
   twins where they ran) and once with the batch's own hidden library (the best any library
   of a type's means can do: what is left is each specimen's own departure from its type):
   the true tip's error at the end of each leg (each unit's keys at its own thresholds:
   sim_driver.tracker) and the error of the planner's predicted time against the time the
   leg took and against its pumping. A specimen's cavity departs from the type's by its
   spread (3 % in compliance, one sigma), so one specimen decides nothing: the new ones are
   summarised together.

Prints the tables and writes bench/results/characterise.json.

    python bench/characterise.py                       # [3//1], 4 specimens, 3 cycles
    nice -n 10 python bench/characterise.py --part sim --specimens 6
    python bench/characterise.py --part twins --twins-specimens 2
    nice -n 10 python bench/characterise.py --part sim --twins-library /tmp/bench-.../twins/library.yaml
"""
from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.common import print_table, write_results  # noqa: E402
from muaori_ros.model.actuator import load_actuator  # noqa: E402
from muaori_ros.runner import run_scene  # noqa: E402
from sim_driver.batch import (closed_loop_scene, leg_outcome, specimen_truth, type_truth,  # noqa: E402
                              write_batch_library)
from sim_driver.parameters import PlantParameters  # noqa: E402
from sim_driver.tracker import write_tip_track  # noqa: E402

NUMBERS = ("rest_volume_ml", "compliance_ml_per_kpa", "stiffening_plus_kpa", "stiffening_minus_kpa",
           "pop_volume_ml")
TUBE_R = PlantParameters().tube_resistance_kpa_s_per_ml      # the simulator's default tube
FLOW_ML_MIN = 20.0        # the demo scene's planner and sequencer


def characterise(args: list[str]) -> dict:
    """`muaori characterise ... --json` as a user runs it; its JSON report (with `failed` and
    the reason where it did not write a library)."""
    result = subprocess.run([sys.executable, "-m", "muaori_ros.cli", "characterise", *args, "--json"],
                            capture_output=True, text=True)
    if result.returncode == 1 and result.stdout.strip():
        return json.loads(result.stdout)
    if result.returncode != 0:
        raise SystemExit(f"muaori characterise failed ({result.returncode}): {result.stderr[-2000:]}")
    return json.loads(result.stdout)


FIT_COLUMNS = [("rig", ""), ("specimens", "d"), ("p+ err kPa", "+.3f"), ("p- err kPa", "+.3f")] + \
    [(f"{n} err %", "+.2f") for n in NUMBERS] + [("p+ vs batch kPa", "+.3f"), ("p+ SE kPa", ".3f")]


def print_fits(rows: list[dict], design: str, batch_seed: int) -> None:
    print(f"\nfits against the characterised specimens' true mean ({design}, batch seed "
          f"{batch_seed}; bounds: thresholds 0.2 kPa, compliance 5 %, rest volume 2 %)")
    done = [r for r in rows if "failed" not in r]
    print_table(done, [c for c in FIT_COLUMNS if all(c[0] in r for r in done)])
    for row in rows:
        if "failed" in row:
            print(f"{row['rig']}: no library: {row['failed']}")


def fit_errors(report: dict, truth: dict[str, float], type_name: str) -> dict:
    fitted = report["types"][type_name]
    row = {"p+ err kPa": fitted["thresholds_kpa"]["plus"]["mean"] - truth["plus"],
           "p- err kPa": fitted["thresholds_kpa"]["minus"]["mean"] - truth["minus"]}
    for number in NUMBERS:
        if number in fitted["cavity"]:
            row[f"{number} err %"] = 100.0 * (fitted["cavity"][number]["value"] / truth[number] - 1.0)
    return row


def score_fits(name: str, report: dict, design: str, batch: Path, seeds: list[int]) -> dict:
    if report.get("failed"):
        return {"rig": name, "specimens": len(seeds), "failed": report["fault"]["message"]}
    truth_actuator = load_actuator(design, str(batch))
    truths = [specimen_truth(truth_actuator, seed) for seed in seeds]
    type_name = truth_actuator.module_types[0].name
    truth = type_truth(truths, truth_actuator, type_name)
    batch_type = truth_actuator.module_types[0]
    row = {"rig": name, "specimens": len(seeds), **fit_errors(report, truth, type_name),
           "p+ vs batch kPa": report["types"][type_name]["thresholds_kpa"]["plus"]["mean"] - batch_type.p_plus.mean_kpa,
           "p+ SE kPa": report["types"][type_name]["thresholds_kpa"]["plus"]["standard_error"] or math.nan}
    return row


def key_errors(report: dict, batch_actuator, type_name: str) -> list[dict]:
    keys = report["types"][type_name].get("keys", {}).get("keys", {})
    truth = batch_actuator.library.module_type(batch_actuator.module_types[0].delta_mm).keys
    prior = load_actuator(str(batch_actuator.design)).module_types[0].keys
    rows = []
    for key, fields in sorted(keys.items()):
        for field_name, summary in sorted(fields.items()):
            true_value = getattr(truth[key], field_name)
            rows.append({"key": key, "field": field_name, "true": true_value,
                         "fitted": summary["value"], "error": summary["value"] - true_value,
                         "shipped error": getattr(prior[key], field_name) - true_value})
    return rows


def closed_loop(design: str, batch: Path, library: str, target_mm, seed: int, out: Path) -> dict:
    """One leg to a target on a specimen, the nodes on `library` (sim_driver.batch)."""
    report = run_scene(closed_loop_scene(design, batch, library, target_mm, seed), out)
    return leg_outcome(report, load_actuator(design, str(batch)), target_mm, FLOW_ML_MIN, seed)


def targets_for(design: str, batch: Path, count: int, seed: int):
    """Tips the true modules reach: random states and pressures inside their thresholds."""
    truth = load_actuator(design, str(batch))
    rng = np.random.default_rng(seed)
    group = truth.diagram.groups[0]
    out = []
    for k in range(count):
        state = k % 2
        low = group.p_minus.mean_kpa + 3.0 if state else 0.5 * group.p_minus.mean_kpa
        high = 0.8 * group.p_plus.mean_kpa if not state else group.p_plus.mean_kpa
        pressure = float(rng.uniform(low * 0.9, -2.0) if state else rng.uniform(2.0, high))
        out.append(truth.pose(state, pressure).tip_mm.tolist())
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--design", default="[3//1]")
    parser.add_argument("--specimens", type=int, default=4)
    parser.add_argument("--cycles", type=int, default=3)
    parser.add_argument("--rate", type=float, default=10.0)
    parser.add_argument("--batch-seed", type=int, default=3)
    parser.add_argument("--twins-specimens", type=int, default=2)
    parser.add_argument("--twins-cycles", type=int, default=2)
    parser.add_argument("--twins-rate", type=float, default=20.0,
                        help="the twins run in real time at 2x: a faster rate keeps the bench short")
    parser.add_argument("--part", choices=("all", "sim", "twins"), default="all",
                        help="sim: the simulator's fits, keys and closed loop; twins: the serial twins' "
                             "fits only (they run on the wall clock: do not nice them on a busy machine)")
    parser.add_argument("--targets", type=int, default=4)
    parser.add_argument("--new-specimens", type=int, default=8,
                        help="closed loop: new specimens of the batch each target is driven on")
    parser.add_argument("--twins-library", default=None,
                        help="sim part: also drive the closed loop on this library characterised on the "
                             "serial twins (a --part twins run's twins/library.yaml, same --batch-seed; --part all uses its own)")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench-characterise-"))
    batch = write_batch_library(work / "batch.yaml", args.batch_seed, key_shift=(0.5, 1.5, 1.0))
    batch_actuator = load_actuator(args.design, str(batch))
    type_name = batch_actuator.module_types[0].name
    first_seed = 100 * args.batch_seed
    twins_seed = first_seed + 50      # the twins' first specimen (the simulator builds the same)
    common = [args.design, "--truth-library", str(batch), "--cycles", str(args.cycles),
              "--rate", str(args.rate)]
    fit_rows, timings = [], {}
    if args.part in ("all", "sim"):
        start = time.monotonic()
        sim = characterise(common + ["--specimens", str(args.specimens), "--seed", str(first_seed),
                                     "--out", str(work / "sim")])
        timings["simulator"] = time.monotonic() - start
        seeds = [first_seed + k for k in range(args.specimens)]
        fit_rows.append(score_fits("simulator", sim, args.design, batch, seeds))
        estimated = characterise([args.design, "--refit", str(work / "sim"), "--tube-resistance",
                                  "estimate", "--out", str(work / "sim_r_estimated")])
        fit_rows.append(score_fits("simulator, R from log", estimated, args.design, batch, seeds))
        print_fits(fit_rows, args.design, args.batch_seed)
    if args.part in ("all", "twins"):
        start = time.monotonic()
        twins = characterise([args.design, "--truth-library", str(batch), "--cycles", str(args.twins_cycles),
                              "--rate", str(args.twins_rate), "--scene", "characterise_twins",
                              "--specimens", str(args.twins_specimens), "--seed", str(twins_seed),
                              "--out", str(work / "twins")])
        timings["twins"] = time.monotonic() - start
        seeds = [twins_seed + k for k in range(args.twins_specimens)]
        fit_rows.append(score_fits("serial twins", twins, args.design, batch, seeds))
        if not twins.get("failed"):     # the same runs, R from their own logs instead
            estimated = characterise([args.design, "--refit", str(work / "twins"), "--tube-resistance",
                                      "estimate", "--out", str(work / "twins_r_estimated")])
            fit_rows.append(score_fits("twins, R from log", estimated, args.design, batch, seeds))
        print_fits(fit_rows[-2:], args.design, args.batch_seed)
    if args.part == "twins":
        path = write_results("characterise_twins", fit_rows, {"wall_seconds": timings, "work": str(work),
                                                              "arguments": vars(args)})
        print(f"\nwrote {path} (runs kept in {work})")
        return

    tracks = []
    for k in range(args.specimens):
        specimen = f"S{k + 1}"
        units = specimen_truth(batch_actuator, first_seed + k).thresholds_kpa
        tracks.append(write_tip_track(batch_actuator, work / "sim" / specimen / "bag",
                                      work / f"tip_{specimen}.csv", tube_resistance_kpa_s_per_ml=TUBE_R,
                                      unit_thresholds_kpa=units, offset_s=0.37, seed=k))
    keyed = characterise([args.design, "--refit", str(work / "sim"), "--out", str(work / "keys"),
                          *sum((["--tip-track", str(t)] for t in tracks), [])])
    key_rows = key_errors(keyed, batch_actuator, type_name)
    print("\nkeys from the tracker twin (0.1 mm, 0.1 deg noise, clock 0.37 s off): fitted against true")
    print_table(key_rows, [("key", ""), ("field", ""), ("true", ".3f"), ("fitted", ".3f"),
                           ("error", "+.3f"), ("shipped error", "+.3f")])

    libraries = {"shipped": "", "characterised": str(work / "sim" / "library.yaml"),
                 "characterised + keys": str(work / "keys" / "library.yaml"), "batch truth": str(batch)}
    twins_library = Path(args.twins_library) if args.twins_library else work / "twins" / "library.yaml"
    # Each library drives the specimen it characterised first, and a new one of the batch: the
    # simulator's S1, the twins' S1 where they ran (the simulator builds the same draw from its
    # seed), and one no characterisation saw.
    specimens = [("sim S1", first_seed)]
    if twins_library.is_file():
        libraries["characterised on twins"] = str(twins_library)
        specimens.append(("twins S1", twins_seed))
    loop_rows = []
    new = [(f"new {j + 1}", first_seed + 900 + j) for j in range(args.new_specimens)]
    for k, target in enumerate(targets_for(args.design, batch, args.targets, args.batch_seed)):
        for specimen, seed in specimens + new:
            for name, library in libraries.items():
                folder = work / f"loop_{k}_{seed}_{name.replace(' ', '_').replace('+', 'k')}"
                result = closed_loop(args.design, batch, library, target, seed, folder)
                loop_rows.append({"target": k + 1, "specimen": specimen, "library": name, **result})
    print("\nclosed loop: the true tip's error at each leg's end, and the planner's predicted time "
          "against the leg's time and against its pumping (its volume at the full rate); the "
          "characterised specimens (the new ones are in the JSON)")
    print_table([r for r in loop_rows if not r["specimen"].startswith("new")], [("target", "d"), ("specimen", ""), ("library", ""), ("reached", ""),
                            ("planned kPa", ".2f"), ("true kPa", ".2f"), ("tip error mm", ".3f"),
                            ("predicted s", ".1f"), ("took s", ".1f"), ("pumping s", ".1f"),
                            ("time error %", "+.1f"), ("pumping time error %", "+.1f")])
    summary = []
    for specimen in [name for name, _ in specimens] + [f"new ({len(new)})"]:
        for name in libraries:
            rows = [r for r in loop_rows if r["library"] == name and
                    (r["specimen"] == specimen or specimen.startswith("new") and r["specimen"].startswith("new"))]
            summary.append({"specimen": specimen, "library": name, "legs": len(rows),
                            "mean tip error mm": float(np.mean([r["tip error mm"] for r in rows])),
                            "max tip error mm": float(np.max([r["tip error mm"] for r in rows])),
                            "mean |time error| %": float(np.mean([abs(r["time error %"]) for r in rows])),
                            "mean |pumping time error| %": float(np.mean([abs(r["pumping time error %"])
                                                                          for r in rows]))})
    print()
    print_table(summary, [("specimen", ""), ("library", ""), ("legs", "d"), ("mean tip error mm", ".3f"),
                          ("max tip error mm", ".3f"), ("mean |time error| %", ".1f"),
                          ("mean |pumping time error| %", ".1f")])
    path = write_results("characterise", fit_rows, {"keys": key_rows, "closed_loop": loop_rows,
                                                     "closed_loop_summary": summary,
                                                     "wall_seconds": timings, "work": str(work),
                                                     "arguments": vars(args)})
    print(f"\nwrote {path} (runs kept in {work})")


if __name__ == "__main__":
    main()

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

One batch decides nothing: a batch whose true mean sits near the shipped library leaves a
characterisation nothing to gain and its specimens' draw something to lose. `--batch-seeds
23,31,43` runs the simulator's part on each batch (each one's JSON in
bench/results/characterise_batch<seed>.json; `--reuse` reads a batch already run with the same
settings) and prints them pooled: per batch, its distance from the shipped library and each
library's figures on the new specimens; over batches, each library's mean with its standard
error, how many batches the characterised libraries beat the shipped one on (with a sign
test), and the rank correlation of the gain with the batch's distance
(bench/results/characterise_pooled.json).

    python bench/characterise.py                       # [3//1], 4 specimens, 3 cycles
    nice -n 10 python bench/characterise.py --part sim --specimens 6
    python bench/characterise.py --part twins --twins-specimens 2
    nice -n 10 python bench/characterise.py --part sim --specimens 6 --targets 3 --batch-seeds 23,31,43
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
from scipy.stats import binomtest, spearmanr

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench.common import RESULTS, print_table, write_results  # noqa: E402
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
KEY_SHIFT = (0.5, 1.5, 1.0)  # the batch's keys: u_z mm, theta deg, phi deg (sim_driver.batch)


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


def target_configurations(truth, count: int, seed: int) -> list[tuple[int, float]]:
    """(state, pressure) pairs the true modules reach: random states, pressures inside their
    thresholds."""
    rng = np.random.default_rng(seed)
    group = truth.diagram.groups[0]
    out = []
    for k in range(count):
        state = k % 2
        low = group.p_minus.mean_kpa + 3.0 if state else 0.5 * group.p_minus.mean_kpa
        high = 0.8 * group.p_plus.mean_kpa if not state else group.p_plus.mean_kpa
        out.append((state, float(rng.uniform(low * 0.9, -2.0) if state else rng.uniform(2.0, high))))
    return out


def targets_for(design: str, batch: Path, count: int, seed: int):
    """Tips the true modules reach (target_configurations)."""
    truth = load_actuator(design, str(batch))
    return [truth.pose(state, pressure).tip_mm.tolist()
            for state, pressure in target_configurations(truth, count, seed)]


def run_batch(args, batch_seed: int, work: Path) -> dict:
    """One batch: its fits, keys and closed loop (what `--part` asks for); the results document."""
    batch = write_batch_library(work / "batch.yaml", batch_seed, key_shift=KEY_SHIFT)
    batch_actuator = load_actuator(args.design, str(batch))
    type_name = batch_actuator.module_types[0].name
    first_seed = 100 * batch_seed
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
        print_fits(fit_rows, args.design, batch_seed)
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
        print_fits(fit_rows[-2:], args.design, batch_seed)
    document = {"fits": fit_rows, "wall_seconds": timings, "work": str(work), "batch_seed": batch_seed}
    if args.part == "twins":
        return document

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
    # Each library drives the specimen it characterised first, and new ones of the batch: the
    # simulator's S1, the twins' S1 where they ran (the simulator builds the same draw from its
    # seed), and ones no characterisation saw.
    specimens = [("sim S1", first_seed)]
    if twins_library.is_file():
        libraries["characterised on twins"] = str(twins_library)
        specimens.append(("twins S1", twins_seed))
    loop_rows = []
    new = [(f"new {j + 1}", first_seed + 900 + j) for j in range(args.new_specimens)]
    for k, target in enumerate(targets_for(args.design, batch, args.targets, batch_seed)):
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
    return {**document, "keys": key_rows, "closed_loop": loop_rows, "closed_loop_summary": summary}


# What a library of a type's means can gain depends on how far the batch sits from the library
# it replaces: the pooled comparison puts each batch's distance beside its figures.
POOLED_LIBRARIES = ("shipped", "characterised", "characterised + keys", "batch truth")
COMPARED_ARGUMENTS = ("design", "specimens", "cycles", "rate", "targets", "new_specimens")
FIT_KEYS = ("p+ err kPa", "p- err kPa", "rest_volume_ml err %", "compliance_ml_per_kpa err %", "pop_volume_ml err %")


def batch_distance(design: str, batch_seed: int, specimens: int, targets: int) -> dict:
    """How far the batch's true mean sits from the shipped library (its type's thresholds, kPa;
    compliance and rest volume, %; its keys' largest shift; and the shipped library's tip at the
    targets' true states and pressures off the batch's, mm), and how far the mean of the
    specimens characterised sits from the batch's (their draw's luck: what a library of their
    means carries)."""
    shipped = load_actuator(design).module_types[0]
    with tempfile.TemporaryDirectory() as folder:
        batch_path = write_batch_library(Path(folder) / "batch.yaml", batch_seed, key_shift=KEY_SHIFT)
        batch_actuator = load_actuator(design, str(batch_path))
        batch = batch_actuator.module_types[0]
        seeds = [100 * batch_seed + k for k in range(specimens)]
        drawn = type_truth([specimen_truth(batch_actuator, s) for s in seeds], batch_actuator, batch.name)
        shipped_actuator = load_actuator(design)
        tip_offsets = [np.linalg.norm(shipped_actuator.pose(state, pressure).tip_mm - batch_actuator.pose(state, pressure).tip_mm)
                       for state, pressure in target_configurations(batch_actuator, targets, batch_seed)]
    return {"batch": batch_seed,
            "p+ vs shipped kPa": batch.p_plus.mean_kpa - shipped.p_plus.mean_kpa,
            "p- vs shipped kPa": batch.p_minus.mean_kpa - shipped.p_minus.mean_kpa,
            "compliance vs shipped %": 100.0 * (batch.cavity.compliance_ml_per_kpa / shipped.cavity.compliance_ml_per_kpa - 1.0),
            "rest volume vs shipped %": 100.0 * (batch.cavity.rest_volume_ml / shipped.cavity.rest_volume_ml - 1.0),
            "keys max |theta| shift deg": max(abs(batch.keys[k].theta_deg - shipped.keys[k].theta_deg) for k in batch.keys),
            "shipped tip offset mm": float(np.mean(tip_offsets)),
            "specimens' compliance vs batch %": 100.0 * (drawn["compliance_ml_per_kpa"] / batch.cavity.compliance_ml_per_kpa - 1.0)}


def new_specimen_means(document: dict) -> dict[str, tuple[float, float]]:
    """Per library: (mean tip error mm, mean |pumping time error| %) over the new specimens' legs."""
    out = {}
    for name in POOLED_LIBRARIES:
        rows = [r for r in document["closed_loop"] if r["library"] == name and r["specimen"].startswith("new")]
        out[name] = (float(np.mean([r["tip error mm"] for r in rows])),
                     float(np.mean([abs(r["pumping time error %"]) for r in rows])))
    return out


def sign_test(wins: int, n: int) -> float:
    """Two-sided sign test: the chance of a split at least this uneven if either library were as
    likely to win a batch."""
    return float(binomtest(wins, n, 0.5).pvalue) if n else math.nan


def pool(design: str, documents: list[dict], specimens: int, targets: int) -> dict:
    """Per batch and pooled over batches: the new specimens' figures for every library, the
    batch's distance from the shipped library, and how often characterising beat shipping.
    A batch is the unit (its legs share one library): pooled means and their standard errors
    are over batches."""
    per_batch = []
    for document in documents:
        row = batch_distance(design, document["batch_seed"], specimens, targets)
        fits = next(r for r in document["rows" if "rows" in document else "fits"] if r["rig"] == "simulator")
        row.update({f"fit {k}": fits[k] for k in FIT_KEYS if k in fits})
        for name, (tip, pumping) in new_specimen_means(document).items():
            row[f"{name} tip mm"], row[f"{name} |pump| %"] = tip, pumping
        for name in ("characterised", "characterised + keys"):
            row[f"{name} tip gain mm"] = row["shipped tip mm"] - row[f"{name} tip mm"]
            row[f"{name} |pump| gain %"] = row["shipped |pump| %"] - row[f"{name} |pump| %"]
        per_batch.append(row)
    pooled = []
    for name in POOLED_LIBRARIES:
        tips = np.array([r[f"{name} tip mm"] for r in per_batch])
        pumping = np.array([r[f"{name} |pump| %"] for r in per_batch])
        line = {"library": name, "batches": len(per_batch),
                "tip mm": float(tips.mean()), "tip SE": float(tips.std(ddof=1) / math.sqrt(len(tips))) if len(tips) > 1 else math.nan,
                "|pump| %": float(pumping.mean()),
                "|pump| SE": float(pumping.std(ddof=1) / math.sqrt(len(pumping))) if len(pumping) > 1 else math.nan}
        if name != "shipped":
            for column, key in (("tip", "tip mm"), ("pump", "|pump| %")):
                gains = np.array([r[f"shipped {key}"] - r[f"{name} {key}"] for r in per_batch])
                wins = int(np.sum(gains > 0))
                line[f"beats shipped on {column}"] = f"{wins}/{len(gains)}"
                line[f"{column} sign-test p"] = sign_test(wins, len(gains))
                line[f"{column} gain"] = float(gains.mean())
                line[f"{column} gain SE"] = float(gains.std(ddof=1) / math.sqrt(len(gains))) if len(gains) > 1 else math.nan
        pooled.append(line)
    # Does the gain grow with the distance? Rank correlation over batches.
    distance = {"pump": np.abs([r["compliance vs shipped %"] for r in per_batch]),
                "tip": np.array([r["shipped tip offset mm"] for r in per_batch])}
    trend = {}
    if len(per_batch) > 2:
        for name in ("characterised", "characterised + keys"):
            for column, key in (("tip", "tip gain mm"), ("pump", "|pump| gain %")):
                rho, p = spearmanr(distance[column], [r[f"{name} {key}"] for r in per_batch])
                trend[f"{name}: {column} gain vs distance"] = {"spearman rho": float(rho), "p": float(p)}
    return {"per_batch": per_batch, "pooled": pooled, "gain_vs_distance": trend}


def print_pooled(result: dict, design: str) -> None:
    per_batch = sorted(result["per_batch"], key=lambda r: abs(r["compliance vs shipped %"]))
    print(f"\nper batch ({design}; the new specimens' legs), by the batch's compliance off the shipped one:")
    print_table(per_batch, [("batch", "d"), ("compliance vs shipped %", "+.1f"), ("specimens' compliance vs batch %", "+.1f"),
                            ("p+ vs shipped kPa", "+.2f"), ("p- vs shipped kPa", "+.2f"),
                            ("keys max |theta| shift deg", ".2f"), ("shipped tip offset mm", ".3f")])
    print("\nthe simulator's fits against the characterised specimens' true mean (bounds: 0.2 kPa, "
          "compliance 5 %, rest volume 2 %):")
    print_table(per_batch, [("batch", "d")] + [(f"fit {k}", "+.3f" if "kPa" in k else "+.2f") for k in FIT_KEYS])
    print("\nthe mean true tip error (mm) and |pumping time error| (%) over the new specimens' legs:")
    print_table([{"batch": r["batch"], **{n: f"{r[f'{n} tip mm']:.3f} mm, {r[f'{n} |pump| %']:.1f} %"
                                          for n in POOLED_LIBRARIES}} for r in per_batch],
                [("batch", "d")] + [(n, "") for n in POOLED_LIBRARIES])
    print("\npooled over batches (mean of the batches' means, standard error over batches; gain = "
          "shipped's error less this library's; sign test over batches):")
    print_table(result["pooled"], [("library", ""), ("batches", "d"), ("tip mm", ".3f"), ("tip SE", ".3f"),
                                   ("|pump| %", ".2f"), ("|pump| SE", ".2f")])
    compared = [r for r in result["pooled"] if r["library"] != "shipped"]
    print()
    print_table(compared, [("library", ""), ("beats shipped on tip", ""), ("tip gain", "+.3f"), ("tip gain SE", ".3f"),
                           ("tip sign-test p", ".3f"), ("beats shipped on pump", ""), ("pump gain", "+.2f"),
                           ("pump gain SE", ".2f"), ("pump sign-test p", ".3f")])
    for name, figures in result["gain_vs_distance"].items():
        print(f"{name} (distance: |compliance| off shipped for pump, the shipped tip offset for tip): "
              f"Spearman rho {figures['spearman rho']:+.2f}, p {figures['p']:.2f}")


def reusable(path: Path, args) -> dict | None:
    """A batch's results from an earlier run with the same settings (to pool without rerunning)."""
    if not path.is_file():
        return None
    document = json.loads(path.read_text())
    earlier = document.get("arguments", {})
    if any(earlier.get(k) != getattr(args, k) for k in COMPARED_ARGUMENTS) or "closed_loop" not in document:
        return None
    document.setdefault("batch_seed", earlier.get("batch_seed"))
    return document


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--design", default="[3//1]")
    parser.add_argument("--specimens", type=int, default=4)
    parser.add_argument("--cycles", type=int, default=3)
    parser.add_argument("--rate", type=float, default=10.0)
    parser.add_argument("--batch-seed", type=int, default=3)
    parser.add_argument("--batch-seeds", default=None,
                        help="comma-separated: run each batch (--part sim), write each one's JSON "
                             "(characterise_batch<seed>.json) and print the table pooled over them "
                             "(characterise_pooled.json)")
    parser.add_argument("--reuse", action="store_true",
                        help="with --batch-seeds: a batch whose JSON holds a run with the same settings is "
                             "read, not rerun")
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
    if args.batch_seeds is None:
        work = Path(tempfile.mkdtemp(prefix="bench-characterise-"))
        document = run_batch(args, args.batch_seed, work)
        name = "characterise_twins" if args.part == "twins" else "characterise"
        path = write_results(name, document.pop("fits"), {**document, "arguments": vars(args)})
        print(f"\nwrote {path} (runs kept in {work})")
        return
    try:
        seeds = [int(s) for s in args.batch_seeds.split(",") if s.strip()]
    except ValueError:
        parser.error(f"--batch-seeds {args.batch_seeds!r}: expected comma-separated integers")
    if args.part != "sim" or args.twins_library or not seeds:
        parser.error("--batch-seeds pools the simulator's closed loop: give --part sim, no "
                     "--twins-library, and at least one seed")
    documents = []
    for seed in seeds:
        path = RESULTS / f"characterise_batch{seed}.json"
        document = reusable(path, args) if args.reuse else None
        if document is None:
            print(f"\n=== batch {seed} ===", flush=True)
            work = Path(tempfile.mkdtemp(prefix=f"bench-characterise-{seed}-"))
            document = run_batch(args, seed, work)
            arguments = {**vars(args), "batch_seed": seed}
            write_results(path.stem, document["fits"], {**{k: v for k, v in document.items() if k != "fits"},
                                                        "arguments": arguments})
            document["arguments"] = arguments
        else:
            print(f"\nbatch {seed}: read from {path}")
        documents.append(document)
    result = pool(args.design, documents, args.specimens, args.targets)
    print_pooled(result, args.design)
    path = write_results("characterise_pooled", result["pooled"],
                         {"per_batch": result["per_batch"], "gain_vs_distance": result["gain_vs_distance"],
                          "batches": {d["batch_seed"]: d["work"] for d in documents}, "arguments": vars(args)})
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()

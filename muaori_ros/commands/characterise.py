"""`muaori characterise DESIGN --out DIR`: characterise a lab's own modules into a module library.

Runs the characterisation protocol on each specimen in turn (the simulator by default; the
serial twins or real hardware with `--scene`): the specimen is filled (if mounted dry), then
inflated until the estimator confirms every expected outward snap, on by `--margin-kpa`,
reversed and deflated past every inward snap, `--cycles` times at `--rate`, never past the
library's structural limits or the pump's and sensor's ranges. Each specimen's run is its own
bag under DIR. Then it fits, per module type and from every specimen and cycle, the snap
thresholds (mean, spread between and within specimens, standard error) and the cavity's
pressure-volume curve (rest volume, compliance, stiffening, pop volume), tube-corrected as
`muaori replay` is, and from tip-tracking CSVs (`--tip-track`) the key configurations A-F.
It writes DIR/library.yaml (`source: measured`, with provenance) and the figure as
DIR/characterisation.png and .svg, and prints the numbers.
"""
from __future__ import annotations

import argparse
import getpass
import math
import shlex
import sys
from pathlib import Path

from ..errors import MuaoriError
from .common import add_design_arguments, actuator_from_args, check_option, format_table, print_json
from .help import add_verb
from .output import DONE, FAILED, INTERRUPTED, check_output_file, check_output_folder

LIBRARY = "library.yaml"
FIGURES = ("characterisation.png", "characterisation.svg")
DEFAULT_SCENE = "characterise"


def register(subparsers) -> None:
    parser = add_verb(
        subparsers, "characterise", help="characterise printed modules into a module library",
        doc=__doc__,
        notes="A DIR that holds a library already is refused, and so is a specimen folder holding a "
              "bag; a protocol that meets a limit before a snap ends safely (pump stopped, pressure "
              "back towards 0), is reported, and exits 1 without a library. On real hardware the "
              "operator is asked to mount each specimen (Enter).",
        examples=["muaori characterise '[3//1]' --specimens 3 --cycles 3 --out char/d3",
                  "muaori characterise '[3//1]' --truth-library lab_truth.yaml --out char/sim",
                  "muaori characterise '[3//1]' --scene characterise_twins --specimens 1 --out char/twins",
                  "muaori characterise '[3//1]' --scene hardware --operator ana --out char/lab"])
    add_design_arguments(parser)
    parser.add_argument("--scene", metavar="SCENE", default=DEFAULT_SCENE,
                        help="scene to run each specimen on (a name or a YAML file): the simulator "
                             f"('{DEFAULT_SCENE}'), the serial twins ('characterise_twins') or a "
                             "hardware scene with pump and pressure_sensor nodes ('hardware'); an "
                             "estimator is added where it has none, its own sweep is left out")
    parser.add_argument("--specimens", metavar="N", type=int, default=None,
                        help="specimens to characterise, one after another (default 3, as the "
                             "paper tested; or as many as --specimen-ids names)")
    parser.add_argument("--specimen-ids", metavar="ID,ID,...", default=None,
                        help="a name per specimen (default S1, S2, ...)")
    parser.add_argument("--cycles", metavar="K", type=int, default=3, help="inflate-deflate cycles per specimen")
    parser.add_argument("--rate", metavar="ML_MIN", type=float, default=10.0,
                        help="pump rate, mL/min (the paper's: 10)")
    parser.add_argument("--margin-kpa", metavar="KPA", type=float, default=3.0,
                        help="go this far past the last snap of each sweep before reversing")
    parser.add_argument("--fill", choices=("pump", "prefilled"), default="pump",
                        help="pump: specimens are mounted dry and filled by the pump, which measures "
                             "their rest volume; prefilled: mounted full of water (rest volume not measured)")
    parser.add_argument("--out", metavar="DIR", type=Path, required=True,
                        help="folder for the library, the figure and one bag per specimen")
    parser.add_argument("--truth-library", metavar="FILE", default=None,
                        help="on the simulator or the twins: the modules it builds (each specimen "
                             "drawn from them with their spreads), standing in for the printed ones "
                             "(default: the library given to --library)")
    parser.add_argument("--seed", metavar="N", type=int, default=None,
                        help="simulator: the first specimen's draw (the next ones count up; default "
                             "the scene's seed)")
    parser.add_argument("--tip-track", metavar="CSV", action="append", default=[],
                        help="tip-tracking CSV of a specimen (t_s,x_mm,y_mm,z_mm[,qw,qx,qy,qz]), one "
                             "per specimen in order: fits the key configurations A-F")
    parser.add_argument("--refit", metavar="RUNS", type=Path, default=None,
                        help="run nothing: fit the specimens' runs already in folder RUNS (a DIR of "
                             "an earlier characterisation), e.g. with tip tracks recorded since")
    parser.add_argument("--tube-resistance", metavar="KPA_PER_ML_MIN", type=_resistance, default=None,
                        help="the rig's tube resistance R, the sensor's offset per unit of flow, that "
                             "the fits correct with, or 'estimate': from each run's pump starts, "
                             "stops and reversals (default: the scene's estimator's, else estimated)")
    parser.add_argument("--operator", metavar="NAME", default=None,
                        help="who characterised the modules (default: the login name)")
    parser.add_argument("--rig-note", metavar="TEXT", default=None,
                        help="anything about the rig the provenance should say (pump model, syringe, ...)")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    parser.set_defaults(func=run)


def _resistance(text: str) -> float:
    """A resistance in kPa per mL/min, or 'estimate' (NaN: estimate it from the log)."""
    if text.strip().lower() == "estimate":
        return math.nan
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'estimate', got {text!r}") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text!r}")
    return value


def _specimen_ids(args: argparse.Namespace) -> tuple[str, ...]:
    if args.specimen_ids is None:
        count = 3 if args.specimens is None else args.specimens
        check_option("--specimens", count, at_least=1, at_most=100)
        return tuple(f"S{k + 1}" for k in range(count))
    ids = tuple(part.strip() for part in args.specimen_ids.split(","))
    if args.specimens is not None and len(ids) != args.specimens:
        raise MuaoriError(f"--specimen-ids names {len(ids)} specimens, --specimens says {args.specimens}")
    bad = [i for i in ids if not i or "/" in i or i.startswith(".")]
    if bad or len(set(ids)) != len(ids):
        raise MuaoriError(f"--specimen-ids {args.specimen_ids!r}: give distinct names, no '/', "
                          "none empty or starting with '.'")
    return ids


def _check_arguments(args: argparse.Namespace) -> None:
    check_option("--cycles", args.cycles, at_least=1, at_most=100)
    check_option("--rate", args.rate, above=0.0)
    check_option("--margin-kpa", args.margin_kpa, above=0.0, at_most=20.0)
    check_output_folder(args.out, "--out", holds=LIBRARY)
    for name in FIGURES:
        if (args.out / name).exists():
            raise MuaoriError(f"--out {args.out} already holds {name!r}; choose another folder")


def run(args: argparse.Namespace) -> int:
    from ..characterise.session import (Operator, SessionSettings, check_folders, check_scene,
                                        run_session)
    from ..scene import load_scene
    _check_arguments(args)
    ids = _specimen_ids(args)
    actuator = actuator_from_args(args)
    if args.truth_library:
        from ..model.library import load_library
        load_library(args.truth_library)          # a bad truth library is bad input, now
    scene = load_scene(args.scene)
    settings = SessionSettings(design=str(actuator.design), specimen_ids=ids, cycles=args.cycles,
                               rate_ml_min=args.rate, margin_kpa=args.margin_kpa, fill=args.fill,
                               prior_library=str(actuator.library.path or ""),
                               truth_library=args.truth_library or "", seed=args.seed)
    operator = Operator(scene.hardware)
    if args.refit is not None:
        runs_dir = args.refit
        ids = _refit_ids(runs_dir, args)
    if len(args.tip_track) > len(ids):
        raise MuaoriError(f"{len(args.tip_track)} --tip-track files for {len(ids)} specimens")
    for track in args.tip_track:
        if not Path(track).is_file():
            # said before the runs, not after them (the runs are kept; a track recorded
            # since is fitted with --refit)
            raise MuaoriError(f"--tip-track {track}: no such file (a track recorded after the "
                              f"runs is fitted with --refit DIR --tip-track CSV)")
    if args.refit is None:
        check_scene(scene, settings, actuator)
        check_folders(args.out, ids)
        _require_figures()
        args.out.mkdir(parents=True, exist_ok=True)
        try:
            runs = run_session(scene, settings, actuator, args.out, operator)
        except KeyboardInterrupt:
            print("muaori characterise: interrupted: the pump stopped; what ran is kept under "
                  f"{args.out}", file=sys.stderr)
            return INTERRUPTED
        failed = [r for r in runs if r.failed]
        if failed:
            return _report_failure(args, actuator, runs, failed[0])
        runs_dir = args.out
    return _fit_and_write(args, actuator, scene, settings, runs_dir, ids, operator)


def _refit_ids(runs_dir: Path, args: argparse.Namespace) -> tuple[str, ...]:
    from ..characterise.specimen_log import PROTOCOL_RECORD
    if not runs_dir.is_dir():
        raise MuaoriError(f"--refit {runs_dir} is not a folder")
    found = tuple(sorted(p.parent.name for p in runs_dir.glob(f"*/{PROTOCOL_RECORD}")))
    if not found:
        raise MuaoriError(f"--refit {runs_dir}: no specimen folder with a {PROTOCOL_RECORD} and a bag")
    if args.specimen_ids is not None:
        wanted = _specimen_ids(args)
        missing = [i for i in wanted if i not in found]
        if missing:
            raise MuaoriError(f"--refit {runs_dir}: no run of specimen {missing[0]}")
        return wanted
    return found


def _require_figures() -> None:
    from ..plots import pyplot
    pyplot()      # matplotlib missing: say so before the runs, not after


def _report_failure(args, actuator, runs, failed) -> int:
    protocol = failed.protocol
    fault = protocol.get("fault") or {
        "kind": "not_finished",
        "message": f"the run stopped ({failed.report.get('stopped', '')}) before the protocol "
                   f"finished (it was {protocol.get('phase', 'not started')})"}
    report = {"design": str(actuator.design), "failed": True, "library": None,
              "specimens": [_run_summary(r) for r in runs],
              "fault": {"specimen": failed.specimen, **fault}}
    if args.json:
        print_json(report)
    else:
        print(f"specimen {failed.specimen}: {fault['message']}")
        print(f"the run ended safely; no library written; the bags are under {args.out}")
    return FAILED


def _run_summary(run) -> dict:
    protocol = run.protocol
    return {"id": run.specimen, "bag": str(run.folder / "bag"), "outcome": protocol.get("outcome"),
            "legs": len(protocol.get("legs", [])), "rest_volume_pumped_ml": protocol.get("rest_volume_ml"),
            "notes": protocol.get("notes", [])}


def _fit_and_write(args, actuator, scene, settings, runs_dir: Path, ids, operator) -> int:
    from ..characterise.fits import fit_curves, fit_types, stack_rest_volume_ml
    from ..characterise.figure import table_rows, write_figure
    from ..characterise.key_poses import fit_keys, read_tip_track, specimen_thresholds, summarise_keys
    from ..characterise.measured_library import (measured_library_data, provenance_record,
                                                 write_measured_library)
    from ..characterise.session import describe_rig
    from ..characterise.specimen_log import read_specimen
    _require_figures()
    try:
        tracks = [read_tip_track(path) for path in args.tip_track]
    except MuaoriError as exc:
        if args.refit is not None:
            raise
        raise MuaoriError(f"{exc}; the runs are kept: fit them with --refit {runs_dir}") from None
    operator.say(f"fitting {len(ids)} specimen{'s' if len(ids) > 1 else ''}")
    logs = [read_specimen(actuator, specimen, runs_dir / specimen, args.tube_resistance) for specimen in ids]
    curves = fit_curves(actuator, logs)
    fits = fit_types(actuator, logs, curves)
    if tracks:
        thresholds = {name: (fit.thresholds["plus"].mean_kpa, fit.thresholds["minus"].mean_kpa)
                      for name, fit in fits.items() if {"plus", "minus"} <= set(fit.thresholds)}
        key_fits = [fit_keys(actuator, log, track, specimen_thresholds(actuator, log, thresholds))
                    for log, track in zip(logs, tracks)]
        for name, fit in fits.items():
            fit.keys = summarise_keys(key_fits, name)
            _clip_bends(fit, actuator.library.theta_max_deg)
    rests = [stack_rest_volume_ml(actuator, curve) for curve in curves]
    specimens = [_specimen_record(log, runs_dir, args.out) for log in logs]
    # the rig the runs were made on (a refit's runs say so in their record)
    rig = dict(logs[0].protocol.get("rig") or describe_rig(scene))
    if args.rig_note:
        rig["note"] = args.rig_note
    provenance = provenance_record(
        design=str(actuator.design), type_names=list(fits), specimens=specimens, cycles=args.cycles,
        rate_ml_min=args.rate, margin_kpa=args.margin_kpa, rig=rig, prior=actuator.library,
        operator=args.operator or _login(), command=shlex.join(["muaori", *sys.argv[1:]]),
        tip_tracks=[str(Path(p).resolve()) for p in args.tip_track])
    data = measured_library_data(actuator.library, fits, provenance)
    args.out.mkdir(parents=True, exist_ok=True)
    library_path = write_measured_library(data, args.out / LIBRARY)
    figures = [args.out / name for name in FIGURES]
    write_figure(logs, rests, fits, f"{actuator.design}: {len(logs)} specimen"
                 f"{'s' if len(logs) > 1 else ''} x {args.cycles} cycles", figures)
    report = {"design": str(actuator.design), "failed": False, "library": str(library_path),
              "figures": [str(p) for p in figures], "specimens": specimens,
              "types": {name: fit.as_dict() for name, fit in fits.items()},
              "notes": sorted({note for log in logs for note in log.notes})}
    if args.json:
        print_json(report)
    else:
        _print_report(report, fits, table_rows(fits))
    return DONE


def _clip_bends(fit, theta_max: float) -> None:
    """A fitted bend a hair outside [0, theta_max] (noise) is the bound: the library's rule."""
    for key, fields in fit.keys["keys"].items():
        summary = fields.get("theta_deg")
        if summary is not None and not 0.0 <= summary.value <= theta_max:
            from dataclasses import replace
            fields["theta_deg"] = replace(summary, value=min(max(summary.value, 0.0), theta_max))


def _specimen_record(log, runs_dir: Path, out: Path) -> dict:
    config = log.config
    bag = Path(log.bag)
    try:
        shown = str(bag.resolve().relative_to(out.resolve()))
    except ValueError:
        shown = str(bag.resolve())
    return {"id": log.specimen, "bag": shown,
            "cycles": max([leg["cycle"] for leg in log.protocol.get("legs", [])] + [0]),
            "fill": log.protocol.get("fill"), "outcome": log.protocol.get("outcome"),
            "snaps": len(log.events),
            "tube_resistance_kpa_per_ml_min": round(config.tube_resistance_kpa_per_ml_min, 5),
            "tube_resistance_source": _resistance_source(log),
            "tube_resistance_estimated_kpa_per_ml_min": None if log.tube_estimate is None
            else round(log.tube_estimate.resistance_kpa_per_ml_min, 5),
            "tube_tau_s": round(config.tube_tau_s, 5),
            "noise_kpa": None if log.noise_kpa is None else round(float(log.noise_kpa), 4)}


def _resistance_source(log) -> str:
    estimate = log.tube_estimate
    if estimate is not None and log.config.tube_resistance_kpa_per_ml_min == estimate.resistance_kpa_per_ml_min:
        return f"estimated from {estimate.n_changes} rate changes"
    declared = (log.protocol.get("tube") or {}).get("source")
    return "given (--tube-resistance)" if declared is None or log.config.tube_resistance_kpa_per_ml_min != \
        (log.protocol.get("tube") or {}).get("resistance_kpa_per_ml_min") else f"declared by {declared}"


def _login() -> str:
    try:
        return getpass.getuser()
    except Exception:   # noqa: BLE001 - no login name in this environment
        return "unknown"


def _print_report(report: dict, fits, rows) -> None:
    print(f"design {report['design']}: {len(report['specimens'])} specimens")
    print(format_table(["specimen", "cycles", "snaps", "R kPa/(mL/min)", "R from", "R estimated",
                        "tau s", "outcome"],
                       [(s["id"], s["cycles"], s["snaps"], f"{s['tube_resistance_kpa_per_ml_min']:.4f}",
                         s["tube_resistance_source"],
                         "-" if s["tube_resistance_estimated_kpa_per_ml_min"] is None
                         else f"{s['tube_resistance_estimated_kpa_per_ml_min']:.4f}",
                         f"{s['tube_tau_s']:.3f}", s["outcome"]) for s in report["specimens"]]))
    print()
    headers = ["fitted (mean ± standard error)"] + [("K" if n == "K" else f"Delta {n} mm") for n in fits]
    print(format_table(headers, rows))
    for name, fit in fits.items():
        if not fit.rest_measured:
            print(f"Delta {name}: rest volume not measured (prefilled specimens): the prior library's kept")

        if fit.keys:
            print(f"Delta {name}: keys fitted from tip tracking: "
                  + ", ".join(f"{k} {', '.join(sorted(v))}" for k, v in fit.keys["keys"].items())
                  + (f"; kept from the prior: {', '.join(fit.keys['not_fitted'])}" if fit.keys["not_fitted"] else ""))
            for specimen, residual in fit.keys["residual_mm"].items():
                print(f"  {specimen}: tip residual (mm) " + ", ".join(f"{k} {v:.2f}" for k, v in residual.items()))
    if any(fit.joint for fit in fits.values()):
        print("the stack shows only the sum of its types' curves: fitted jointly (one scale per "
              "number for all types, their ratios the prior library's; a pop volume per group)")
    for note in report["notes"]:
        print(f"note: {note}")
    print(f"\nlibrary written to {report['library']}")
    print("figure: " + ", ".join(report["figures"]))

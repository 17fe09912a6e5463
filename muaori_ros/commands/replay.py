"""`muaori replay LOG --design DESIGN`: run the state estimator offline over a pump log.

Detects snaps in the pressure and pumped-volume streams, attributes each to a group, tracks
the belief over states and fits each group's thresholds from what it saw. The log is a CSV
pump log (`t_s,volume_ml,pressure_kpa`); rows that are malformed, NaN, duplicated, out of
order or cut off are reported and skipped.
"""
from __future__ import annotations

import argparse
import logging
import sys
from contextlib import contextmanager
from pathlib import Path

from ..estimation.calibration import write_calibrated_library
from ..estimation.replay import DEFAULT_FALSE_ALARMS_PER_HOUR, ReplayResult, replay_many
from ..errors import MuaoriError
from ..io.pump_log import PumpLogColumns, read_pump_bag, read_pump_log
from .common import actuator_from_args, check_option, format_table, print_json
from .help import add_verb
from .output import add_force_argument, check_output_file, check_plot_file, files_read

PUMP_LOG_LOGGER = "muaori_ros.io.pump_log"
BAG_LOGGER = "muaori_ros.io.bag"        # a bag cut off: the pump log reports it as a problem
# Kinds of skipped rows as a person reads them (io.pump_log's LogProblem.kind).
PROBLEM_KINDS = {"malformed": "malformed", "non_finite": "NaN or infinite", "truncated": "cut off",
                 "out_of_range": "outside the sensor's range or a syringe's volume",
                 "duplicate": "duplicated time", "out_of_order": "time out of order"}
SHOWN_SPANS = 5   # line spans printed per kind of problem; --json lists every one


def register(subparsers) -> None:
    parser = add_verb(subparsers, "replay", help="run the state estimator over a logged sweep",
                      doc=__doc__,
                      notes="--write-library never replaces the library given to --library "
                            "(nor any other file read), and an existing file only with --force.",
                      examples=["muaori replay run.csv --design paper_3unit --plot pv.png",
                                "muaori replay logs/ --design paper_3unit --write-library "
                                "my_modules.yaml"])
    parser.add_argument("log", metavar="LOG", nargs="+",
                        help="CSV pump log, a folder of them, or a rosbag2 bag directory "
                             "(/muaori/pressure and /muaori/pump/status); several logs are "
                             "replayed one by one and calibrated together")
    parser.add_argument("--design", metavar="DESIGN", default=None,
                        help="design text such as '[2//3;4//6]', a design file or a shipped name; "
                             "a bag records its design: it may be left out, and a bag of another "
                             "design is refused (default: the bag's; required for a CSV log)")
    parser.add_argument("--library", metavar="FILE", default=None,
                        help="module library YAML (default: the shipped config/modules.yaml)")
    parser.add_argument("--columns", metavar="T,V,P", type=_triple, default=("t_s", "volume_ml",
                                                                               "pressure_kpa"),
                        help="CSV: names of the time, pumped volume and pressure columns "
                             "(default t_s,volume_ml,pressure_kpa)")
    parser.add_argument("--units", metavar="T,V,P", type=_triple, default=("s", "ml", "kpa"),
                        help="CSV: their units (default s,ml,kpa; also ms, ul, pa, psi, ...)")
    parser.add_argument("--tube-resistance", metavar="KPA_PER_ML_MIN", type=float, default=None,
                        help="sensor offset per unit of flow, R (default: estimated from the "
                             "log's pump rate changes)")
    parser.add_argument("--tube-tau-ms", metavar="MS", type=float, default=None,
                        help="tube time constant R C (default: estimated from the relaxation "
                             "after the log's rate changes)")
    parser.add_argument("--noise-kpa", metavar="KPA", type=float, default=None,
                        help="sensor noise, one sigma, > 0 (default: estimated from the log)")
    parser.add_argument("--false-alarms-per-hour", metavar="RATE", type=float,
                        default=DEFAULT_FALSE_ALARMS_PER_HOUR,
                        help="the snap test's false-alarm rate per hour of log, > 0 (sets its "
                             f"threshold; default {DEFAULT_FALSE_ALARMS_PER_HOUR:g})")
    parser.add_argument("--initial-state", metavar="BITS", default=None,
                        help="state at the start of the log, e.g. 000 (default: all in); "
                             "'unknown' for a uniform belief")
    parser.add_argument("--write-library", metavar="FILE",
                        help="write a module library with the fitted thresholds (source: calibrated)")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    parser.add_argument("--plot", metavar="FILE",
                        help="pressure against volume, snaps marked (.png, .pdf, .svg, ...)")
    add_force_argument(parser)
    parser.set_defaults(func=run)


def _triple(text: str) -> tuple[str, str, str]:
    names = tuple(part.strip() for part in text.split(","))
    if len(names) != 3 or not all(names):
        raise argparse.ArgumentTypeError(f"expected three comma-separated names T,V,P, got {text!r}")
    return names


def report_of(result: ReplayResult) -> dict:
    """Everything `muaori replay` reports for one log, as plain data."""
    estimator = result.estimator
    diagram = estimator.actuator.diagram
    states, partial = estimator.belief.state_probabilities()
    log = result.log
    config = result.config
    tube = {"resistance_kpa_per_ml_min": config.tube_resistance_kpa_per_ml_min,
            "tau_s": config.tube_tau_s, "guard_samples": config.guard,
            "flow_source": result.flow_source, "resistance_source": "given"}
    if result.tube is not None:
        tube.update({"estimated_from_rate_changes": result.tube.n_changes,
                     "estimated_by": result.tube.method,
                     "estimated_resistance_kpa_per_ml_min": result.tube.resistance_kpa_per_ml_min,
                     "estimated_spread_kpa_per_ml_min": result.tube.spread_kpa_per_ml_min,
                     "estimated_standard_error_kpa_per_ml_min":
                         result.tube.standard_error_kpa_per_ml_min,
                     "estimated_tau_s": result.tube.tau_s})
        if config.tube_resistance_kpa_per_ml_min == result.tube.resistance_kpa_per_ml_min:
            tube["resistance_source"] = "estimated"
    elif config.tube_resistance_kpa_per_ml_min == 0.0:
        tube["resistance_source"] = "none (assumed 0)"
    if result.tube is not None and config.tube_tau_s == result.tube.tau_s:
        tube["tau_source"] = "estimated"
    else:
        tube["tau_source"] = "given" if config.tube_tau_s > 0 else "none (assumed 0)"
    counts = estimator.belief.most_probable_counts()
    return {
        "log": {"path": log.origin, "samples": len(log), "skipped_rows": log.skipped_rows,
                "before_first_status": log.before_first_status,
                "problem_counts": log.problem_counts(),
                "problems": [{"line": p.line, "kind": p.kind, "message": p.message}
                             for p in log.problems],
                "gaps": [{"start_s": a, "end_s": b} for a, b in log.gaps]},
        "design": str(estimator.actuator.design),
        "tube": tube,
        "noise_kpa": estimator.detector.noise_kpa,
        "false_alarms_per_hour": config.false_alarms_per_hour,
        "threshold_z": estimator.detector.threshold_z(),
        "problems": [p.as_dict() for p in estimator.problems],
        "events": [e.as_dict(diagram) for e in estimator.events],
        "final_state": diagram.label(estimator.state),
        "belief": {diagram.label(s): float(p) for s, p in enumerate(states)},
        "partial_probability": partial,
        "final_units_out": {str(g.delta_mm): {"out": c, "of": g.n_units}
                            for g, c in zip(estimator.belief.groups, counts)},
        "faults": list(estimator.belief.faults),
        "thresholds": {str(delta): {"plus_kpa": sides["plus"].as_dict(),
                                    "minus_kpa": sides["minus"].as_dict()}
                       for delta, sides in result.thresholds.items()},
    }


def combined_report(reports: list[dict], fitted) -> dict:
    """One log: its report. Several: the last log's state, every log's events (with the index
    of their log), the thresholds fitted from all of them, and a summary per log."""
    report = dict(reports[-1])
    report["log"] = reports[0]["log"]
    report["events"] = [{**event, "log": i} for i, r in enumerate(reports) for event in r["events"]]
    report["faults"] = [fault for r in reports for fault in r["faults"]]
    report["logs"] = [{**r["log"], "final_state": r["final_state"], "events": len(r["events"]),
                       "tube": r["tube"], "noise_kpa": r["noise_kpa"]} for r in reports]
    report["thresholds"] = {str(delta): {"plus_kpa": sides["plus"].as_dict(),
                                         "minus_kpa": sides["minus"].as_dict()}
                            for delta, sides in fitted.items()}
    return report


def log_paths(given: list[str]) -> list[str]:
    """The logs to replay: files and bags as given, a folder of CSV logs as its CSV files."""
    paths = []
    for path in given:
        folder = Path(path)
        if not folder.is_dir():
            paths.append(path)
            continue
        from ..io.bag import looks_like_bag   # rosbags, ~0.2 s: imported for a folder only
        if looks_like_bag(folder):
            paths.append(path)
            continue
        csvs = sorted(str(p) for p in folder.glob("*.csv"))
        if not csvs:
            raise MuaoriError(f"{path} is not a rosbag2 bag (no metadata.yaml / .mcap) and holds "
                              f"no .csv pump log; pass the CSV files or a bag")
        print(f"muaori replay: {path} is a folder of {len(csvs)} CSV logs", file=sys.stderr)
        paths += csvs
    return paths


@contextmanager
def _problems_reported_by_us():
    """The reader logs each skipped row and gap as a warning (what the replay node's log
    shows); this command reports them in its own output, once, so it quiets that logger
    (-v shows its messages again)."""
    loggers = [logging.getLogger(name) for name in (PUMP_LOG_LOGGER, BAG_LOGGER)]
    previous = [logger.level for logger in loggers]
    for logger in loggers:
        if logger.getEffectiveLevel() >= logging.WARNING:
            logger.setLevel(logging.ERROR)
    try:
        yield
    finally:
        for logger, level in zip(loggers, previous):
            logger.setLevel(level)


def _read(path: str, args: argparse.Namespace):
    with _problems_reported_by_us():
        if Path(path).is_dir():
            pump_log = read_pump_bag(path)
        else:
            pump_log = read_pump_log(path, PumpLogColumns(*args.columns, *args.units))
    unusable = pump_log.unusable_reason()
    if unusable:
        raise MuaoriError(f"{path} is not a log to replay: {unusable}")
    # progress only: the rows skipped are listed once, in the report
    print(f"muaori replay: {len(pump_log)} samples from {path}", file=sys.stderr)
    return pump_log


def design_for(given: str | None, paths: list[str]) -> str:
    """The design to replay with: --design, checked against the design every bag records,
    or, left out, the bags' own design. A mismatch is refused with both named."""
    from ..model.actuator import load_actuator

    def text(spec: str) -> str:
        return str(load_actuator(spec).design)

    bags = [path for path in paths if Path(path).is_dir()]
    if bags:   # rosbags, ~0.2 s to import: only when there is a bag to read
        from ..io.bag import recorded_design
    recorded = {path: recorded_design(path) for path in bags}
    wanted = text(given) if given is not None else None
    for path, spec in recorded.items():
        if spec is None:
            continue
        if wanted is None:
            wanted, given = text(spec), spec
        elif text(spec) != wanted:
            raise MuaoriError(f"bag {path} was recorded with design {text(spec)}"
                              + (f" ({spec})" if text(spec) != spec else "")
                              + f", not {wanted}: give its design (or leave --design out)")
    if given is None:
        without = [p for p in paths if recorded.get(p) is None]
        raise MuaoriError(f"{without[0]} records no design: give --design DESIGN")
    return given


def run(args: argparse.Namespace) -> int:
    paths = log_paths(args.log)
    args.design = design_for(args.design, paths)
    actuator = actuator_from_args(args)
    if args.initial_state is None:
        initial = 0
    elif args.initial_state.strip().lower() == "unknown":
        initial = None
    else:
        initial = actuator.diagram.parse_state(args.initial_state)
    check_option("--tube-tau-ms", args.tube_tau_ms, at_least=0.0)
    check_option("--tube-resistance", args.tube_resistance, at_least=0.0)
    check_option("--noise-kpa", args.noise_kpa, above=0.0)
    check_option("--false-alarms-per-hour", args.false_alarms_per_hour, above=0.0)
    reads = files_read(args, *paths)
    check_output_file(args.write_library, "--write-library", force=args.force, reads=reads)
    check_plot_file(args.plot, "--plot", force=args.force, reads=reads)
    if args.write_library and args.plot and Path(args.write_library) == Path(args.plot):
        raise MuaoriError("--write-library and --plot name the same file")
    pump_logs = [_read(path, args) for path in paths]
    tau_s = None if args.tube_tau_ms is None else args.tube_tau_ms / 1000.0
    results, fitted = replay_many(actuator, pump_logs, resistance_kpa_per_ml_min=args.tube_resistance,
                                  tube_tau_s=tau_s, initial_state=initial, noise_kpa=args.noise_kpa,
                                  false_alarms_per_hour=args.false_alarms_per_hour)
    reports = [report_of(r) for r in results]
    report = combined_report(reports, fitted)
    if args.write_library:
        path = write_calibrated_library(actuator.library, fitted, args.write_library)
        report["library_written"] = str(path)
    if args.plot:
        from ..plots.replay import plot_replay
        plot_replay([(Path(log.origin).name, log.t_s, log.volume_ml, log.pressure_kpa)
                     for log in pump_logs],
                    report["events"], args.plot,
                    title=f"{report['design']}: {len(report['events'])} snaps in "
                          f"{_count(len(pump_logs), 'log')}")
    if args.json:
        print_json(report)
        return 0
    for k, one in enumerate(reports):
        if len(reports) > 1:
            print(f"=== log {k + 1} of {len(reports)}")
        _print_log_report(one)
        print()
    _print_thresholds(report, len(reports))
    return 0


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "s")


def _line_ranges(lines: list[int], shown: int = SHOWN_SPANS) -> str:
    """[52, 53, 54, 60] -> '52-54, 60'; past `shown` spans, how many lines more."""
    spans: list[list[int]] = []
    for line in sorted(lines):
        if spans and line == spans[-1][1] + 1:
            spans[-1][1] = line
        else:
            spans.append([line, line])
    text = ", ".join(f"{a}-{b}" if b > a else f"{a}" for a, b in spans[:shown])
    rest = sum(b - a + 1 for a, b in spans[shown:])
    return text + (f" and {rest:,} more (--json lists them all)" if rest else "")


def problem_summary(problems: list[dict], max_gaps: int = 5) -> list[str]:
    """Skipped rows once each, as one line per kind with their line numbers; gaps listed."""
    lines = []
    for kind, text in PROBLEM_KINDS.items():
        rows = [p["line"] for p in problems if p["kind"] == kind]
        if rows:
            lines.append(f"skipped {_count(len(rows), 'row')} {text}: line"
                         f"{'s' if len(rows) > 1 else ''} {_line_ranges(rows)}")
    other = [p for p in problems if p["kind"] not in PROBLEM_KINDS and p["kind"] != "gap"]
    lines += [p["message"] for p in other]
    gaps = [p["message"] for p in problems if p["kind"] == "gap"]
    lines += gaps[:max_gaps]
    if len(gaps) > max_gaps:
        lines.append(f"... and {len(gaps) - max_gaps} more gaps")
    return lines


def _print_log_report(report: dict) -> None:
    log = report["log"]
    print(f"log {log['path']}: {_count(log['samples'], 'sample')}, "
          f"{_count(log['skipped_rows'], 'bad row')} skipped"
          + (f", {_count(log['before_first_status'], 'reading')} before the first pump status "
             f"left out" if log["before_first_status"] else ""))
    for line in problem_summary(log["problems"]):
        print(f"  {line}")
    tube = report["tube"]
    used = tube.get("estimated_from_rate_changes", 0)
    if tube.get("estimated_by") == "reversals":
        basis = f"{used} {'pump reversal' if used == 1 else 'pump reversals'} (count crossings either side)"
    else:
        basis = f"{used} " + ("pump start, stop or rate change" if used == 1
                              else "pump starts, stops or rate changes")
    if tube["resistance_source"] == "estimated":
        r_source = (f"estimated from {basis}, +- {tube['estimated_standard_error_kpa_per_ml_min']:.4f}"
                    f"; pump rate from the "
                    f"{'pump status' if tube['flow_source'] == 'pump status' else 'volume column'}")
    else:
        r_source = tube["resistance_source"]
    noise = report["noise_kpa"]
    print(f"design {report['design']}; tube R = {tube['resistance_kpa_per_ml_min']:.4f} kPa per "
          f"mL/min ({r_source}), tau = {1000 * tube['tau_s']:.1f} ms ({tube['tau_source']}); "
          + (f"noise {noise:.3f} kPa" if noise is not None else "noise not known (too few samples)")
          + f"; snap test z > {report['threshold_z']:.2f} ({report['false_alarms_per_hour']:g} "
            f"false alarms per hour)")
    for problem in report["problems"]:
        if problem["kind"] != "gap":      # the reader's lines above name the gaps
            print(f"  log problem ({problem['kind']}): {problem['message']}")
    if report["events"]:
        print("\nsnaps")
        print(format_table(["t s", "dir", "kPa", "after kPa", "V mL", "Delta mm", "units", "p group",
                            "confidence", "state", "p state"],
                           [(_when(e), e["direction"], f"{e['pressure_kpa']:.2f}",
                             f"{e['pressure_after_kpa']:.2f}", f"{e['volume_ml']:.2f}",
                             e["group_delta_mm"] if e["group_delta_mm"] is not None else "-",
                             _units(e), f"{e['group_probability']:.3f}",
                             f"{e['confidence']:.3f}", e["state_after"],
                             f"{e['state_probability']:.3f}") for e in report["events"]]))
        if any(e["earliest_t_s"] is not None for e in report["events"]):
            print("a-b: a snap somewhere in that interval (in a gap, or not observed: the belief "
                  "says it happened where the readings did not show it); its pressure is not "
                  "used for calibration")
        if any(e["units_in_hindsight"] == 0 for e in report["events"]):
            print("units 0: in hindsight most probably not a snap (the other events account for "
                  "its group's units)")
    else:
        print("\nno snaps detected")
    print(f"\nfinal state {report['final_state']} (p = {report['belief'][report['final_state']]:.3f}"
          f", partial {report['partial_probability']:.3f})")
    for fault in report["faults"]:
        print(f"fault: {fault}")


def _when(event: dict) -> str:
    """An event's time, or its interval where the readings do not show when it happened."""
    if event["earliest_t_s"] is None:
        return f"{event['t_s']:.3f}"
    return f"{event['earliest_t_s']:.1f}-{event['t_s']:.1f}" + ("" if event["observed"] else " unobserved")


def _units(event: dict):
    """An event's units as the whole log has them (its live count where they differ)."""
    live, hindsight = event["units"], event["units_in_hindsight"]
    return live if hindsight is None or hindsight == live else f"{hindsight} (live {live})"


def _print_thresholds(report: dict, n_logs: int) -> None:
    print("thresholds seen (kPa)" + (f", from all {n_logs} logs" if n_logs > 1 else ""))
    rows = []
    for delta, sides in report["thresholds"].items():
        for side in ("plus_kpa", "minus_kpa"):
            t = sides[side]
            se = t.get("standard_error")
            rows.append((delta, side[:-4], "-" if t["mean"] is None else f"{t['mean']:.2f}",
                         "-" if t["std"] is None else f"{t['std']:.2f}", t["n"],
                         "-" if se is None else f"{se:.2f}", "yes" if t.get("written") else "no"))
    print(format_table(["Delta mm", "side", "mean", "std", "n", "std error", "written"], rows))
    print("written: whether --write-library takes the fit (at least 3 snaps, standard error of "
          "the mean within 0.5 kPa)")
    if report.get("library_written"):
        print(f"\ncalibrated library written to {report['library_written']}")

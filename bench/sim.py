"""Work against precision of the plant's engines on stiff and extreme scenes.

Every case runs the same pressure cycle (inflate to PMAX, deflate to PMIN, back to 0 at the
sensor) with piecewise-linear cavity curves, so the exact piecewise engine is the reference
(closed form, about 1e-13). Other engines: quasi-static (closed form on the slow manifold),
and scipy's Radau, BDF, LSODA and explicit RK45 and DOP853 over a tolerance sweep. The
stiff edges are cases too: a node of 1e-9 mL/kPa (R C = 6 ns) and one of 1e-12 mL/kPa
behind 1e-6 kPa s/mL (R C = 1e-18 s, below the float spacing of the run's time). Errors:
whether the snap sequence is identical, the max snap-time error, the max error of a phase's
end (the pressure-triggered reversals), the volume balance, and the max sensor-pressure
error on the sensor's sample grid and at 1, 3 and 10 tube time constants after each snap
(where the relaxation is). Work: minimum wall time over repeats after a warm-up, one thread,
with step and right-hand-side counts. The explicit methods run with a budget of right-hand-
side evaluations per segment; on stiff scenes they exhaust it and are reported as failed,
with the one line the simulator gives: that is the result. Any other exception is a bug and
stops the bench.

Usage: python bench/sim.py [--quick]   (table on stdout, bench/results/sim.json and
                                        bench/results/sim_work_precision.png)
       python bench/sim.py --markdown  (the last run's JSON as the table in docs/numerics.md)
"""
import argparse
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from bench.common import RESULTS, print_table, write_results  # noqa: E402
from muaori_ros.model.actuator import Actuator  # noqa: E402
from muaori_ros.model.design import parse_design  # noqa: E402
from muaori_ros.model.library import load_library  # noqa: E402
from sim_driver.cavity import piecewise_linear_library  # noqa: E402
from sim_driver.cycle import default_cycle_kpa, run_cycle  # noqa: E402
from sim_driver.parameters import PlantParameters, water_compliance  # noqa: E402
from sim_driver.plant import Plant  # noqa: E402
from muaori_ros.errors import SimulationError  # noqa: E402

FIFTEEN = "[" + ";".join(["2//1", "3\\\\4", "4//2", "K//", "3//6"] * 3) + "]"
TWELVE = "[" + ";".join(["2//1", "3\\\\4", "4//2", "K//"] * 3) + "]"
RIGID = {"node_compliance_ml_per_kpa": water_compliance(2.0)}        # R C about 6 us
SYRINGE = {"syringe_capacity_ml": 2000.0, "syringe_fill_ml": 1000.0}
EQUAL = ((26.0, -21.0),) * 4

# name, design, rate mL/min, plant options, cycle (PMAX, PMIN) or None for the default
CASES = [
    ("rigid water, 10 mL/min", "[2//3;4//6]", 10.0, RIGID, None),
    ("soft tube, 10 mL/min", "[2//3;4//6]", 10.0, {}, None),
    ("rigid, very slow 0.001 mL/min", "[3//1]", 0.001, RIGID, (30.0, -25.0)),
    ("soft, very fast 100 mL/min, n=15", FIFTEEN, 100.0, {}, None),
    ("rigid, n=15, 10 mL/min", FIFTEEN, 10.0, RIGID, None),
    ("equal thresholds x4, soft", "[3//1;3//2;3//3;3//4]", 10.0, {"thresholds_kpa": EQUAL},
     (30.0, -25.0)),
    ("thresholds hit exactly, rigid", "[3//1;3//2;3//3;3//4]", 10.0,
     dict(RIGID, thresholds_kpa=EQUAL, sensor_position="cavity"), (26.0, -21.0)),
    # The shipped smooth (tanh) curves: no closed form, so the reference is LSODA at rtol
    # 1e-12, checked against Radau at 1e-12 (row "Radau 1e-12 vs reference").
    ("soft tube, tanh curves", "[2//3;4//6]", 10.0, {"curves": "tanh"}, None),
    ("rigid, tanh curves", "[2//3;4//6]", 10.0, dict(RIGID, curves="tanh"), None),
    ("stiff edge: node 1e-9 mL/kPa", "[2//3;4//6]", 10.0,
     {"node_compliance_ml_per_kpa": 1e-9}, None),
    ("stiff edge: 1e-12 mL/kPa, R 1e-6", "[2//3;4//6]", 10.0,
     {"node_compliance_ml_per_kpa": 1e-12, "tube_resistance_kpa_s_per_ml": 1e-6}, None),
]
TOLERANCES = (1e-4, 1e-6, 1e-8)
EXPLICIT_BUDGET = 100_000
METHODS = ("Radau", "BDF", "LSODA", "RK45", "DOP853")


def timed(function, min_total_s=0.3, max_repeats=5):
    """(result, minimum wall time): warm-up run, then repeats while cheap."""
    start = time.perf_counter()
    result = function()
    first = time.perf_counter() - start
    best, spent = first, first
    for _ in range(max_repeats):
        if spent > min_total_s:
            break
        start = time.perf_counter()
        result = function()
        elapsed = time.perf_counter() - start
        best, spent = min(best, elapsed), spent + elapsed
    return result, best


def simulate(actuator, options, rate, cycle, times=None):
    plant = Plant(actuator, PlantParameters(**options), seed=1)
    if times is not None:
        plant.start_recording(times_s=times)
    result = run_cycle(plant, cycle[0], cycle[1], rate)
    trace = plant.recording() if times is not None else None
    return plant, result, trace


def sample_times(duration, snaps, tau, count=4000):
    # Not the final instant: there the run stops, and a stop a few ms later reads R Q more
    # (that timing is the reversal error column).
    grid = np.linspace(0.0, duration, count + 1)[:-1]
    after = [s.t_s + k * tau for s in snaps for k in (1.0, 3.0, 10.0)]
    return grid, np.array(sorted(after))


def errors(reference, candidate, grid_count):
    ref_plant, ref_result, ref_trace = reference
    plant, result, trace = candidate
    same = ([(s.unit, s.direction) for s in ref_result.snaps]
            == [(s.unit, s.direction) for s in result.snaps])
    t_err = (max(abs(a.t_s - b.t_s) for a, b in zip(ref_result.snaps, result.snaps))
             if same and result.snaps else (0.0 if same else math.nan))
    n = min(len(trace["t_s"]), len(ref_trace["t_s"]))
    diff = np.abs(trace["sensor_pressure_kpa"][:n] - ref_trace["sensor_pressure_kpa"][:n])
    is_grid = ref_trace["is_grid"][:n]
    reversal = max(abs(a.t_end_s - b.t_end_s) for a, b in zip(ref_result.phases, result.phases))
    return {"events_match": same, "snap_time_err_s": t_err, "reversal_err_s": reversal,
            "volume_balance_ml": abs(plant.volume_balance_error_ml),
            "p_err_grid_kpa": float(np.max(diff[is_grid])) if is_grid.any() else math.nan,
            "p_err_transient_kpa": float(np.max(diff[~is_grid])) if (~is_grid).any() else 0.0,
            "complete": n == len(ref_trace["t_s"])}


def run_case(name, design, rate, extra, cycle, library, tolerances, methods):
    extra = dict(extra)
    smooth = extra.pop("curves", "piecewise_linear") == "tanh"
    actuator = Actuator(parse_design(design), load_library() if smooth else library)
    cycle = cycle or default_cycle_kpa(actuator)
    base = dict(SYRINGE, **extra)
    exact_options = (dict(base, mode="dynamic", method="LSODA", rtol=1e-12, atol_kpa=1e-11)
                     if smooth else dict(base, mode="dynamic", method="exact"))
    plant, result, _ = simulate(actuator, exact_options, rate, cycle)
    tau = plant.parameters.tube_time_constant_s
    grid, after = sample_times(plant.t_s, result.snaps, tau)
    times = np.concatenate([grid, after])
    order = np.argsort(times, kind="stable")
    times, is_grid = times[order], np.concatenate([np.ones(len(grid), bool),
                                                   np.zeros(len(after), bool)])[order]
    reference, ref_wall = timed(lambda: simulate(actuator, exact_options, rate, cycle, times))
    reference[2]["is_grid"] = is_grid
    sim_seconds = reference[0].t_s
    rows = []

    def row(method, tol, outcome, wall, plant=None, errs=None):
        rows.append({"case": name, "method": method, "rtol": tol, "outcome": outcome,
                     "wall_s": wall, "sim_s": sim_seconds,
                     "sim_per_wall": sim_seconds / wall if wall else math.nan,
                     "steps": plant.stats["steps"] if plant else -1,
                     "rhs": plant.stats["rhs_evaluations"] if plant else -1,
                     "tau_s": tau, **(errs or {"events_match": False, "snap_time_err_s": math.nan,
                                               "reversal_err_s": math.nan,
                                               "volume_balance_ml": math.nan,
                                               "p_err_grid_kpa": math.nan,
                                               "p_err_transient_kpa": math.nan})})

    if smooth:
        row("LSODA", 1e-12, "reference", ref_wall, reference[0],
            errors(reference, reference, len(grid)))
        check_options = dict(exact_options, method="Radau")
        check, wall = timed(lambda: simulate(actuator, check_options, rate, cycle, times))
        row("Radau", 1e-12, "ok (vs reference)", wall, check[0],
            errors(reference, check, len(grid)))
    else:
        row("exact", math.nan, "ok", ref_wall, reference[0],
            errors(reference, reference, len(grid)))
    quasi, wall = timed(lambda: simulate(actuator, dict(base, mode="quasi-static"), rate, cycle,
                                         times))
    row("quasi-static", math.nan, "ok", wall, quasi[0], errors(reference, quasi, len(grid)))
    for method in methods:
        for tol in tolerances:
            options = dict(base, mode="dynamic", method=method, rtol=tol, atol_kpa=tol * 10.0)
            if method in ("RK45", "DOP853"):
                options["max_rhs_evaluations"] = EXPLICIT_BUDGET
            start = time.perf_counter()
            try:
                candidate, wall = timed(lambda: simulate(actuator, options, rate, cycle, times),
                                        min_total_s=1.0)
            except SimulationError as exc:
                assert "\n" not in str(exc), f"a failure in more than one line: {exc!r}"
                outcome = ("failed: > %d RHS evaluations in one segment" % EXPLICIT_BUDGET
                           if "right-hand-side" in str(exc) else f"failed: {str(exc)[:60]}")
                row(method, tol, outcome, time.perf_counter() - start)
                rows[-1]["message"] = str(exc)
                continue
            row(method, tol, "ok", wall, candidate[0], errors(reference, candidate, len(grid)))
    return rows


def throughput(library):
    """A whole 12-module cycle at 10 mL/min with 100 Hz recording; wall time per 10 sim min."""
    high, low = default_cycle_kpa(Actuator(parse_design(TWELVE), library))
    rows = []
    for label, lib, options in (("quasi-static, tanh curves", load_library(),
                                 {"mode": "quasi-static"}),
                                ("quasi-static, piecewise-linear", library,
                                 {"mode": "quasi-static"}),
                                ("exact dynamic, piecewise-linear", library,
                                 {"mode": "dynamic", "method": "exact"})):
        actuator = Actuator(parse_design(TWELVE), lib)

        def whole_cycle():
            plant = Plant(actuator, PlantParameters(**SYRINGE, **options), seed=1)
            plant.start_recording(0.01)
            run_cycle(plant, high, low, 10.0)
            return plant
        plant, wall = timed(whole_cycle)
        rows.append({"scene": label, "sim_s": plant.t_s, "wall_s": wall,
                     "sim_per_wall": plant.t_s / wall, "samples": len(plant.recording()["t_s"]),
                     "wall_per_10_sim_min_s": wall * 600.0 / plant.t_s,
                     "snaps": len(plant.snaps)})
    return rows


def plot(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    cases = list(dict.fromkeys(r["case"] for r in rows))
    columns = 4
    fig, axes = plt.subplots(math.ceil(len(cases) / columns), columns,
                             figsize=(4.2 * columns, 3.6 * math.ceil(len(cases) / columns)),
                             squeeze=False)
    markers = {"exact": "*", "quasi-static": "s", "Radau": "o", "BDF": "^", "LSODA": "D",
               "RK45": "x", "DOP853": "+"}
    colours = dict(zip(markers, ("C0", "C1", "C2", "C3", "C4", "C5", "C6")))
    for ax, case in zip(axes.flat, cases):
        for method in markers:
            mine = [r for r in rows if r["case"] == case and r["method"] == method]
            ok = sorted((r for r in mine if r["outcome"].startswith("ok")),
                        key=lambda r: -r["rtol"] if r["rtol"] == r["rtol"] else 0.0)
            if ok:
                err = [max(r["p_err_grid_kpa"], 1e-14) for r in ok]
                ax.loglog(err, [r["wall_s"] for r in ok], marker=markers[method],
                          color=colours[method], label=method)
            failed = [r for r in mine if r["outcome"].startswith("failed")]
            if failed:
                ax.scatter([1e2] * len(failed), [r["wall_s"] for r in failed], marker="x",
                           color="red", label="failed (plotted at 1e2 kPa)")
        ax.set_title(case, fontsize=9)
        ax.set_xlabel("max sensor error on grid (kPa)")
        ax.set_ylabel("wall time (s)")
        ax.grid(True, which="both", alpha=0.3)
    for ax in list(axes.flat)[len(cases):]:
        ax.axis("off")
    handles = {}
    for ax in axes.flat:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(label, handle)
    fig.legend(handles.values(), handles.keys(), loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def markdown(path: Path) -> None:
    """The work-precision table of docs/numerics.md from a run's JSON: exact and quasi-static,
    the implicit methods at the loosest and tightest tolerance, the explicit ones at the
    tightest; then the whole-cycle throughput."""
    import json
    document = json.loads(path.read_text())
    rows = document["rows"]
    tolerances = sorted({r["rtol"] for r in rows} & set(TOLERANCES))
    tightest, loosest = (tolerances[0], tolerances[-1]) if tolerances else (None, None)
    order = ("exact", "quasi-static") + METHODS
    cases = list(dict.fromkeys(r["case"] for r in rows))

    def shown(row):
        if row["method"] in ("exact", "quasi-static"):
            return True
        return row["rtol"] in ((tightest, loosest) if row["method"] in ("Radau", "BDF", "LSODA")
                               else (tightest,))
    rows = sorted(filter(shown, rows), key=lambda r: (cases.index(r["case"]),
                                                      order.index(r["method"]), -(r["rtol"] or 0)))

    def cell(row, key, spec):
        return format(row[key], spec) if row["outcome"].startswith("ok") else "—"
    print("| case | engine | rtol | outcome | snap time err (s) | phase end err (s) "
          "| volume balance (mL) | sensor err on grid (kPa) | wall (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for row in rows:
        outcome = row["outcome"].replace("RHS evaluations in one segment", "RHS in a segment")
        outcome = outcome.replace("> 100000 ", "> 1e5 ")
        rtol = "—" if row["rtol"] != row["rtol"] else format(row["rtol"], ".0e")
        print(f"| {row['case']} | {row['method']} | {rtol} | {outcome} "
              f"| {cell(row, 'snap_time_err_s', '.1e')} | {cell(row, 'reversal_err_s', '.1e')} "
              f"| {cell(row, 'volume_balance_ml', '.1e')} | {cell(row, 'p_err_grid_kpa', '.1e')} "
              f"| {row['wall_s']:.3f} |")
    print()
    for scene in document.get("throughput", []):
        print(f"- {scene['scene']}: {scene['sim_s']:.0f} s simulated in {scene['wall_s']:.3g} s "
              f"of wall ({scene['sim_per_wall']:.2g} times real time), {scene['snaps']} snaps")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="three cases (rigid, soft, the stiffest edge), one tolerance")
    parser.add_argument("--markdown", action="store_true",
                        help="print the last run's results (bench/results/sim.json) as the "
                             "table of docs/numerics.md, without running anything")
    args = parser.parse_args()
    if args.markdown:
        markdown(RESULTS / "sim.json")
        return
    library = piecewise_linear_library(load_library())
    cases = CASES[:2] + CASES[-1:] if args.quick else CASES
    tolerances = TOLERANCES[1:2] if args.quick else TOLERANCES
    rows = []
    for case in cases:
        print(f"case: {case[0]}", file=sys.stderr)
        rows.extend(run_case(*case, library, tolerances, METHODS))
    print_table(rows, [("case", ""), ("method", ""), ("rtol", ".0e"), ("outcome", ""),
                       ("events_match", ""), ("snap_time_err_s", ".2e"), ("reversal_err_s", ".2e"),
                       ("volume_balance_ml", ".1e"), ("p_err_grid_kpa", ".2e"),
                       ("p_err_transient_kpa", ".2e"), ("wall_s", ".4f"), ("sim_per_wall", ".3g"),
                       ("steps", "d"), ("rhs", "d")])
    speed = throughput(library)
    print()
    print_table(speed, [("scene", ""), ("sim_s", ".1f"), ("wall_s", ".4f"),
                        ("sim_per_wall", ".3g"), ("wall_per_10_sim_min_s", ".4f"),
                        ("samples", "d"), ("snaps", "d")])
    RESULTS.mkdir(exist_ok=True)
    figure = RESULTS / "sim_work_precision.png"
    plot(rows, figure)
    path = write_results("sim", rows, {"throughput": speed, "plot": str(figure),
                                       "reference": "exact piecewise engine"})
    print(f"results: {path}, plot: {figure}")


if __name__ == "__main__":
    main()

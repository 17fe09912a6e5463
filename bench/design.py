"""Inverse design: Psi reached against wall time for every search, the paper's greedy run
against the paper's 850 s x 24 cores, and the paper's Figs. S18/S19 at reduced size.

Usage: OMP_NUM_THREADS=1 python bench/design.py [--quick]
(prints tables, writes bench/results/design.json and design_*.png)

Target sets. The paper's target coordinates are not in its text, so the "paper-like" sets are
ours: (a) two targets of small height and radius, each a few mm off a configuration tip of the
paper's 3-module design [4\\2;3//6;4\\2] (its T1: above p+_4 then down to p-_3; its T2:
further down to p-_4); (b) three higher, wider targets off vacuum configurations of a 12-module
design with K, 2, 3 and 4 mm modules (the paper's 12-unit design is only in its figure).
Random sets follow our reading of Fig. S18: uniform in a cube of side n h / 2 centred on the
axis at height n h / 2, with n the longest actuator searched (15).
"""
import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from bench.common import RESULTS, print_table, write_results  # noqa: E402
from muaori_ros.design.genetic import GeneticSettings  # noqa: E402
from muaori_ros.design.search import make_evaluator, run_search  # noqa: E402
from muaori_ros.model.actuator import Actuator  # noqa: E402
from muaori_ros.model.design import parse_design  # noqa: E402
from muaori_ros.model.design_space import all_designs  # noqa: E402
from muaori_ros.model.kinematics import tip_metrics  # noqa: E402
from muaori_ros.model.library import load_library  # noqa: E402
from muaori_ros.plots import pyplot  # noqa: E402

PAPER_GREEDY_SECONDS, PAPER_CORES = 850.0, 24        # paper S4, greedy with n_u = 3
PAPER_12_UNIT_LIKE = "[3//6;4\\\\2;K//;2//1;3\\\\4;4//3;2\\\\5;K\\\\;3//2;4\\\\6;2//4;3\\\\1]"


def config_tip(actuator, state_bits, kind, pressure_kpa):
    diagram = actuator.diagram
    state = diagram.parse_state(state_bits)
    point = next(p for p in diagram.configurations()
                 if p.state == state and p.kind == kind and abs(p.pressure_kpa - pressure_kpa) < 1e-9)
    return actuator.pose(point.state, point.pressure_kpa).tip_mm


def paper_like_sets(library, rng):
    three = Actuator(parse_design("[4\\\\2;3//6;4\\\\2]"), library)      # groups 3, 4
    p3, p4 = library.module_type(3).p_minus.mean_kpa, library.module_type(4).p_minus.mean_kpa
    black = np.array([config_tip(three, "11", "before", p3), config_tip(three, "01", "before", p4)])
    twelve = Actuator(parse_design(PAPER_12_UNIT_LIKE), library)
    points = twelve.diagram.configurations()
    tips = np.array([twelve.pose(p.state, p.pressure_kpa).tip_mm for p in points])
    _, lean = tip_metrics(tips, library.height_mm)
    chosen = []
    for i in np.argsort(-lean):         # the most leaning tips, at least 2 h apart
        if all(np.linalg.norm(tips[i] - tips[j]) > 2 * library.height_mm for j in chosen):
            chosen.append(i)
        if len(chosen) == 3:
            break
    red = tips[chosen]
    return {"paper-like 2 targets": black + rng.normal(0, 3.0, black.shape),
            "paper-like 3 targets": red + rng.normal(0, 3.0, red.shape)}


def random_targets(rng, count, n_max, height_mm):
    side = n_max * height_mm / 2
    centre = np.array([0.0, 0.0, n_max * height_mm / 2])
    return centre + rng.uniform(-side / 2, side / 2, size=(count, 3))


def timed_search(library, targets, method, **options):
    evaluator = make_evaluator(library, "psi", targets)      # cold: tables built inside
    return run_search(evaluator, method, **options)


def naive_greedy_seconds(library, targets, n_u=3, n_max=15):
    """Baseline: Algorithm 1 on whole designs composed from scratch (DesignSpace tables only)."""
    evaluator = make_evaluator(library, "psi", targets)
    start = time.perf_counter()
    prefix = np.empty(0, dtype=int)
    cells = all_designs(n_u)
    for _ in range(n_max // n_u):
        designs = np.hstack([np.tile(prefix, (len(cells), 1)), cells])
        prefix = designs[int(np.argmin(evaluator.evaluate(designs)))]
    return time.perf_counter() - start, evaluator.evaluations


def speed_section(library, targets, repeats):
    cold = [timed_search(library, targets, "greedy", n_u=3, n_max=15) for _ in range(repeats)]
    evaluator = make_evaluator(library, "psi", targets)
    run_search(evaluator, "greedy", n_u=3, n_max=15)
    warm = [run_search(evaluator, "greedy", n_u=3, n_max=15) for _ in range(repeats)]
    naive_s, naive_evals = naive_greedy_seconds(library, targets)
    best_cold = min(r.seconds for r in cold)
    paper_core_s = PAPER_GREEDY_SECONDS * PAPER_CORES
    rows = [
        {"run": "paper: Matlab, 24 cores (paper S4)", "evaluations": 275_000,
         "seconds": PAPER_GREEDY_SECONDS, "core_seconds": paper_core_s, "speedup_vs_paper": 1.0},
        {"run": "naive: whole designs from scratch (baseline)", "evaluations": naive_evals,
         "seconds": naive_s, "core_seconds": naive_s, "speedup_vs_paper": paper_core_s / naive_s},
        {"run": "ours cold (tables built in the run), 1 core", "evaluations": cold[0].evaluations,
         "seconds": best_cold, "core_seconds": best_cold, "speedup_vs_paper": paper_core_s / best_cold},
        {"run": "ours warm (tables cached), 1 core", "evaluations": warm[0].evaluations,
         "seconds": min(r.seconds for r in warm), "core_seconds": min(r.seconds for r in warm),
         "speedup_vs_paper": paper_core_s / min(r.seconds for r in warm)},
    ]
    print("\nThe paper's greedy run (n_u = 3, n <= 15), OMP_NUM_THREADS=1, best of", repeats)
    print_table(rows, [("run", ""), ("evaluations", ","), ("seconds", ".3f"),
                       ("core_seconds", ".3f"), ("speedup_vs_paper", ",.0f")])
    print(f"ours (cold) / paper, core-seconds: {best_cold / paper_core_s:.2e}; "
          f"naive / ours (cold): {naive_s / best_cold:.1f}x; "
          f"same design as the naive baseline: identical per-n choices checked in tests")
    return rows


def method_plan(quick, name):
    paper_ga = GeneticSettings() if not quick else GeneticSettings(max_generations=60,
                                                                   stall_generations=20)
    short_ga = GeneticSettings(max_generations=150, stall_generations=50) if not quick else \
        GeneticSettings(max_generations=30, stall_generations=10)
    plan = [("greedy n_u=1", "greedy", {"n_u": 1}), ("greedy n_u=2", "greedy", {"n_u": 2}),
            ("greedy n_u=3", "greedy", {"n_u": 3}),
            ("beam B=4 n_u=3", "beam", {"n_u": 3, "beam_width": 4}),
            ("random (greedy's budget)", "random", {"n_u": 3,
                                                    "budget_per_n": 38 ** 3 if not quick else 5000}),
            ("exhaustive n<=4", "exhaustive", {"n_max": 4 if not quick else 3})]
    if name == "paper-like 3 targets":
        plan.insert(4, ("GA paper settings", "ga", {"n_u": 3, "genetic": paper_ga}))
    else:
        plan.insert(4, ("GA 150 gen/stall 50", "ga", {"n_u": 3, "genetic": short_ga}))
    return plan


def methods_section(library, target_sets, quick):
    rows, traces = [], {}
    for set_name, targets in target_sets.items():
        for label, method, options in method_plan(quick, set_name):
            result = timed_search(library, targets, method, **options)
            rows.append({"targets": set_name, "method": label, "psi": result.psi, "n": result.n,
                         "evaluations": result.evaluations, "seconds": result.seconds,
                         "design": str(result.design)})
            traces.setdefault(set_name, {})[label] = result.trace
            print(f"  {set_name}: {label}: psi {result.psi:.4f} in {result.seconds:.2f} s",
                  file=sys.stderr)
    print("\nPsi reached and time taken per method (cold runs, 1 core)")
    print_table(rows, [("targets", ""), ("method", ""), ("psi", ".4f"), ("n", "d"),
                       ("evaluations", ","), ("seconds", ".2f"), ("design", "")])
    return rows, traces


def plot_work_precision(traces, path):
    plt = pyplot()
    columns = 3
    rows = -(-len(traces) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(5.5 * columns, 4.2 * rows), squeeze=False)
    for ax in axes.flat[len(traces):]:
        ax.axis("off")
    for ax, (set_name, by_method) in zip(axes.flat, traces.items()):
        for label, trace in by_method.items():
            seconds = [max(t[0], 1e-4) for t in trace]
            ax.step(seconds, [t[2] for t in trace], where="post", label=label)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall time (s, 1 core)")
        ax.set_ylabel(r"best $\Psi$ so far")
        ax.set_title(set_name)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def study_targets_and_n_u(library, rng, sets_per_point, path):
    """Fig. S18 at reduced size: best-n Psi against number of targets and n_u."""
    rows = []
    for n_u in (1, 2, 3):
        n_max = n_u * (15 // n_u)
        for count in (1, 2, 3, 4):
            psis = [timed_search(library, random_targets(rng, count, n_max, library.height_mm),
                                 "greedy", n_u=n_u, n_max=n_max).psi
                    for _ in range(sets_per_point)]
            rows.append({"n_u": n_u, "targets": count, "sets": sets_per_point,
                         "psi_mean": float(np.mean(psis)), "psi_std": float(np.std(psis))})
    print(f"\nFig. S18 (reduced: {sets_per_point} random sets per point, paper 1000): "
          "best-n Psi of the greedy search")
    print_table(rows, [("n_u", "d"), ("targets", "d"), ("sets", "d"), ("psi_mean", ".3f"),
                       ("psi_std", ".3f")])
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 4))
    for n_u in (1, 2, 3):
        sub = [r for r in rows if r["n_u"] == n_u]
        ax.errorbar([r["targets"] for r in sub], [r["psi_mean"] for r in sub],
                    yerr=[r["psi_std"] for r in sub], marker="o", capsize=3, label=f"n_u = {n_u}")
    ax.set_xlabel("number of targets")
    ax.set_ylabel(r"mean $\Psi$ at the best n")
    ax.legend()
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return rows


def study_radius(library, rng, sets, path):
    """Fig. S19 at reduced size: best n against the target radius (3 targets, n_u = 3).

    Target radius: the radius of the sphere about the base fitted to the targets by least
    squares, i.e. their mean distance from the base (the main text relates the best n to the
    targets' average distance from the origin)."""
    points = []
    for _ in range(sets):
        targets = random_targets(rng, 3, 15, library.height_mm)
        result = timed_search(library, targets, "greedy", n_u=3, n_max=15)
        points.append((float(np.linalg.norm(targets, axis=1).mean() / library.height_mm), result.n))
    rows = []
    for n in sorted({n for _, n in points}):
        radii = [r for r, m in points if m == n]
        rows.append({"best_n": n, "sets": len(radii), "radius_over_h_mean": float(np.mean(radii)),
                     "radius_over_h_min": min(radii), "radius_over_h_max": max(radii)})
    print(f"\nFig. S19 (reduced: {sets} random sets of 3 targets, paper 100): target radius "
          "against the best n")
    print_table(rows, [("best_n", "d"), ("sets", "d"), ("radius_over_h_mean", ".2f"),
                       ("radius_over_h_min", ".2f"), ("radius_over_h_max", ".2f")])
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.scatter([n for _, n in points], [r for r, _ in points], alpha=0.6)
    ax.plot([r["best_n"] for r in rows], [r["radius_over_h_mean"] for r in rows], "k-o")
    ax.set_xlabel("best number of modules n")
    ax.set_ylabel(r"$R_{targets}/h$")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return rows, points


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, for a smoke run")
    args = parser.parse_args()
    library = load_library()
    rng = np.random.default_rng(2024)
    target_sets = paper_like_sets(library, rng)
    for k in range(1 if args.quick else 3):
        target_sets[f"random set {k + 1} (3 targets)"] = random_targets(rng, 3, 15, library.height_mm)
    speed = speed_section(library, target_sets["paper-like 3 targets"], 2 if args.quick else 3)
    methods, traces = methods_section(library, target_sets, args.quick)
    RESULTS.mkdir(exist_ok=True)
    plot_work_precision(traces, RESULTS / "design_work_precision.png")
    s18 = study_targets_and_n_u(library, rng, 2 if args.quick else 8, RESULTS / "design_fig_s18.png")
    s19, s19_points = study_radius(library, rng, 6 if args.quick else 30,
                                   RESULTS / "design_fig_s19.png")
    path = write_results("design", methods, {
        "speed": speed, "target_sets_mm": {k: v.tolist() for k, v in target_sets.items()},
        "traces": traces, "fig_s18": s18, "fig_s19": s19, "fig_s19_points": s19_points,
        "quick": args.quick})
    print(f"\nresults: {path}; plots: {RESULTS}/design_work_precision.png, design_fig_s18.png, "
          "design_fig_s19.png")


if __name__ == "__main__":
    main()

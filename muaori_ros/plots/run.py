"""Figure of a recorded run: pressure and believed state against time, tip path with targets.

Panels are drawn only for what the run recorded: a sweep without an estimator has no state
and no tip, so its figure is the pressure alone.
"""
from __future__ import annotations

import math

import numpy as np

from . import PLAN_STYLE, SNAP_STYLE, TARGET_STYLE, pyplot, save, state_tex


def plot_run(run: dict, path: str) -> None:
    """Draw the run figure and write it to `path` (PNG, PDF, SVG, ...)."""
    save(run_figure(run), path, dpi=120)


def run_figure(run: dict):
    """`run` as `commands.plot.read_run` gives it; writes a PNG (or any matplotlib format).
    Each plan's goal is marked at the tip it aimed for (x: a target point, +: a named
    state), its legend entry saying whether the believed state reached it."""
    plt = pyplot()
    has_state = bool(run["state_bits"])
    tips = np.asarray(run["tips_mm"], dtype=float).reshape(-1, 3)
    targets = np.asarray(run["targets_mm"], dtype=float).reshape(-1, 3)
    plans = [p for p in run.get("plans", []) if p["tip_mm"] is not None]
    has_space = bool(len(tips) or len(targets) or plans)
    rows = 2 if has_state else 1
    figure = plt.figure(figsize=(12 if has_space else 8, 7 if has_state else 4.5))
    columns = 2 if has_space else 1
    pressure_axes = figure.add_subplot(rows, columns, 1)
    _pressure_panel(pressure_axes, run)
    if has_state:
        state_axes = figure.add_subplot(rows, columns, 1 + columns, sharex=pressure_axes)
        _state_panel(state_axes, run)
    if has_space:
        tip_axes = figure.add_subplot(1, 2, 2, projection="3d")
        _tip_panel(tip_axes, tips, targets, plans)
    design = run["design"] or "design not recorded"
    title = f"run {run['name']}: {design}"
    if run.get("cut_short"):
        title += (f"\nrun cut short: its bag was not closed, the recording ends at "
                  f"{run['end_s']:.0f} s")
    figure.suptitle(title)
    figure.tight_layout()
    return figure


def _pressure_panel(axes, run: dict) -> None:
    axes.plot(run["pressure_t_s"], run["pressure_kpa"], lw=0.8, color="0.3",
              label="sensor pressure")
    for direction, (marker, color, label) in SNAP_STYLE.items():
        snaps = [(t, p) for t, p, d in run["snaps"] if d == direction]
        if snaps:
            t, p = zip(*snaps)
            axes.plot(t, p, marker, color=color, ms=6, linestyle="none",
                      label=f"{label}, simulated plant")
    axes.set_ylabel("gauge pressure (kPa)")
    axes.set_xlabel("time (s)")
    axes.set_title("pressure at the sensor, and the snaps that happened")
    axes.grid(True, lw=0.3)
    axes.legend(loc="best", fontsize=8)


def _state_panel(axes, run: dict) -> None:
    labels = run["state_labels"]
    seen = sorted(labels)
    rank = {state: k for k, state in enumerate(seen)}   # even rows, whatever the bit values
    axes.step(run["state_t_s"], [rank[s] for s in run["state_bits"]], where="post",
              color="tab:purple", label="most probable state (estimator)")
    axes.set_yticks(range(len(seen)), [state_tex(labels[s]) for s in seen])
    axes.set_ylim(-0.5, len(seen) - 0.5)
    axes.set_xlabel("time (s)")
    axes.set_ylabel("believed state")
    axes.set_title("state the estimator believed")
    axes.grid(True, lw=0.3)
    axes.legend(loc="best", fontsize=8)


def _closest_mm(tips: np.ndarray, point: np.ndarray) -> float:
    return float(np.min(np.linalg.norm(tips - point, axis=1))) if len(tips) else math.nan


def _tip_panel(axes, tips: np.ndarray, targets: np.ndarray, plans: np.ndarray) -> None:
    if len(tips):
        axes.plot(tips[:, 0], tips[:, 1], tips[:, 2], lw=0.8, color="tab:blue",
                  label="tip path (believed)")
        axes.scatter(*tips[-1], color="tab:blue", marker="s", s=30, label="tip at the end")
    for k, target in enumerate(targets, start=1):
        closest = _closest_mm(tips, target)
        reach = "never reached" if math.isnan(closest) else f"closest {closest:.1f} mm"
        axes.scatter(*target, **TARGET_STYLE, label=f"target T{k} ({reach})" if k == 1 or
                     len(targets) <= 4 else None)
        axes.text(*target, f" T{k}", fontsize=8, color=TARGET_STYLE["color"])
    for k, plan in enumerate(plans, start=1):
        goal = state_tex(plan["goal_label"])
        outcome = ("recording cut short before it ended; " if plan.get("cut_short") else "") + (
            "reached" if plan["reached"] else "state reached" if plan.get("state_reached")
            else "state not reached") + (
            f", tip came within {plan['closest_mm']:.1f} mm" if plan["closest_mm"] is not None
            else "")
        style = dict(PLAN_STYLE, marker="x" if plan["point_goal"] else "P")
        axes.scatter(*plan["tip_mm"], **style,
                     label=f"P{k}: {'point' if plan['point_goal'] else 'state'} goal {goal}: "
                           f"{outcome}")
        axes.text(*plan["tip_mm"], f" P{k}", fontsize=8, color=PLAN_STYLE["color"])
    axes.set_xlabel("x (mm)")
    axes.set_ylabel("y (mm)")
    axes.set_zlabel("z (mm)")
    axes.set_box_aspect(None, zoom=0.85)   # room for the z label inside the figure
    axes.set_title("tip in the base frame")
    axes.legend(loc="upper left", fontsize=8)

"""Figure of a recorded run: pressure and believed state against time, the tip seen from above.

Drawn for two columns of a paper. The time panels shade each leg of the tour (P1, P2, ...,
one per plan) and hatch the set-points where the sequencer went back and forth between
settling and re-approaching: each re-approach is a burst of the pump, and the sensor, on the
pump side of the tube, reads the cavity plus the tube's drop R q during it -- the band of a
few kPa above the held pressure. The tip panel has one scale on both axes and each goal's
label next to its marker. Panels are drawn only for what the run recorded: a sweep without
an estimator has no state and no tip, so its figure is the pressure alone.
"""
from __future__ import annotations

import math

import numpy as np

from . import (DOUBLE_COLUMN_IN, PLAN_STYLE, SNAP_STYLE, TARGET_STYLE, drop_overlapping_labels,
               paper_style, pyplot, save, state_tex, top_view_limits)

LEG_COLORS = ("#e8eef7", "#f7efe4")     # alternate legs, light enough to read a line over


def plot_run(run: dict, path: str) -> None:
    """Draw the run figure and write it to `path` (PNG, PDF, SVG, ...)."""
    with paper_style():
        save(run_figure(run), path, dpi=300)


def run_figure(run: dict):
    """`run` as `commands.plot.read_run` gives it. Each plan's goal is marked at the tip it
    aimed for (x: a target point, +: a named state), its legend entry saying whether it was
    reached (a point goal: the believed tip came within 5 mm of it)."""
    plt = pyplot()
    with paper_style():
        has_state = bool(run["state_bits"])
        tips = np.asarray(run["tips_mm"], dtype=float).reshape(-1, 3)
        targets = np.asarray(run["targets_mm"], dtype=float).reshape(-1, 3)
        plans = [p for p in run.get("plans", []) if p["tip_mm"] is not None]
        has_space = bool(len(tips) or len(targets) or plans)
        rows = 2 if has_state else 1
        figure = plt.figure(figsize=(DOUBLE_COLUMN_IN, 4.6 if has_state else 2.8),
                            layout="constrained")
        grid = figure.add_gridspec(rows, 2 if has_space else 1,
                                   width_ratios=[1.5, 1.0] if has_space else [1.0])
        pressure_axes = figure.add_subplot(grid[0, 0])
        _pressure_panel(pressure_axes, run)
        labels = _shade_legs(pressure_axes, run, named=True)
        if has_state:
            state_axes = figure.add_subplot(grid[1, 0], sharex=pressure_axes)
            _state_panel(state_axes, run)
            _shade_legs(state_axes, run, named=False)
        if has_space:
            tip_axes = figure.add_subplot(grid[:, 1])
            labels += _tip_panel(tip_axes, tips, targets, plans)
        design = run["design"] or "design not recorded"
        title = f"run {run['name']}: {design}"
        if run.get("cut_short"):
            title += (f"\nrun cut short: its bag was not closed, the recording ends at "
                      f"{run['end_s']:.0f} s")
        figure.suptitle(title)
        drop_overlapping_labels(figure, labels)
    return figure


def _shade_legs(axes, run: dict, named: bool) -> list:
    """Each leg of the tour (from its plan to the next) shaded, alternately; the legs'
    names along the top of the pressure panel. Returns the name labels."""
    plans = run.get("plans", [])
    end = run.get("end_s") or (run["pressure_t_s"][-1] if run["pressure_t_s"] else 0.0)
    labels = []
    for k, plan in enumerate(plans):
        stop = plans[k + 1]["t_s"] if k + 1 < len(plans) else end
        axes.axvspan(plan["t_s"], stop, color=LEG_COLORS[k % 2], zorder=0, lw=0,
                     label="legs of the tour\n(P1, P2, ...: one plan each)" if k == 0 and named
                     else "_leg")
        if named:
            labels.append(axes.text((plan["t_s"] + stop) / 2, 0.98, f"P{k + 1}",
                                    transform=axes.get_xaxis_transform(), ha="center",
                                    va="top", fontsize=6.5, color="0.35"))
    holds = run.get("holds", [])
    most = max((h["approaches"] for h in holds), default=0)
    for k, hold in enumerate(holds):
        axes.axvspan(hold["start_s"], hold["end_s"], facecolor="none", edgecolor="0.55",
                     hatch="////", lw=0, zorder=0.5,
                     label=(f"sequencer re-approaching a set-point\n(up to {most} times; "
                            "the band: the tube's\nR q at the sensor in each burst)")
                     if k == 0 and named else "_hold")
    if named:
        axes.legend(loc="upper center", bbox_to_anchor=(0.5, -0.36), fontsize=6, ncol=2,
                    borderaxespad=0.0)
    return labels


def _pressure_panel(axes, run: dict) -> None:
    axes.plot(run["pressure_t_s"], run["pressure_kpa"], lw=0.5, color="0.2",
              label="sensor pressure")
    for direction, (marker, color, label) in SNAP_STYLE.items():
        snaps = [(t, p) for t, p, d in run["snaps"] if d == direction]
        if snaps:
            t, p = zip(*snaps)
            axes.plot(t, p, marker, color=color, ms=4, linestyle="none",
                      label=f"{label}, simulated plant")
    axes.set_ylabel("gauge pressure (kPa)")
    axes.set_xlabel("time (s)")
    axes.set_title("pressure at the sensor, and the snaps that happened")
    axes.grid(True)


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
    axes.grid(True)
    axes.legend(loc="lower right", fontsize=6)


def _closest_mm(tips: np.ndarray, point: np.ndarray) -> float:
    return float(np.min(np.linalg.norm(tips - point, axis=1))) if len(tips) else math.nan


def _tip_panel(axes, tips: np.ndarray, targets: np.ndarray, plans: list) -> list:
    """The tip seen from above (x-y), one scale on both axes; returns the point labels."""
    labels = []
    points = [tips[:, :2]] if len(tips) else []
    if len(tips):
        axes.plot(tips[:, 0], tips[:, 1], lw=0.7, color="tab:blue", label="tip path (believed)")
        axes.scatter(*tips[-1, :2], color="tab:blue", marker="s", s=14, label="tip at the end")
    for k, target in enumerate(targets, start=1):
        closest = _closest_mm(tips, target)
        reach = "never reached" if math.isnan(closest) else f"closest {closest:.1f} mm"
        axes.scatter(*target[:2], **dict(TARGET_STYLE, s=18),
                     label=f"target T{k} ({reach})" if k == 1 or len(targets) <= 4 else "_target")
        labels.append(axes.annotate(f"T{k}", target[:2], xytext=(3, 3), textcoords="offset points",
                                    fontsize=6.5, color=TARGET_STYLE["color"]))
        points.append(target[None, :2])
    for k, plan in enumerate(plans, start=1):
        goal = state_tex(plan["goal_label"])
        outcome = ("reached" if plan["reached"] else "state reached" if plan.get("state_reached")
                   else "state not reached") + (
            f", tip came within {plan['closest_mm']:.1f} mm" if plan["closest_mm"] is not None
            else "") + ("\n(the recording was cut short before this goal ended)"
                        if plan.get("cut_short") else "")
        style = dict(PLAN_STYLE, s=22, marker="x" if plan["point_goal"] else "P")
        tip = np.asarray(plan["tip_mm"], float)
        axes.scatter(*tip[:2], **style,
                     label=f"P{k}: {'point' if plan['point_goal'] else 'state'} goal {goal}, "
                           f"z {tip[2]:.0f} mm: {outcome}")
        labels.append(axes.annotate(f"P{k}", tip[:2], xytext=(3, -8), textcoords="offset points",
                                    fontsize=6.5, color=PLAN_STYLE["color"]))
        points.append(tip[None, :2])
    top_view_limits(axes, np.vstack(points) if points else np.zeros((0, 2)), margin=1.12)
    axes.scatter([0], [0], color="black", marker="+", s=30, label="base centre")
    axes.set_xlabel("tip x (mm)")
    axes.set_ylabel("tip y (mm)")
    axes.grid(True)
    axes.set_title("tip seen from above (base frame)")
    axes.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), fontsize=6, borderaxespad=0.0)
    return labels

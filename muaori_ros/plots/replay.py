"""Pressure against pumped volume with the detected snaps (the paper's Fig. 1d-e), and a
close-up of each snap: at the scale of a whole sweep a snap of a long stack is a fraction of
a kPa, invisible; beside it, a few seconds around the snap show the step.

Inflation (volume rising) and deflation (falling) are drawn apart, and every snap sits on
the sensor trace at the reading it was found at (the estimator's cavity pressure, the
reading less the tube's R q, is in the JSON). Sized for two columns of a paper.
"""
from __future__ import annotations

import numpy as np

from . import DOUBLE_COLUMN_IN, drop_overlapping_labels, paper_style, pyplot, save

DIRECTION_MARKER = {"+": ("v", "snap out (+)"), "-": ("^", "snap in (-)")}
GROUP_COLORS = ("tab:red", "tab:blue", "tab:green", "tab:purple", "tab:brown", "tab:olive")
SWEEP_STYLE = {"inflation": ("0.15", "-"), "deflation": ("0.55", "-")}
LOG_STYLES = ("-", "--", ":", "-.")
CLOSE_UPS = 6              # snaps shown close up (the first ones, in time order)
CLOSE_UP_S = 4.0           # seconds either side of a snap in its close-up


def plot_replay(traces, events: list[dict], path: str, title: str = "") -> None:
    """Draw the replay figure and write it to `path`."""
    with paper_style():
        save(replay_figure(traces, events, title), path, dpi=300)


def _sweeps(volume_ml: np.ndarray) -> np.ndarray:
    """+1 where the pump was inflating (volume rising), -1 deflating, held through stops."""
    step = np.sign(np.diff(volume_ml, prepend=volume_ml[:1]))
    direction = np.where(step != 0, step, np.nan)
    filled = direction.copy()
    last = 1.0
    for k, value in enumerate(direction):      # carry the last direction through stops
        last = value if np.isfinite(value) else last
        filled[k] = last
    return filled


def replay_figure(traces, events: list[dict], title: str = ""):
    """traces: (log name, time s, pumped volume mL, sensor pressure kPa), one per log; events
    as in `muaori replay --json` (each with the index of its `log` when there are several).
    Each group's snaps have their own colour, each direction its marker."""
    plt = pyplot()
    with paper_style():
        shown = sorted(events, key=lambda e: (e.get("log", 0), e["t_s"]))[:CLOSE_UPS]
        rows = 2 if shown else 1
        fig = plt.figure(figsize=(DOUBLE_COLUMN_IN, 4.6 if shown else 3.0), layout="constrained")
        grid = fig.add_gridspec(rows, max(len(shown), 1), height_ratios=[2.4, 1.0][:rows])
        ax = fig.add_subplot(grid[0, :])
        groups = sorted({e["group_delta_mm"] for e in events if e["group_delta_mm"] is not None})
        colors = {g: GROUP_COLORS[k % len(GROUP_COLORS)] for k, g in enumerate(groups)}
        colors[None] = "0.2"
        for k, (name, _t, volume_ml, pressure_kpa) in enumerate(traces):
            volume, pressure = np.asarray(volume_ml, float), np.asarray(pressure_kpa, float)
            sweep = _sweeps(volume)
            for kind, sign in (("inflation", 1.0), ("deflation", -1.0)):
                color, _ = SWEEP_STYLE[kind]
                ax.plot(volume, np.where(sweep == sign, pressure, np.nan), color=color, lw=0.7,
                        linestyle=LOG_STYLES[k % len(LOG_STYLES)],
                        label=f"{kind} (sensor)" + (f", {name}" if len(traces) > 1 else ""))
        for group in groups + [None]:
            for direction, (marker, text) in DIRECTION_MARKER.items():
                chosen = [e for e in events if e["direction"] == direction and e["group_delta_mm"] == group]
                if not chosen:
                    continue
                which = "group not identified" if group is None else rf"$\Delta$ = {group} mm"
                ax.scatter([e["volume_ml"] for e in chosen], [_on_trace(e) for e in chosen],
                           marker=marker, s=28, color=colors[group], zorder=3,
                           edgecolor="black", linewidth=0.3,
                           label=f"{text}, {which} ({len(chosen)})")
        numbers = [ax.annotate(str(number), (event["volume_ml"], _on_trace(event)), fontsize=6,
                               xytext=(0, 7 if event["direction"] == "+" else -9),
                               textcoords="offset points", ha="center")
                   for number, event in enumerate(shown, start=1)]
        ax.set_xlabel("pumped volume (mL)")
        ax.set_ylabel("sensor pressure (kPa)")
        which = (f"the first {len(shown)} of {len(events)} snaps" if len(events) > len(shown)
                 else "each snap")
        ax.set_title((title + "\n" if title else "") + (f"{which} close up below (numbered)"
                                                         if shown else "no snaps detected"))
        ax.grid(True)
        ax.legend(loc="upper left", fontsize=6.5, ncol=2 if len(events) > 2 else 1)
        for column, event in enumerate(shown):
            _close_up(fig.add_subplot(grid[1, column]), column + 1, event, traces, colors)
        drop_overlapping_labels(fig, numbers)     # close-ups keep their number in the title
    return fig


def _on_trace(event: dict) -> float:
    """Where a snap sits on the sensor trace: the reading it was found at."""
    value = event.get("sensor_pressure_kpa")
    return event["pressure_kpa"] if value is None or not np.isfinite(value) else value


def _close_up(ax, number: int, event: dict, traces, colors: dict) -> None:
    _, t_s, volume_ml, pressure_kpa = traces[min(event.get("log", 0), len(traces) - 1)]
    t, pressure = np.asarray(t_s, float), np.asarray(pressure_kpa, float)
    near = np.abs(t - event["t_s"]) <= CLOSE_UP_S
    marker, text = DIRECTION_MARKER[event["direction"]]
    ax.plot(t[near] - event["t_s"], pressure[near], color="0.3", lw=0.6, label="sensor")
    ax.scatter([0.0], [_on_trace(event)], marker=marker, s=24, zorder=3,
               color=colors.get(event["group_delta_mm"], "0.2"), edgecolor="black",
               linewidth=0.3, label=text)
    group = event["group_delta_mm"]
    ax.set_title(f"{number}: {event['direction']}"
                 + (rf"$\Delta${group:g}" if group is not None else "")
                 + f"\nstep {event.get('step_kpa', float('nan')):+.2f} kPa", fontsize=6.5)
    ax.set_xlabel(f"t - {event['t_s']:.0f} (s)", fontsize=6.5)
    ax.set_ylabel("kPa", fontsize=6.5, labelpad=1)
    ax.tick_params(labelsize=6)
    ax.set_xticks([-CLOSE_UP_S + 1, 0.0, CLOSE_UP_S - 1])
    ax.locator_params(axis="y", nbins=3)
    ax.grid(True)

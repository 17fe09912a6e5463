"""Pressure against pumped volume with the detected snaps marked (the paper's Fig. 1d-e)."""
from __future__ import annotations

import numpy as np

from . import pyplot, save

# Markers sit at the estimated cavity pressure of the snap (sensor minus the flow offset R q),
# so they may sit a little off the sensor trace while the pump runs.
DIRECTION_MARKER = {"+": ("v", "snap out (+)"), "-": ("^", "snap in (-)")}
GROUP_COLORS = ("tab:red", "tab:blue", "tab:green", "tab:purple", "tab:brown", "tab:olive")
LOG_STYLES = ("-", "--", ":", "-.")


def plot_replay(traces, events: list[dict], path: str, title: str = "") -> None:
    """Draw the replay figure and write it to `path`."""
    save(replay_figure(traces, events, title), path, dpi=120)


def replay_figure(traces, events: list[dict], title: str = ""):
    """traces: (log name, pumped volume mL, sensor pressure kPa), one per log; events as in
    `muaori replay --json`. Each group's snaps have their own colour, named in the legend."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 5.5))
    for k, (name, volume_ml, pressure_kpa) in enumerate(traces):
        ax.plot(np.asarray(volume_ml), np.asarray(pressure_kpa), color="0.45", lw=0.7,
                linestyle=LOG_STYLES[k % len(LOG_STYLES)],
                label=f"sensor pressure, {name}" if len(traces) > 1 else "sensor pressure")
    groups = sorted({e["group_delta_mm"] for e in events if e["group_delta_mm"] is not None})
    colors = {g: GROUP_COLORS[k % len(GROUP_COLORS)] for k, g in enumerate(groups)}
    colors[None] = "0.2"
    for group in groups + [None]:
        for direction, (marker, text) in DIRECTION_MARKER.items():
            chosen = [e for e in events if e["direction"] == direction and e["group_delta_mm"] == group]
            if not chosen:
                continue
            which = "group not identified" if group is None else rf"$\Delta$ = {group} mm"
            ax.scatter([e["volume_ml"] for e in chosen], [e["pressure_kpa"] for e in chosen],
                       marker=marker, s=60, color=colors[group], zorder=3,
                       edgecolor="black", linewidth=0.4,
                       label=f"{text}, {which} ({len(chosen)})")
    ax.set_xlabel("pumped volume (mL)")
    ax.set_ylabel("gauge pressure (kPa); snaps at the cavity pressure")
    ax.set_title(title)
    ax.grid(True, lw=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    return fig

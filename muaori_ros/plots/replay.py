"""Pressure against pumped volume with the detected snaps marked (the paper's Fig. 1d-e)."""
from __future__ import annotations

import numpy as np

from . import pyplot

# Markers sit at the estimated cavity pressure of the snap (sensor minus the flow offset R q),
# so they may sit a little off the sensor trace while the pump runs.
DIRECTION_STYLE = {"+": ("v", "tab:red", "snap out (+), cavity pressure"),
                   "-": ("^", "tab:blue", "snap in (-), cavity pressure")}


def plot_replay(traces, events: list[dict], path: str, title: str = "") -> None:
    """traces: (pumped volume mL, sensor pressure kPa) arrays, one pair per log."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 5.5))
    for k, (volume_ml, pressure_kpa) in enumerate(traces):
        grey = f"{0.35 + 0.4 * k / max(1, len(traces) - 1):.2f}"   # later logs lighter
        ax.plot(np.asarray(volume_ml), np.asarray(pressure_kpa), color=grey, lw=0.6,
                label="sensor pressure" if k == 0 else None)
    for direction, (marker, color, label) in DIRECTION_STYLE.items():
        chosen = [e for e in events if e["direction"] == direction]
        if not chosen:
            continue
        ax.scatter([e["volume_ml"] for e in chosen], [e["pressure_kpa"] for e in chosen],
                   marker=marker, s=60, color=color, zorder=3, label=label)
        for e in chosen:
            group = "?" if e["group_delta_mm"] is None else f"{e['group_delta_mm']}"
            ax.annotate(f"$\\Delta$={group}", (e["volume_ml"], e["pressure_kpa"]),
                        textcoords="offset points", xytext=(6, 6 if direction == "+" else -12),
                        fontsize=8, color=color)
    ax.set_xlabel("pumped volume (mL)")
    ax.set_ylabel("pressure (kPa)")
    ax.set_title(title)
    ax.grid(True, lw=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)

"""The paper's Fig. 2 for any design: state diagram beside its configurations."""
from __future__ import annotations

import math

import numpy as np

from . import pyplot

KIND_STYLE = {"stable": ("o", "0.3"), "before": ("^", "tab:blue"), "after": ("v", "tab:red")}


def _state_positions(labels: list[str]) -> dict[str, tuple[float, float]]:
    """States on a circle, s^{0..0} at the top."""
    n = len(labels)
    return {label: (math.sin(2 * math.pi * i / n), math.cos(2 * math.pi * i / n)) if n > 1 else (0.0, 0.0)
            for i, label in enumerate(labels)}


def plot_states(report: dict, path: str) -> None:
    plt = pyplot()
    fig = plt.figure(figsize=(15, 5))
    ax_graph = fig.add_subplot(1, 3, 1)
    positions = _state_positions(report["states"])
    for label, (x, y) in positions.items():
        ax_graph.scatter([x], [y], s=900, color="white", edgecolor="black", zorder=3)
        ax_graph.text(x, y, f"${label}$", ha="center", va="center", zorder=4)
    for t in report["transitions"]:
        (x0, y0), (x1, y1) = positions[t["from"]], positions[t["to"]]
        color = "tab:red" if t["direction"] == "+" else "tab:blue"
        ax_graph.annotate("", xy=(x1, y1), xytext=(x0, y0),
                          arrowprops=dict(arrowstyle="->", color=color, shrinkA=16, shrinkB=16,
                                          connectionstyle="arc3,rad=0.15"))
        mx, my = (x0 + x1) / 2 + 0.12 * (y1 - y0), (y0 + y1) / 2 - 0.12 * (x1 - x0)
        ax_graph.text(mx, my, f"{t['threshold_kpa']:+.1f} kPa", color=color, fontsize=8,
                      ha="center", va="center")
    ax_graph.set_title(f"state diagram {report['design']}")
    ax_graph.set_xlim(-1.5, 1.5)
    ax_graph.set_ylim(-1.5, 1.5)
    ax_graph.set_aspect("equal")
    ax_graph.axis("off")

    ax_space = fig.add_subplot(1, 3, 2)
    ax_tips = fig.add_subplot(1, 3, 3, projection="3d")
    for kind, (marker, color) in KIND_STYLE.items():
        rows = [c for c in report["configurations"] if c["kind"] == kind]
        if not rows:
            continue
        ax_space.scatter([c["theta_act_deg"] for c in rows], [c["deployment"] for c in rows],
                         marker=marker, color=color, label=kind)
        tips = np.array([c["tip_mm"] for c in rows])
        ax_tips.scatter(tips[:, 0], tips[:, 1], tips[:, 2], marker=marker, color=color, label=kind)
    ax_space.set_xlabel(r"$\theta_{act}$ (deg)")
    ax_space.set_ylabel(r"$||\mathbf{d}||/h$")
    ax_space.set_title("configurations")
    ax_space.legend()
    ax_tips.scatter([0], [0], [0], color="black", marker="s")
    ax_tips.set_xlabel("x (mm)")
    ax_tips.set_ylabel("y (mm)")
    ax_tips.set_zlabel("z (mm)")
    ax_tips.set_title("tips d in the base frame")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

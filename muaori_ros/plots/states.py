"""The paper's Fig. 2 for any design: state diagram beside its configurations."""
from __future__ import annotations

import math

import numpy as np

from . import pyplot, save, state_tex

KIND_STYLE = {"stable": ("o", "stable at 0 kPa"), "before": ("^", "just before a snap"),
              "after": ("v", "just after a snap")}
ARC_RAD = 0.15


def _state_positions(labels: list[str]) -> dict[str, tuple[float, float]]:
    """States on a circle, s^{0..0} at the top."""
    n = len(labels)
    return {label: (math.sin(2 * math.pi * i / n), math.cos(2 * math.pi * i / n)) if n > 1 else (0.0, 0.0)
            for i, label in enumerate(labels)}


def plot_states(report: dict, path: str) -> None:
    """Draw the states figure of a `muaori states` report and write it to `path`."""
    save(states_figure(report), path, dpi=110)


def states_figure(report: dict):
    plt = pyplot()
    fig = plt.figure(figsize=(16, 5.5))
    _diagram_panel(fig.add_subplot(1, 3, 1), report)
    colors = {label: plt.get_cmap("tab10")(k % 10) for k, label in enumerate(report["states"])}
    ax_space = fig.add_subplot(1, 3, 2)
    ax_tips = fig.add_subplot(1, 3, 3, projection="3d")
    for c in report["configurations"]:
        marker = KIND_STYLE[c["kind"]][0]
        # the legend keys state (colour) and kind (marker) apart: one entry each, below
        name = f"state {state_tex(c['state'])}, {KIND_STYLE[c['kind']][1]}"
        ax_space.scatter([c["theta_act_deg"]], [c["deployment"]], marker=marker,
                         color=colors[c["state"]], s=40, label=name)
        ax_tips.scatter(*c["tip_mm"], marker=marker, color=colors[c["state"]], s=30, label=name)
    ax_tips.scatter([0], [0], [0], color="black", marker="s", s=30, label="base (origin)")
    # one legend entry per state (colour) and per kind of configuration (marker)
    handles = [plt.Line2D([], [], marker="s", linestyle="none", color=colors[s],
                          label=f"state {state_tex(s)}") for s in report["states"]]
    handles += [plt.Line2D([], [], marker=m, linestyle="none", color="0.4", label=text)
                for kind, (m, text) in KIND_STYLE.items()
                if any(c["kind"] == kind for c in report["configurations"])]
    ax_space.legend(handles=handles, fontsize=8, loc="best")
    ax_space.set_xlabel(r"lean $\theta_{act}$ (deg)")
    ax_space.set_ylabel(r"deployment $||\mathbf{d}||/h$ (h = module height)")
    ax_space.set_title("configurations")
    ax_space.grid(True, lw=0.3)
    base = plt.Line2D([], [], marker="s", linestyle="none", color="black",
                      label="base (origin)")
    same = plt.Line2D([], [], linestyle="none", label="tips: colours and markers as in "
                                                      "'configurations'")
    ax_tips.legend(handles=[base, same], fontsize=8, loc="upper left")
    ax_tips.set_xlabel("x (mm)")
    ax_tips.set_ylabel("y (mm)")
    ax_tips.set_zlabel("z (mm)")
    ax_tips.set_box_aspect(None, zoom=0.85)   # room for the z label inside the figure
    ax_tips.set_title(r"tips $\mathbf{d}$ in the base frame")
    fig.tight_layout()
    return fig


def _diagram_panel(ax, report: dict) -> None:
    """States on a circle; each arrow a snap, coloured by the group that snaps and dashed
    when it snaps in. The legend gives each group's threshold, so no text sits on the
    arrows (they cross in designs of several groups)."""
    positions = _state_positions(report["states"])
    xs, ys = zip(*positions.values())
    ax.scatter(xs, ys, s=900, color="white", edgecolor="black", zorder=3,
               label=r"state: a bit per group of equal $\Delta$, increasing $\Delta$ (1: panel out)")
    for label, (x, y) in positions.items():
        ax.text(x, y, state_tex(label), ha="center", va="center", zorder=4)
    palette = ["tab:red", "tab:blue", "tab:green", "tab:purple", "tab:brown", "tab:olive"]
    group_colors: dict[tuple, str] = {}
    in_legend: set[tuple] = set()
    for t in report["transitions"]:
        groups = tuple(t["groups_mm"])
        color = group_colors.setdefault(groups, palette[len(group_colors) % len(palette)])
        style = "-" if t["direction"] == "+" else "--"
        key = (groups, t["direction"], round(t["threshold_kpa"], 1))
        if key not in in_legend:
            in_legend.add(key)
            deltas = ", ".join(f"{d:g}" for d in groups)
            ax.plot([], [], color=color, linestyle=style,
                    label=rf"$\Delta$ = {deltas} mm snaps "
                          f"{'out' if t['direction'] == '+' else 'in'} at "
                          f"{t['threshold_kpa']:+.1f} kPa")
        ax.annotate("", xy=positions[t["to"]], xytext=positions[t["from"]],
                    arrowprops=dict(arrowstyle="->", color=color, linestyle=style, shrinkA=16,
                                    shrinkB=16, connectionstyle=f"arc3,rad={ARC_RAD}"))
    ax.legend(loc="upper center", fontsize=8, bbox_to_anchor=(0.5, 0.02), ncol=2)
    ax.set_title(f"state diagram {report['design']}")
    ax.set_xlim(-1.3, 1.3)
    ax.set_ylim(-1.3, 1.3)
    ax.set_aspect("equal")
    ax.axis("off")

"""The paper's Fig. 2 for any design: state diagram beside its configurations and tips.

Drawn for a two-column page (7 in wide, 8 pt text): the diagram's arrows carry the group
and threshold of their snap, as the paper labels them; the configurations and the 3-D tips
share colours (state) and markers (kind), the stable configurations are named on both, and
the tips are seen from above with one scale on both axes.
"""
from __future__ import annotations

import math

import numpy as np

from . import (DOUBLE_COLUMN_IN, drop_overlapping_labels, paper_style, pyplot, save, state_tex,
               top_view_limits)

KIND_STYLE = {"stable": ("o", "stable at 0 kPa"), "before": ("^", "just before a snap"),
              "after": ("v", "just after a snap")}
ARC_RAD = 0.3
LABEL_AT = 0.35          # arrow labels this far along their arc (crossing arcs keep apart)
NODE_SIZE = 360            # points^2 of a state's circle in the diagram
PALETTE = ["tab:red", "tab:blue", "tab:green", "tab:purple", "tab:brown", "tab:olive"]


def _state_positions(labels: list[str]) -> dict[str, tuple[float, float]]:
    """States on a circle, s^{0..0} at the top."""
    n = len(labels)
    return {label: (math.sin(2 * math.pi * i / n), math.cos(2 * math.pi * i / n)) if n > 1 else (0.0, 0.0)
            for i, label in enumerate(labels)}


def plot_states(report: dict, path: str) -> None:
    """Draw the states figure of a `muaori states` report and write it to `path`."""
    with paper_style():
        save(states_figure(report), path, dpi=300)


def states_figure(report: dict):
    plt = pyplot()
    with paper_style():
        fig = plt.figure(figsize=(DOUBLE_COLUMN_IN, 3.5), layout="constrained")
        grid = fig.add_gridspec(1, 3, width_ratios=[1.25, 1.0, 1.0])
        _diagram_panel(fig.add_subplot(grid[0]), report)
        colors = {label: plt.get_cmap("tab10")(k % 10) for k, label in enumerate(report["states"])}
        ax_space = fig.add_subplot(grid[1])
        ax_tips = fig.add_subplot(grid[2])
        _configurations_panel(ax_space, report, colors, plt)
        _tips_panel(ax_tips, report, colors, plt)
        fig.suptitle(f"design {report['design']}")
        diagram = fig.axes[0]
        drop_overlapping_labels(fig, diagram.arrow_labels + ax_tips.point_labels)
    return fig


def _configurations_panel(ax, report: dict, colors: dict, plt) -> None:
    for c in report["configurations"]:
        marker = KIND_STYLE[c["kind"]][0]
        ax.scatter([c["theta_act_deg"]], [c["deployment"]], marker=marker,
                   color=colors[c["state"]], s=22, label=_configuration_label(c))
    # one legend entry per state (colour) and per kind of configuration (marker)
    handles = [plt.Line2D([], [], marker="s", linestyle="none", color=colors[s], markersize=5,
                          label=f"state {state_tex(s)}") for s in report["states"]]
    handles += [plt.Line2D([], [], marker=m, linestyle="none", color="0.4", markersize=5,
                           label=text) for kind, (m, text) in KIND_STYLE.items()
                if any(c["kind"] == kind for c in report["configurations"])]
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.24), ncol=2,
              handletextpad=0.2, columnspacing=0.8, borderaxespad=0.0, fontsize=6.5)
    ax.set_xlabel(r"lean $\theta_{act}$ (deg)")
    ax.set_ylabel(r"deployment $||\mathbf{d}||/h$ (h = module height)")
    ax.set_title("configurations")
    ax.grid(True)


def _configuration_label(c: dict) -> str:
    """A configuration's name (the legends key its state by colour, its kind by marker)."""
    return f"state {state_tex(c['state'])}, {KIND_STYLE[c['kind']][1]}"


def _tips_panel(ax, report: dict, colors: dict, plt) -> None:
    """The tips seen from above (x-y, one scale on both axes): where each configuration
    leans the tip, which the deployment beside it does not show. A 3-D view of a stack ten
    times taller than it leans is a thin column with unreadable ticks at print size."""
    tips = np.array([c["tip_mm"] for c in report["configurations"]], float).reshape(-1, 3)
    for c in report["configurations"]:
        ax.scatter(c["tip_mm"][0], c["tip_mm"][1], marker=KIND_STYLE[c["kind"]][0],
                   color=colors[c["state"]], s=22, label=_configuration_label(c))
    ax.scatter([0], [0], color="black", marker="+", s=40, label="base centre (origin)")
    ax.point_labels = [   # the stable configurations named by their state, where they fit
        ax.annotate(state_tex(c["state"]), (c["tip_mm"][0], c["tip_mm"][1]), fontsize=6.5,
                    color=colors[c["state"]], xytext=(4, 3), textcoords="offset points")
        for c in report["configurations"] if c["kind"] == "stable"]
    top_view_limits(ax, tips[:, :2])
    ax.set_xlabel("tip x (mm)")
    ax.set_ylabel("tip y (mm)")
    ax.grid(True)
    same = plt.Line2D([], [], linestyle="none", label="colours, markers: as in 'configurations'")
    ax.legend(handles=[ax.collections[-1], same], loc="upper center", bbox_to_anchor=(0.5, -0.24),
              borderaxespad=0.0, fontsize=6.5)
    ax.set_title(r"tips $\mathbf{d}$ seen from above")


def _along_arc(start, end, share: float = LABEL_AT, rad: float = ARC_RAD) -> tuple[float, float]:
    """The point `share` of the way along matplotlib's arc3 connection from `start` to `end`
    (a quadratic Bezier curve through its control point)."""
    (x1, y1), (x2, y2) = start, end
    cx, cy = (x1 + x2) / 2 + rad * (y2 - y1), (y1 + y2) / 2 - rad * (x2 - x1)
    a, b, c = (1 - share) ** 2, 2 * share * (1 - share), share ** 2
    return a * x1 + b * cx + c * x2, a * y1 + b * cy + c * y2


def _label_point(start, end, extra: float = 0.13) -> tuple[float, float]:
    """Where an arrow's label goes: half-way along its arc, moved further out from the
    chord, so the two arrows between a pair of states keep their labels apart."""
    x, y = _along_arc(start, end, 0.5)
    (x1, y1), (x2, y2) = start, end
    length = math.hypot(x2 - x1, y2 - y1) or 1.0
    return x + extra * (y2 - y1) / length, y - extra * (x2 - x1) / length


def _diagram_panel(ax, report: dict) -> None:
    """States on a circle; each arrow a snap, coloured by the group that snaps, dashed when it
    snaps in, and labelled, as in the paper, with its threshold p+ or p- and the group."""
    positions = _state_positions(report["states"])
    xs, ys = zip(*positions.values())
    ax.scatter(xs, ys, s=NODE_SIZE, color="white", edgecolor="black", zorder=3, label="state")
    for label, (x, y) in positions.items():
        ax.text(x, y, state_tex(label), ha="center", va="center", zorder=4)
    group_colors: dict[tuple, str] = {}
    ax.arrow_labels = []
    for t in report["transitions"]:
        groups = tuple(t["groups_mm"])
        color = group_colors.setdefault(groups, PALETTE[len(group_colors) % len(PALETTE)])
        style = "-" if t["direction"] == "+" else "--"
        start, end = positions[t["from"]], positions[t["to"]]
        ax.annotate("", xy=end, xytext=start,
                    arrowprops=dict(arrowstyle="->", color=color, linestyle=style, shrinkA=9,
                                    shrinkB=9, lw=0.8, connectionstyle=f"arc3,rad={ARC_RAD}"))
        deltas = ",".join(f"{d:g}" for d in groups)
        sign = "+" if t["direction"] == "+" else "-"
        ax.arrow_labels.append(ax.text(*_label_point(start, end), rf"$p^{sign}_{{{deltas}}}$"
                f"{t['threshold_kpa']:+.1f}", fontsize=6, color=color, ha="center",
                va="center", zorder=5,
                bbox=dict(boxstyle="round,pad=0.1", facecolor="white", edgecolor="none",
                          alpha=0.85)))
    handles = [ax.plot([], [], marker="o", markersize=7, markerfacecolor="white",
                       markeredgecolor="black", linestyle="none",
                       label=r"state (bit 1: that $\Delta$'s panel out)")[0]]
    for groups, color in group_colors.items():
        deltas = ", ".join(f"{d:g}" for d in groups)
        levels = sorted({(t["direction"], t["threshold_kpa"]) for t in report["transitions"]
                         if tuple(t["groups_mm"]) == groups}, reverse=True)
        text = ", ".join(f"$p^{d}$ {v:+.1f}" for d, v in levels)
        handles.append(ax.plot([], [], color=color,
                               label=rf"$\Delta$ = {deltas} mm: {text} kPa")[0])
    handles.append(ax.plot([], [], color="0.3", label="snaps out at $p^+$")[0])
    handles.append(ax.plot([], [], color="0.3", linestyle="--", label="snaps in at $p^-$")[0])
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 0.02), ncol=1,
              borderaxespad=0.0, handlelength=1.6, fontsize=6.5)
    ax.set_title("state diagram")
    ax.set_xlim(-1.3, 1.3)
    ax.set_ylim(-1.3, 1.25)
    ax.set_aspect("equal")
    ax.axis("off")

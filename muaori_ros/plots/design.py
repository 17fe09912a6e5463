"""The paper's Fig. 3b: the best Psi a search found against the number of modules."""
from __future__ import annotations

from . import pyplot, save

# What the y axis shows per objective, and the sign that turns Psi into it (theta and
# deployment are maximised as Psi = -value, and drawn as the value).
AXIS = {"psi": (r"$\Psi = \frac{1}{M h}\sum_m \min_{\mathrm{config}} ||\mathbf{d} - T_m||$"
                " (target error in module heights h)", 1.0),
        "ordered": (r"$\Psi$ (target error in module heights h, targets met in order)", 1.0),
        "theta": (r"largest lean $\theta_{act}$ (deg)", -1.0),
        "deployment": (r"largest deployment $||\mathbf{d}||/h$", -1.0)}


def plot_psi_against_n(reports: list[dict], path: str, title: str | None = None) -> None:
    """Draw the Psi-against-n figure and write it to `path`."""
    save(psi_figure(reports, title), path, dpi=110)


def psi_figure(reports: list[dict], title: str | None = None):
    """One line per search report (as `describe_result` gives), the best n starred."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    objective = reports[0]["objective"] if reports else "psi"
    label, sign = AXIS[objective]
    for report in reports:
        ns = [b["n"] for b in report["per_n"]]
        values = [sign * b["psi"] for b in report["per_n"]]
        line, = ax.plot(ns, values, marker="o", label=f"best per n, {report['method']} search")
        ax.plot([report["n"]], [sign * report["psi"]], marker="*", markersize=16, linestyle="none",
                color=line.get_color(), label=f"best overall: {report['design']}")
    ax.set_xlabel("number of modules n")
    ax.set_ylabel(label, fontsize=9)
    ax.set_title(title or f"inverse design, objective {objective}")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig

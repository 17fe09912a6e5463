"""The paper's Fig. 3b: the best Psi a search found against the number of modules."""
from __future__ import annotations

from . import pyplot


def plot_psi_against_n(reports: list[dict], path: str, title: str | None = None) -> None:
    """One line per search report (as `describe_result` gives), the best n starred."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    for report in reports:
        ns = [b["n"] for b in report["per_n"]]
        psis = [b["psi"] for b in report["per_n"]]
        line, = ax.plot(ns, psis, marker="o", label=f"{report['method']} ({report['objective']})")
        ax.plot([report["n"]], [report["psi"]], marker="*", markersize=16, color=line.get_color())
        ax.annotate(report["design"], (report["n"], report["psi"]), textcoords="offset points",
                    xytext=(6, 8), fontsize=7)
    ax.set_xlabel("number of modules n")
    ax.set_ylabel(r"$\Psi$" if reports and reports[0]["objective"] in ("psi", "ordered")
                  else r"$\Psi$ (negated maximum)")
    ax.set_title(title or "best design per n")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

"""The paper's Fig. 3b: the best Psi a search found against the number of modules."""
from __future__ import annotations

from . import SINGLE_COLUMN_IN, paper_style, pyplot, save

# What the y axis shows per objective, and the sign that turns Psi into it (theta and
# deployment are maximised as Psi = -value, and drawn as the value).
AXIS = {"psi": (r"$\Psi$: mean target error / h", 1.0),
        "ordered": (r"$\Psi$: mean target error / h, in order", 1.0),
        "theta": (r"largest lean $\theta_{act}$ (deg)", -1.0),
        "deployment": (r"largest deployment $||\mathbf{d}||/h$", -1.0)}
# Psi as the paper defines it (S4), in the title of the psi figures.
PSI_DEFINITION = r"$\Psi = \frac{1}{M h}\sum_m \min_{\mathrm{config}} ||\mathbf{d} - T_m||$"


def plot_psi_against_n(reports: list[dict], path: str, title: str | None = None) -> None:
    """Draw the Psi-against-n figure and write it to `path`."""
    with paper_style():
        save(psi_figure(reports, title), path, dpi=300)


def psi_figure(reports: list[dict], title: str | None = None):
    """One line per search report (as `describe_result` gives), the best n starred, ticks at
    the n the search tried, and what the best design misses each target by (the figure of
    merit is a mean: a best design can still miss a target by centimetres). Sized for one
    column of a paper."""
    from matplotlib.ticker import FixedLocator

    plt = pyplot()
    with paper_style():
        fig, ax = plt.subplots(figsize=(SINGLE_COLUMN_IN, 2.8), layout="constrained")
        objective = reports[0]["objective"] if reports else "psi"
        label, sign = AXIS[objective]
        tried = sorted({b["n"] for report in reports for b in report["per_n"]})
        for report in reports:
            ns = [b["n"] for b in report["per_n"]]
            values = [sign * b["psi"] for b in report["per_n"]]
            line, = ax.plot(ns, values, marker="o", markersize=3,
                            label=f"best per n, {report['method']} search")
            ax.plot([report["n"]], [sign * report["psi"]], marker="*", markersize=9,
                    linestyle="none", color=line.get_color(),
                    label=f"best: {report['design']} (n = {report['n']})")
            misses = [m["distance_mm"] for m in report.get("matches", []) if "distance_mm" in m]
            if misses:
                worst = max(range(len(misses)), key=misses.__getitem__)
                tolerance = report.get("tolerance_mm")
                verdict = "" if tolerance is None else (
                    f" (> {tolerance:g} mm: missed)" if misses[worst] > tolerance else " (met)")
                ax.plot([], [], linestyle="none",
                        label=f"its tip misses T{worst + 1} by {misses[worst]:.1f} mm{verdict}")
        ax.xaxis.set_major_locator(FixedLocator(tried))   # the n the search tried, not 4, 6, ...
        ax.set_xlabel("number of modules n")
        ax.set_ylabel(label)
        ax.set_title(title or (f"inverse design: {PSI_DEFINITION}" if objective in ("psi", "ordered")
                               else f"inverse design, objective {objective}"))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6.5, loc="lower right" if objective in ("psi", "ordered") else "best")
    return fig

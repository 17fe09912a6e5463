"""The characterisation figure: the paper's pressure-volume loops with the fitted numbers.

Left, cavity pressure (tube-corrected) against the cavity's volume from rest: for each cycle
its loop, the mean over specimens as a line and one standard deviation over specimens
shaded (each specimen's inflation and deflation legs resampled on a common volume grid);
every specimen's loops faintly behind (the fill, at 0 kPa, left out); each group's
thresholds (the snaps the calibration counts) marked at their mean
pressure and volume with error bars of one standard deviation over specimens. Right, the
table of the numbers fitted per module type. Written as PNG and SVG.
"""
from __future__ import annotations

import math

import numpy as np

from ..plots import pyplot, save
from .fits import TypeFit
from .specimen_log import SpecimenLog

GRID_POINTS = 200
CYCLE_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")
DIRECTION_MARKERS = {"+": "v", "-": "^"}


def _relative_volume(log: SpecimenLog, rest_ml: float) -> np.ndarray:
    return log.cavity_ml - (rest_ml if log.rest_measured and math.isfinite(rest_ml) else 0.0)


def _leg_curves(logs: list[SpecimenLog], rests: list[float], cycle: int, phase: str):
    """Each specimen's leg of this cycle and phase as (volume, pressure), volume increasing."""
    curves = []
    for log, rest in zip(logs, rests):
        legs = [i for i, leg in enumerate(log.protocol.get("legs", []))
                if leg["cycle"] == cycle and leg["phase"] == phase]
        if not legs:
            continue
        mask = log.leg == legs[0]
        volume, pressure = _relative_volume(log, rest)[mask], log.cavity_kpa[mask]
        if len(volume) < 2:
            continue
        order = np.argsort(volume, kind="stable")
        curves.append((volume[order], pressure[order]))
    return curves


def _band(curves):
    """Mean and standard deviation of the curves on the volumes all of them cover."""
    low = max(v[0] for v, _ in curves)
    high = min(v[-1] for v, _ in curves)
    if not high > low:
        return None
    grid = np.linspace(low, high, GRID_POINTS)
    stacked = np.array([np.interp(grid, v, p) for v, p in curves])
    spread = stacked.std(axis=0, ddof=1) if len(curves) > 1 else np.zeros(len(grid))
    return grid, stacked.mean(axis=0), spread


def characterisation_figure(logs: list[SpecimenLog], rests: list[float], fits: dict[str, TypeFit],
                            title: str):
    plt = pyplot()
    fig, (ax, table_ax) = plt.subplots(1, 2, figsize=(13, 6.5), gridspec_kw={"width_ratios": [3, 2]})
    for log, rest in zip(logs, rests):
        sweeps = [i for i, leg in enumerate(log.protocol.get("legs", []))
                  if leg["phase"] in ("inflating", "deflating")]
        shown = np.isin(log.leg, sweeps)     # the fill (at 0 kPa) would squash the loops
        ax.plot(np.where(shown, _relative_volume(log, rest), np.nan), log.cavity_kpa,
                color="0.8", lw=0.5, zorder=1)
    cycles = sorted({leg["cycle"] for log in logs for leg in log.protocol.get("legs", [])
                     if leg["phase"] in ("inflating", "deflating")})
    for k, cycle in enumerate(cycles):
        color = CYCLE_COLORS[k % len(CYCLE_COLORS)]
        for phase, style in (("inflating", "-"), ("deflating", "--")):
            curves = _leg_curves(logs, rests, cycle, phase)
            band = _band(curves) if curves else None
            if band is None:
                continue
            grid, mean, spread = band
            ax.fill_between(grid, mean - spread, mean + spread, color=color, alpha=0.25, lw=0, zorder=2)
            ax.plot(grid, mean, color=color, lw=1.4, linestyle=style, zorder=3,
                    label=f"cycle {cycle}, {phase} (mean of {len(curves)})")
    _mark_thresholds(ax, logs, rests)
    ax.set_xlabel("cavity volume from rest (mL)" if all(log.rest_measured for log in logs)
                  else "volume pumped from the start (mL)")
    ax.set_ylabel("cavity pressure (kPa, tube-corrected)")
    ax.set_title(title, fontsize=10)
    ax.grid(True, lw=0.3)
    ax.legend(loc="upper left", fontsize=7)
    _table(table_ax, fits)
    fig.tight_layout()
    return fig


def _mark_thresholds(ax, logs: list[SpecimenLog], rests: list[float]) -> None:
    """Each group's snaps: mean (volume, pressure) over specimens, error bars one sd."""
    points: dict[tuple, list[list[tuple[float, float]]]] = {}
    for log, rest in zip(logs, rests):
        offset = rest if log.rest_measured and math.isfinite(rest) else 0.0
        start = log.protocol.get("fill_start_volume_ml")
        start = float(log.pumped_ml[0]) if start is None or not math.isfinite(start) else start
        mine: dict[tuple, list[tuple[float, float]]] = {}
        for event in log.events:
            units = event.units_in_hindsight if event.units_in_hindsight is not None else event.attribution.units
            if event.attribution.delta_mm is None or event.attribution.fault or not units:
                continue        # what the calibration does not count (a false alarm in hindsight)
            key = (event.attribution.delta_mm, event.snap.direction)
            volume = event.snap.volume_ml - start - log.node_compliance_ml_per_kpa * event.snap.sensor_pressure_kpa
            mine.setdefault(key, []).append((volume - offset, event.snap.pressure_before_kpa))
        for key, values in mine.items():
            points.setdefault(key, []).append(values)
    for (delta, direction), per_specimen in sorted(points.items()):
        means = np.array([np.mean(values, axis=0) for values in per_specimen])
        spread = means.std(axis=0, ddof=1) if len(means) > 1 else np.zeros(2)
        centre = means.mean(axis=0)
        ax.errorbar(centre[0], centre[1], xerr=spread[0], yerr=spread[1], fmt=DIRECTION_MARKERS[direction],
                    color="black", ms=7, capsize=4, zorder=5,
                    label=rf"$p^{{{direction}}}_{{{delta}}}$ = {centre[1]:.2f} $\pm$ {spread[1]:.2f} kPa")


def _fmt(summary, unit: str, digits: int) -> str:
    if summary is None:
        return "-"
    error = summary.standard_error
    text = f"{summary.value:.{digits}f}"
    if error is not None and math.isfinite(error):
        text += f" ± {error:.2g}"
    return f"{text} {unit}".strip()


def table_rows(fits: dict[str, TypeFit]) -> list[list[str]]:
    """Rows of the table (also what the text report prints): number, then one column per type."""
    names = list(fits)
    rows = []
    for side, label in (("plus", "p+ (kPa)"), ("minus", "p- (kPa)")):
        row = [label]
        for name in names:
            fit = fits[name].thresholds.get(side)
            if fit is None:
                row.append("-")
            else:
                error = fit.standard_error_kpa
                spread = "-" if fit.between_kpa is None and fit.within_kpa is None else f"{fit.spread_kpa:.2f}"
                row.append(f"{fit.mean_kpa:.2f}" + (f" ± {error:.2f}" if error is not None else "")
                           + f" (sd {spread}, n {fit.n})")
        rows.append(row)
    for number, label, digits in (("rest_volume_ml", "rest volume (mL)", 2),
                                  ("compliance_ml_per_kpa", "compliance (mL/kPa)", 4),
                                  ("stiffening_plus_kpa", "stiffening + (kPa)", 1),
                                  ("stiffening_minus_kpa", "stiffening - (kPa)", 1),
                                  ("pop_volume_ml", "pop volume (mL)", 3)):
        rows.append([label] + [_fmt(fits[name].cavity.get(number), "", digits) for name in names])
    return rows


def _table(ax, fits: dict[str, TypeFit]) -> None:
    ax.axis("off")
    headers = ["fitted"] + [("K" if name == "K" else f"Δ = {name} mm") for name in fits]
    table = ax.table(cellText=table_rows(fits), colLabels=headers, loc="center", cellLoc="left")
    table.auto_set_font_size(False)
    table.set_fontsize(8)
    table.scale(1.0, 1.5)
    ax.set_title("mean ± standard error over specimens", fontsize=9)


def write_figure(logs: list[SpecimenLog], rests: list[float], fits: dict[str, TypeFit], title: str,
                 paths) -> None:
    """The figure, once drawn, written to every path (PNG and SVG)."""
    figure = characterisation_figure(logs, rests, fits, title)
    try:
        for path in paths[:-1]:
            figure.savefig(path, dpi=150)
    except BaseException:
        pyplot().close(figure)
        raise
    save(figure, paths[-1], dpi=150)

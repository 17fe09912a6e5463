"""Snap detection against sensor noise and ADC resolution, beside an off-the-shelf detector.

One simulated sweep program (sim_driver.Plant: inflate with a rate change and a pause,
deflate at two rates, return; three-group design) is read through the ASDX sensor model at
each noise level and ADC resolution. Two detectors see the same readings:

- ours: muaori's streaming estimator, tube resistance and time constant estimated from the
  log itself (as `muaori replay` does), attribution by the belief;
- baseline: ruptures' kernel change-point detection (Pelt, linear kernel = least-squares
  mean shifts, penalty 4 sigma^2 log n, minimum segment 12 samples) on the same
  flow-compensated pressure with its slow trend removed (minus a centred 2-s moving
  average); a breakpoint counts as a snap when its step opposes the sweep.

Scored per run: precision and recall of snap events (matched by direction within 10
samples), timing error (samples from the first sample after the true snap to the reported
one), and for ours the decision latency (samples and ms until the streaming detector
reports the snap) and attribution accuracy.

Usage: python bench/estimator.py [--quick]   (table, bench/results/estimator.json and .png)
Needs the bench extra: pip install 'muaori_ros[bench]' (ruptures).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from bench.common import RESULTS, print_table, write_results  # noqa: E402
from muaori_ros.control.estimator import Estimator  # noqa: E402
from muaori_ros.control.replay import detector_config  # noqa: E402
from muaori_ros.io.pump_log import PumpLog, PumpLogRow  # noqa: E402
from sim_driver.sensor import SensorModel  # noqa: E402
from tests.sim_traces import THREE_GROUPS, simulate  # noqa: E402

MATCH_SAMPLES = 10
PERIOD_S = 0.01


def first_after(t_s: np.ndarray, t: float) -> int:
    return int(np.searchsorted(t_s, t, side="right"))


def score(truth: list[tuple[int, str, int]], found: list[tuple[int, str, int | None]]) -> dict:
    """truth: (first index after the snap, direction, Delta); found: (index, direction, Delta)."""
    unused = list(found)
    lags, attributed = [], 0
    for index, direction, delta in truth:
        near = [f for f in unused if f[1] == direction and abs(f[0] - index) <= MATCH_SAMPLES]
        if not near:
            continue
        best = min(near, key=lambda f: abs(f[0] - index))
        unused.remove(best)
        lags.append(best[0] - index)
        attributed += best[2] == delta
    tp = len(lags)
    return {"tp": tp, "fp": len(unused), "fn": len(truth) - tp,
            "precision": tp / len(found) if found else math.nan,
            "recall": tp / len(truth) if truth else math.nan,
            "timing_mean_samples": float(np.mean(lags)) if lags else math.nan,
            "timing_max_abs_samples": float(np.max(np.abs(lags))) if lags else math.nan,
            "attribution": attributed / tp if tp and found[0][2] is not None else math.nan}


def run_ours(actuator, t, v, p, truth):
    rows = [PumpLogRow(*r) for r in zip(t.tolist(), v.tolist(), p.tolist()) if math.isfinite(r[2])]
    log = PumpLog(rows)
    start = time.perf_counter()
    config, tube = detector_config(log)
    estimator = Estimator(actuator, config)
    decided = []   # (event index, index at which it was reported)
    for k, (ti, vi, pi) in enumerate(zip(log.t_s.tolist(), log.volume_ml.tolist(),
                                          log.pressure_kpa.tolist())):
        for event in estimator.push(ti, vi, pi):
            decided.append((event, k))
    for event in estimator.finish():
        decided.append((event, len(log) - 1))
    wall = time.perf_counter() - start
    # Indices of the log (finite readings only) back to the trace's sample indices.
    kept = np.flatnonzero(np.isfinite(p))
    found = [(int(kept[e.snap.index]), e.snap.direction, e.attribution.delta_mm) for e, _ in decided]
    result = score(truth, found)
    delays = []
    for event, k in decided:
        index = int(kept[event.snap.index])
        match = [tr for tr in truth if tr[1] == event.snap.direction and abs(tr[0] - index) <= MATCH_SAMPLES]
        if match:
            delays.append(int(kept[k]) - match[0][0])
    result.update({"latency_mean_samples": float(np.mean(delays)) if delays else math.nan,
                   "latency_max_samples": float(np.max(delays)) if delays else math.nan,
                   "wall_s": wall,
                   "tube_r": config.tube_resistance_kpa_per_ml_min, "tube_tau_s": config.tube_tau_s})
    result["latency_mean_ms"] = result["latency_mean_samples"] * PERIOD_S * 1e3
    return result, config


def run_baseline(t, v, p, config, truth):
    import ruptures as rpt

    start = time.perf_counter()
    good = np.isfinite(p)
    t, v, p = t[good], v[good], p[good]
    kept = np.flatnonzero(good)
    flow = np.empty_like(t)
    flow[1:] = np.diff(v) / np.diff(t) * 60.0
    flow[0] = flow[1]
    # The same flow compensation as ours (first-order lag), so the comparison is the detector.
    alpha = -np.expm1(-np.diff(t, prepend=t[0] - PERIOD_S) / max(config.tube_tau_s, 1e-9))
    filtered = np.empty_like(flow)
    acc = 0.0
    for i, (a, q) in enumerate(zip(alpha.tolist(), flow.tolist())):
        acc += a * (q - acc)
        filtered[i] = acc
    compensated = p - config.tube_resistance_kpa_per_ml_min * filtered
    width = int(round(2.0 / PERIOD_S)) | 1
    kernel = np.ones(width) / width
    padded = np.pad(compensated, width // 2, mode="edge")
    residual = compensated - np.convolve(padded, kernel, mode="valid")
    # Standard deviation of the increments, not their MAD: on quantised readings most
    # increments are 0 and a MAD would claim no noise at all.
    sigma = max(float(np.std(np.diff(residual))) / math.sqrt(2.0), 1e-6)
    breakpoints = rpt.KernelCPD(kernel="linear", min_size=12).fit(residual).predict(
        pen=4.0 * sigma ** 2 * math.log(len(residual)))
    found = []
    for b in breakpoints[:-1]:
        step = residual[b:b + 12].mean() - residual[max(0, b - 12):b].mean()
        direction = np.sign(flow[min(b, len(flow) - 1)])
        if direction != 0 and np.sign(step) == -direction:
            found.append((int(kept[b]), "+" if direction > 0 else "-", None))
    result = score(truth, found)
    result.update({"latency_mean_samples": math.nan, "latency_max_samples": math.nan,
                   "latency_mean_ms": math.nan, "wall_s": time.perf_counter() - start})
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="two noise levels, two ADCs")
    parser.add_argument("--no-plot", action="store_true")
    parser.add_argument("--adc", type=int, nargs="*", help="ADC resolutions in bits")
    args = parser.parse_args()
    noises = (0.05, 0.3) if args.quick else (0.05, 0.1, 0.2, 0.4)
    adcs = tuple(args.adc) if args.adc else (10, 12) if args.quick else (8, 10, 12)
    trace = simulate(THREE_GROUPS, seed=0, rate=20.0, noise_kpa=0.0, period_s=PERIOD_S)
    truth = [(first_after(trace.t_s, s.t_s), s.direction, s.delta_mm) for s in trace.snaps]
    print(f"trace: {trace.t_s[-1]:.0f} s, {len(trace.t_s)} samples, {len(truth)} snaps "
          f"({THREE_GROUPS}, 20 mL/min with rate changes and a pause)", file=sys.stderr)
    rows = []
    for adc in adcs:
        for noise in noises:
            sensor = SensorModel(output="analog", adc_bits=adc, noise_kpa=noise, seed=11)
            reading = sensor.read(np.arange(len(trace.t_s)), trace.t_s, trace.true_sensor_kpa)
            ours, config = run_ours(trace.actuator, trace.t_s, trace.volume_ml, reading.pressure_kpa, truth)
            base = run_baseline(trace.t_s, trace.volume_ml, reading.pressure_kpa, config, truth)
            lsb = (sensor.transfer.span_kpa / 0.8) / (1 << adc)
            for name, result in (("muaori", ours), ("ruptures", base)):
                rows.append({"detector": name, "adc_bits": adc, "lsb_kpa": lsb, "noise_kpa": noise,
                             **result})
            print(f"adc {adc} bits, noise {noise} kPa: muaori recall {ours['recall']:.2f} "
                  f"precision {ours['precision']:.2f}; ruptures recall {base['recall']:.2f} "
                  f"precision {base['precision']:.2f}", file=sys.stderr)
    print_table(rows, [("detector", ""), ("adc_bits", "d"), ("lsb_kpa", ".3f"), ("noise_kpa", ".2f"),
                       ("tp", "d"), ("fp", "d"), ("fn", "d"), ("precision", ".2f"), ("recall", ".2f"),
                       ("timing_mean_samples", ".1f"), ("timing_max_abs_samples", ".0f"),
                       ("latency_mean_samples", ".1f"), ("latency_mean_ms", ".0f"),
                       ("attribution", ".2f"), ("wall_s", ".2f")])
    path = write_results("estimator", rows, {"trace_s": float(trace.t_s[-1]), "snaps": len(truth),
                                             "design": THREE_GROUPS, "match_samples": MATCH_SAMPLES,
                                             "period_s": PERIOD_S})
    print(f"results: {path}")
    if not args.no_plot:
        plot(rows, noises, adcs, RESULTS / "estimator.png")
        print(f"plot: {RESULTS / 'estimator.png'}")


def plot(rows, noises, adcs, path) -> None:
    from muaori_ros.plots import pyplot
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for adc, color in zip(adcs, ("tab:red", "tab:blue", "tab:green")):
        for name, style in (("muaori", "-o"), ("ruptures", "--s")):
            chosen = [r for r in rows if r["detector"] == name and r["adc_bits"] == adc]
            label = f"{name}, {adc}-bit"
            axes[0].plot(noises, [r["recall"] for r in chosen], style, color=color, label=label)
            axes[1].plot(noises, [r["precision"] for r in chosen], style, color=color, label=label)
            if name == "muaori":
                axes[2].plot(noises, [r["latency_mean_ms"] for r in chosen], style, color=color,
                             label=label)
    for ax, title in zip(axes, ("recall", "precision", "decision latency, ms (muaori)")):
        ax.set_xlabel("sensor noise, kPa (1 sigma)")
        ax.set_title(title)
        ax.grid(True, lw=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()

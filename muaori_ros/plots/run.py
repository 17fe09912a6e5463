"""Figure of a recorded run: pressure and believed state against time, tip path with targets."""
from __future__ import annotations

import numpy as np

from . import pyplot


def plot_run(run: dict, path: str) -> None:
    """`run` as `commands.plot.read_run` gives it; writes a PNG (or any matplotlib format)."""
    plt = pyplot()
    figure = plt.figure(figsize=(12, 7))
    pressure_axes = figure.add_subplot(2, 2, 1)
    state_axes = figure.add_subplot(2, 2, 3, sharex=pressure_axes)
    tip_axes = figure.add_subplot(1, 2, 2, projection="3d")
    pressure_axes.plot(run["pressure_t_s"], run["pressure_kpa"], lw=0.8, label="sensor")
    for snap_t, snap_p, direction in run["snaps"]:
        pressure_axes.plot(snap_t, snap_p, "v" if direction == "+" else "^", color="tab:red", ms=5)
    pressure_axes.set_ylabel("gauge pressure (kPa)")
    pressure_axes.set_title("pressure (markers: snaps, true)")
    state_axes.step(run["state_t_s"], run["state_bits"], where="post")
    labels = run["state_labels"]
    state_axes.set_yticks(range(len(labels)), labels)
    state_axes.set_xlabel("time (s)")
    state_axes.set_ylabel("believed state")
    tips = np.asarray(run["tips_mm"]).reshape(-1, 3)
    if len(tips):
        tip_axes.plot(tips[:, 0], tips[:, 1], tips[:, 2], lw=0.8, label="tip (believed)")
    targets = np.asarray(run["targets_mm"]).reshape(-1, 3)
    if len(targets):
        tip_axes.scatter(targets[:, 0], targets[:, 1], targets[:, 2], color="tab:green", s=30,
                         label="targets and plan goals")
    tip_axes.set_xlabel("x (mm)")
    tip_axes.set_ylabel("y (mm)")
    tip_axes.set_zlabel("z (mm)")
    tip_axes.legend(loc="upper left")
    figure.suptitle(f"run {run['name']}: {run['design']}")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)

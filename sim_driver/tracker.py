"""Twin of a lab's tip tracker (a camera or motion capture beside the rig), on a simulated run.

From a run's bag on the simulator (`/muaori/sim/snap_events`: which unit snapped when, the
plant's truth; `/muaori/pressure` and `/muaori/pump/status`: the reading and the pump's
rate) and the modules the simulator built (their library), it writes what a tracker would
have recorded: at every `period_s` the tip's position in the base frame and its orientation,
from the true branch of every unit and the cavity pressure (the reading less the tube's
drop `R q`, R the simulator's own), through the library's forward model, with a tracker's
noise (`noise_mm` on each coordinate, `noise_deg` on the orientation) and its clock offset
(`offset_s` added to its times: the tracker's clock is not the rig's). The CSV has the
columns `muaori characterise --tip-track` reads.

A key configuration is where a unit is at its snap (B just before its outward snap, C just
after; E and F at its inward one), whatever pressure that unit snaps at: each unit's keys sit
at its own thresholds (`unit_thresholds_kpa`, the plant's draw: `batch.specimen_truth`), not at
its type's mean. A unit that snaps 1 kPa early has its panel out at C 1 kPa early.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from muaori_ros.io import messages, topics
from muaori_ros.io.bag import read_bag
from muaori_ros.io.pump_log import read_pump_bag
from muaori_ros.model.actuator import Actuator, interpolate_keys
from muaori_ros.model.kinematics import compose_chains, face_angle_rad, module_transforms


def true_branches(bag: str | Path, n_units: int, t_s: np.ndarray) -> np.ndarray:
    """(samples, units) branch of every unit at each time, from the simulator's snaps."""
    branches = np.zeros((len(t_s), n_units), dtype=int)
    for logged in read_bag(bag):
        if logged.topic != topics.SIM_SNAP_EVENTS.name:
            continue
        snap = messages.read_snap_event(logged.decode())
        if 0 <= snap.unit < n_units:
            branches[t_s >= snap.t_s, snap.unit] = 1 if snap.direction == "+" else 0
    return branches


def unit_poses(actuator: Actuator, branches: np.ndarray, pressures_kpa: np.ndarray,
               unit_thresholds_kpa=None):
    """(rotations (m,3,3), tips (m,3)) with each unit on its own branch, its keys at its own
    thresholds ((p+, p-) per unit; None: at its type's means)."""
    m, n = branches.shape
    keys = np.empty((m, n, 3))
    for k, module_type in enumerate(actuator.module_types):
        own = module_type if unit_thresholds_kpa is None else module_type.keys_at(*unit_thresholds_kpa[k])
        for b in np.unique(branches[:, k]):
            on = branches[:, k] == b
            keys[on, k] = interpolate_keys(own, int(b), pressures_kpa[on])
    chirality = np.array([mod.chirality for mod in actuator.design], dtype=float)
    faces = np.array([face_angle_rad(mod.face) if mod.face else 0.0 for mod in actuator.design])
    bent = np.array([mod.face is not None for mod in actuator.design], dtype=float)
    rotations, translations = module_transforms(actuator.geometry, keys[..., 0], keys[..., 1],
                                                keys[..., 2], chirality, faces, bent)
    return compose_chains(rotations, translations)


def _quaternions(rotation: np.ndarray) -> np.ndarray:
    """(m, 4) unit quaternions w, x, y, z of rotation matrices (Shepperd's method, w >= 0)."""
    m = rotation
    trace = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    w = np.sqrt(np.maximum(1.0 + trace, 0.0)) / 2.0
    x = np.copysign(np.sqrt(np.maximum(1.0 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2], 0.0)) / 2.0,
                    m[:, 2, 1] - m[:, 1, 2])
    y = np.copysign(np.sqrt(np.maximum(1.0 - m[:, 0, 0] + m[:, 1, 1] - m[:, 2, 2], 0.0)) / 2.0,
                    m[:, 0, 2] - m[:, 2, 0])
    z = np.copysign(np.sqrt(np.maximum(1.0 - m[:, 0, 0] - m[:, 1, 1] + m[:, 2, 2], 0.0)) / 2.0,
                    m[:, 1, 0] - m[:, 0, 1])
    q = np.stack([w, x, y, z], axis=-1)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def true_tips(actuator: Actuator, bag: str | Path, times_s, *, tube_resistance_kpa_s_per_ml: float,
              unit_thresholds_kpa, log=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rotations, tips mm, cavity pressures kPa) the simulated actuator had at `times_s`:
    every unit on its true branch, its keys at its own thresholds, at the reading less the
    tube's drop."""
    log = read_pump_bag(bag) if log is None else log
    t = np.asarray(times_s, dtype=float)
    flow = np.interp(t, log.t_s, log.flow_ml_min if log.flow_ml_min is not None else np.zeros(len(log)))
    cavity = np.interp(t, log.t_s, log.pressure_kpa) - tube_resistance_kpa_s_per_ml * flow / 60.0
    rotation, tip = unit_poses(actuator, true_branches(bag, len(actuator.design), t), cavity,
                               unit_thresholds_kpa)
    return rotation, tip, cavity


def write_tip_track(actuator: Actuator, bag: str | Path, path: str | Path, *,
                    tube_resistance_kpa_s_per_ml: float, unit_thresholds_kpa, period_s: float = 0.1,
                    noise_mm: float = 0.1, noise_deg: float = 0.1, offset_s: float = 0.0,
                    orientation: bool = True, seed: int = 0) -> Path:
    """The tracker's CSV for a simulated run (see the module docstring)."""
    log = read_pump_bag(bag)
    t = np.arange(math.ceil(log.t_s[0] / period_s), math.floor(log.t_s[-1] / period_s) + 1) * period_s
    rotation, tip, _ = true_tips(actuator, bag, t, log=log, unit_thresholds_kpa=unit_thresholds_kpa,
                                 tube_resistance_kpa_s_per_ml=tube_resistance_kpa_s_per_ml)
    rng = np.random.default_rng(seed)
    tip = tip + rng.normal(0.0, noise_mm, tip.shape)
    columns = ["t_s", "x_mm", "y_mm", "z_mm"]
    data = [t + offset_s, tip[:, 0], tip[:, 1], tip[:, 2]]
    if orientation:
        small = np.radians(rng.normal(0.0, noise_deg, (len(t), 3)))
        angle = np.linalg.norm(small, axis=1)
        axis = small / np.maximum(angle, 1e-300)[:, None]
        k = np.zeros((len(t), 3, 3))
        k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
        k = k - np.swapaxes(k, 1, 2)
        noise = np.eye(3) + np.sin(angle)[:, None, None] * k + (1 - np.cos(angle))[:, None, None] * (k @ k)
        q = _quaternions(rotation @ noise)
        columns += ["qw", "qx", "qy", "qz"]
        data += [q[:, 0], q[:, 1], q[:, 2], q[:, 3]]
    path = Path(path)
    table = np.column_stack(data)
    np.savetxt(path, table, delimiter=",", header=",".join(columns), comments="", fmt="%.6f")
    return path

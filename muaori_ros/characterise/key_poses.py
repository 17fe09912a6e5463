"""Key configurations A-F of each module type from a tip-tracking CSV recorded beside a run.

The tracker (a camera, motion capture) writes `t_s,x_mm,y_mm,z_mm` per sample, the tip's
position in the actuator's base frame, and optionally its orientation as a unit quaternion
`qw,qx,qy,qz`. Its clock is aligned to the log's: the times are taken as given and then
shifted by the lag between the tracker's jumps (where the tip moves most from one sample to
the next) and the snaps the estimator found that the most snaps share (the tip jumps at a
snap; at some, one way, it barely moves).

Each tracked sample is put against the log's cavity pressure and state at its time
(samples where a group is caught half-way, or the tube is relaxing, are left out) and the
keys are fitted by least squares (scipy) to the library's own forward model: the key values
interpolated linearly in pressure between the key pressures (A and D at 0, B and C at the
specimen's own measured p+, E and F at its own p-: a key is the configuration at the snap,
so a specimen that snaps 1 kPa early reaches it 1 kPa early; the type's mean over specimens
stands in where a specimen showed no snap) through the hinge kinematics. Only what the
tracking can tell is fitted: a single module's twist does not move its tip, so without
orientation its phi keys keep the prior library's values (and are said to). The residuals
(tip position, mm; orientation, deg) are reported per key, over the samples nearest it.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from ..errors import MuaoriError
from ..model.actuator import Actuator
from ..model.library import BRANCH_KEYS, KeyConfiguration
from .fits import Summary, summarise
from .specimen_log import SpecimenLog

POSITION_COLUMNS = ("t_s", "x_mm", "y_mm", "z_mm")
ORIENTATION_COLUMNS = ("qw", "qx", "qy", "qz")
FIELDS = ("u_z_mm", "theta_deg", "phi_deg")
# A jump of the tip counts as a snap's where it is this many times the median step.
JUMP_FACTOR = 8.0
# A tracked sample within this long of a snap is left out (the tip is on its way).
SNAP_GUARD_S = 1.0
# A parameter whose effect on the residuals is below this (relative) cannot be fitted.
IDENTIFIABLE = 1e-6


@dataclass
class TipTrack:
    path: str
    t_s: np.ndarray
    tip_mm: np.ndarray                     # (m, 3)
    quaternion: np.ndarray | None          # (m, 4) w, x, y, z


@dataclass
class KeyFit:
    """One specimen's keys: per type, per key, per field (value, standard error); which
    fields were fitted; the clock offset; residuals per key."""

    specimen: str
    values: dict[str, dict[str, dict[str, float]]]
    errors: dict[str, dict[str, dict[str, float]]]
    fitted: dict[str, list[str]]
    offset_s: float
    jumps_matched: int
    residual_mm: dict[str, float]
    residual_deg: dict[str, float]
    samples: int


def read_tip_track(path: str | Path) -> TipTrack:
    """A tracker's CSV; a missing column, a bad number or too few rows is one clear error."""
    path = Path(path)
    try:
        rows = list(csv.DictReader(line for line in path.read_text().splitlines()
                                   if line.strip() and not line.startswith("#")))
    except OSError as exc:
        raise MuaoriError(f"tip track {path}: cannot read it ({exc.strerror or exc})") from None
    if not rows:
        raise MuaoriError(f"tip track {path}: no rows (expected columns {','.join(POSITION_COLUMNS)})")
    header = set(rows[0])
    missing = [c for c in POSITION_COLUMNS if c not in header]
    if missing:
        raise MuaoriError(f"tip track {path}: missing column {missing[0]!r} "
                          f"(expected {','.join(POSITION_COLUMNS)}, optionally {','.join(ORIENTATION_COLUMNS)})")
    oriented = all(c in header for c in ORIENTATION_COLUMNS)
    columns = POSITION_COLUMNS + (ORIENTATION_COLUMNS if oriented else ())
    values = []
    for line, row in enumerate(rows, start=2):
        try:
            numbers = [float(row[c]) for c in columns]
        except (TypeError, ValueError):
            raise MuaoriError(f"tip track {path}: line {line}: not a number in "
                              f"{','.join(columns)}") from None
        if all(math.isfinite(v) for v in numbers):
            values.append(numbers)
    data = np.array(values, dtype=float).reshape(-1, len(columns))
    data = data[np.argsort(data[:, 0], kind="stable")]
    if len(data) < 10:
        raise MuaoriError(f"tip track {path}: {len(data)} usable rows; a fit needs at least 10")
    quaternion = None
    if oriented:
        quaternion = data[:, 4:8] / np.linalg.norm(data[:, 4:8], axis=1, keepdims=True)
    return TipTrack(str(path), data[:, 0], data[:, 1:4], quaternion)


def clock_offset(track: TipTrack, snap_times: list[float]) -> tuple[float, int]:
    """Seconds to add to the tracker's times, and how many snaps agree on it (0, 0 where no
    jump matches a snap): the lag of a snap behind a tracker's jump that the most snaps
    share (to within three samples and half a second), the median of those snaps' lags.

    Not the median of every snap's lag to its nearest jump: a snap the tip does not jump at
    (a small move one way, the estimator's false snap at the end of a fill) lags its nearest
    jump by half a cycle, and with half the snaps such the median fell between the two (90 s
    off on a 3 mm module whose inward snaps barely move its tip)."""
    if len(track.t_s) < 3 or not snap_times:
        return 0.0, 0
    steps = np.linalg.norm(np.diff(track.tip_mm, axis=0), axis=1)
    typical = float(np.median(steps)) or float(np.mean(steps)) or 1e-9
    jumps = track.t_s[1:][steps > JUMP_FACTOR * typical]
    if not len(jumps):
        return 0.0, 0
    snaps = np.asarray(snap_times, dtype=float)
    spread = float(np.median(np.abs(np.diff(track.t_s)))) * 3 + 0.5
    # every snap-jump pair's lag is a candidate; a snap agrees with one if some jump lies
    # within `spread` of it once shifted (the smallest |lag| wins a tie)
    candidates = sorted((snaps[:, None] - jumps[None, :]).ravel(), key=abs)
    best, best_lags = 0.0, np.array([])
    for lag in candidates:
        nearest = snaps - jumps[np.argmin(np.abs(snaps[:, None] - lag - jumps[None, :]), axis=1)]
        agreeing = nearest[np.abs(nearest - lag) <= spread]
        if len(agreeing) > len(best_lags):
            best, best_lags = lag, agreeing
    return float(np.median(best_lags)) if len(best_lags) else best, int(len(best_lags))


def _rotation_from_quaternion(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q.T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def _rotation_angles_deg(r: np.ndarray) -> np.ndarray:
    """(m, 3) rotation vectors (deg) of rotation matrices near the identity."""
    vector = np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], -1) / 2.0
    return np.degrees(vector)


class _KeyModel:
    """The keys of every type of the design as one parameter vector, and the poses it gives."""

    def __init__(self, actuator: Actuator, thresholds: dict[str, tuple[float, float]]):
        self.actuator = actuator
        self.types = {}
        for module_type in actuator.module_types:
            if module_type.name in self.types:
                continue
            own = thresholds.get(module_type.name)
            self.types[module_type.name] = module_type.keys_at(*own) if own else module_type
        self.slots = [(name, key, f) for name, t in self.types.items() for key in t.keys for f in FIELDS]

    def start(self) -> np.ndarray:
        return np.array([getattr(self.types[n].keys[k], f) for n, k, f in self.slots])

    def actuator_for(self, x: np.ndarray) -> Actuator:
        keys: dict[str, dict[str, list[float]]] = {}
        for (name, key, f), value in zip(self.slots, x):
            keys.setdefault(name, {}).setdefault(key, []).append(float(value))
        library = self.actuator.library
        types = dict(library.types)
        for name, module_type in self.types.items():
            types[module_type.delta_mm] = replace(
                module_type, keys={k: KeyConfiguration(*v) for k, v in keys[name].items()})
        return Actuator(self.actuator.design, replace(library, types=types))

    def poses(self, x: np.ndarray, states: np.ndarray, pressures: np.ndarray):
        return self.actuator_for(x).poses(states, pressures)


def specimen_thresholds(actuator: Actuator, log: SpecimenLog,
                        type_means: dict[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
    """Per bistable type, the (p+, p-) this specimen snapped at (its calibration's means over
    its cycles), each side the type's mean in `type_means` where the specimen saw none."""
    out = dict(type_means)
    for group in actuator.diagram.groups:
        own = log.thresholds.get(group.delta_mm, {})
        name = str(group.delta_mm)
        fallback = type_means.get(name, (group.p_plus.mean_kpa, group.p_minus.mean_kpa))
        sides = [own[side].mean_kpa if side in own and own[side].n > 0 and own[side].mean_kpa is not None
                 else default for side, default in zip(("plus", "minus"), fallback)]
        out[name] = (float(sides[0]), float(sides[1]))
    return out


def fit_keys(actuator: Actuator, log: SpecimenLog, track: TipTrack,
             thresholds: dict[str, tuple[float, float]]) -> KeyFit:
    """One specimen's keys from its tracker's samples (see the module docstring)."""
    snaps = [e.snap.t_s for e in log.events]
    offset, matched = clock_offset(track, snaps)
    t = track.t_s + offset
    inside = (t >= log.t_s[0]) & (t <= log.t_s[-1])
    index = np.clip(np.searchsorted(log.t_s, t), 0, len(log.t_s) - 1)
    sizes = np.array([np.sum(actuator.module_groups == i) for i in range(len(actuator.diagram.groups))])
    counts = log.units_out[index]
    whole = np.all((counts == 0) | (counts == sizes), axis=1) if len(sizes) else np.ones(len(t), bool)
    near_snap = np.zeros(len(t), dtype=bool)
    for s in snaps:
        near_snap |= np.abs(t - s) <= SNAP_GUARD_S
    keep = inside & whole & ~near_snap & (log.leg[index] >= 0)
    if np.sum(keep) < 10:
        raise MuaoriError(f"tip track {track.path}: {int(np.sum(keep))} samples fall in specimen "
                          f"{log.specimen}'s run once aligned (offset {offset:.2f} s); a fit needs 10")
    states = (counts[keep] > 0).astype(int) @ (1 << np.arange(len(sizes))) if len(sizes) else np.zeros(int(np.sum(keep)), int)
    pressures = log.cavity_kpa[index][keep]
    tips = track.tip_mm[keep]
    rotations = _rotation_from_quaternion(track.quaternion[keep]) if track.quaternion is not None else None
    model = _KeyModel(actuator, thresholds)

    def residuals(x):
        rotation, tip = model.poses(x, states, pressures)
        out = [(tip - tips).ravel()]
        if rotations is not None:
            out.append(_rotation_angles_deg(np.swapaxes(rotations, 1, 2) @ rotation).ravel())
        return np.concatenate(out)

    x0 = model.start()
    free = _identifiable(residuals, x0)
    solution = least_squares(lambda y: residuals(_full(x0, free, y)), x0[free], method="lm"
                             if np.sum(free) <= len(residuals(x0)) else "trf", x_scale=1.0)
    x = _full(x0, free, solution.x)
    residual = residuals(x)
    dof = max(len(residual) - int(np.sum(free)), 1)
    covariance = float(residual @ residual) / dof * np.linalg.pinv(solution.jac.T @ solution.jac)
    errors_free = np.sqrt(np.maximum(np.diag(covariance), 0.0))
    errors = np.full(len(x), math.nan)
    errors[free] = errors_free
    values: dict = {}
    sds: dict = {}
    fitted: dict = {}
    for (name, key, f), value, error, is_free in zip(model.slots, x, errors, free):
        values.setdefault(name, {}).setdefault(key, {})[f] = float(value)
        sds.setdefault(name, {}).setdefault(key, {})[f] = float(error)
        if is_free:
            fitted.setdefault(name, []).append(f"{key}.{f}")
    per_key_mm, per_key_deg = _residuals_per_key(model, x, states, pressures, tips, rotations)
    return KeyFit(log.specimen, values, sds, fitted, offset, matched, per_key_mm, per_key_deg,
                  int(np.sum(keep)))


def _full(x0: np.ndarray, free: np.ndarray, y: np.ndarray) -> np.ndarray:
    x = x0.copy()
    x[free] = y
    return x


def _identifiable(residuals, x0: np.ndarray) -> np.ndarray:
    """Parameters that move the residuals (the others keep their prior value)."""
    base = residuals(x0)
    scale = max(float(np.linalg.norm(base)), 1.0)
    free = np.zeros(len(x0), dtype=bool)
    for i in range(len(x0)):
        shifted = x0.copy()
        shifted[i] += 1.0
        free[i] = np.linalg.norm(residuals(shifted) - base) > IDENTIFIABLE * scale
    return free


def _residuals_per_key(model: _KeyModel, x, states, pressures, tips, rotations):
    """RMS residuals of the samples nearest each key (on the key's branch, by pressure)."""
    rotation, tip = model.poses(x, states, pressures)
    position = np.linalg.norm(tip - tips, axis=1)
    angle = (np.linalg.norm(_rotation_angles_deg(np.swapaxes(rotations, 1, 2) @ rotation), axis=1)
             if rotations is not None else None)
    first = next(iter(model.types.values()))
    mm, deg = {}, {}
    branch = states & 1 if first.bistable else np.zeros(len(states), int)
    for b, names in BRANCH_KEYS.items():
        if b == 1 and not first.bistable:
            continue
        key_pressures = np.array([first.key_pressures_kpa[k] for k in names])
        on = branch == b
        nearest = np.argmin(np.abs(pressures[on, None] - key_pressures[None, :]), axis=1)
        for j, key in enumerate(names):
            chosen = np.flatnonzero(on)[nearest == j]
            if len(chosen):
                mm[key] = float(np.sqrt(np.mean(position[chosen] ** 2)))
                if angle is not None:
                    deg[key] = float(np.sqrt(np.mean(angle[chosen] ** 2)))
    return mm, deg


def summarise_keys(fits: list[KeyFit], type_name: str) -> dict:
    """A type's keys over specimens (only the fields every specimen's fit could tell)."""
    fitted = set.intersection(*(set(f.fitted.get(type_name, [])) for f in fits)) if fits else set()
    keys: dict[str, dict[str, Summary]] = {}
    for slot in sorted(fitted):
        key, field_name = slot.split(".")
        keys.setdefault(key, {})[field_name] = summarise(
            [f.values[type_name][key][field_name] for f in fits],
            [f.errors[type_name][key][field_name] for f in fits])
    return {"keys": keys,
            "not_fitted": sorted({f"{k}.{fl}" for k in fits[0].values[type_name] for fl in FIELDS} - fitted),
            "residual_mm": {f.specimen: f.residual_mm for f in fits},
            "residual_deg": {f.specimen: f.residual_deg for f in fits},
            "clock_offset_s": {f.specimen: f.offset_s for f in fits},
            "samples": {f.specimen: f.samples for f in fits}}

"""What the inverse design minimises (paper S4): target error Psi, its ordered variant, -theta, -||d||/h.

An objective scores designs from their configuration tips, in structure-of-arrays form:

- `score_tips(tips (3, N, m))`: N designs' tips in the base frame at m configurations;
- `score_local(last (3, c, m), R (s, m, 3, 3), t (s, m, 3))`: s x c designs made of s fixed
  stems (frames R, t at each configuration) each carrying one of c last modules, whose tips
  in their own base frames are `last`. The base-frame tip is `t + R c`, so the distance to a
  target T is `||c - R^T (T - t)||`: the targets move into each stem's frame once per
  configuration instead of every candidate being rotated. That is where the greedy search
  gets its speed. Returns (s, c).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import SearchError

OBJECTIVES = ("psi", "ordered", "theta", "deployment")
# Farther than this (1000 km) a target is a unit mistake, and float64 distances between
# designs' tips would no longer differ by more than rounding.
MAX_TARGET_DISTANCE_MM = 1e9
# The paper uses up to 4 targets; the searches' cost grows with the count (the ordered
# objective's with the count times the configurations squared).
MAX_TARGETS = 100


def parse_target(text: str, position: int = 1) -> np.ndarray:
    """A target `X,Y,Z` in mm; errors name the target."""
    parts = text.split(",")
    if len(parts) != 3:
        raise SearchError(f"target {position} {text!r}: expected three numbers X,Y,Z in mm")
    try:
        point = np.array([float(p) for p in parts])
    except ValueError:
        raise SearchError(f"target {position} {text!r}: coordinates must be numbers (mm)") from None
    return point


def validate_targets(targets) -> np.ndarray:
    """Targets as a finite (M, 3) float array in mm, M >= 1."""
    try:
        array = np.array(targets, dtype=float)
    except (TypeError, ValueError):
        raise SearchError("targets must be points X, Y, Z in mm") from None
    if array.size == 0:
        raise SearchError("give at least one target (X,Y,Z in mm)")
    if array.ndim == 1 and array.shape == (3,):
        array = array[None]
    if array.ndim != 2 or array.shape[1] != 3:
        raise SearchError(f"targets must be points X, Y, Z in mm; got shape {array.shape}")
    if len(array) > MAX_TARGETS:
        raise SearchError(f"at most {MAX_TARGETS} targets, got {len(array)}")
    for i, point in enumerate(array, start=1):
        if not np.all(np.isfinite(point)):
            raise SearchError(f"target {i} {point.tolist()}: coordinates must be finite")
        distance_mm = math.hypot(*point)   # no overflow warning for 1e300
        if distance_mm > MAX_TARGET_DISTANCE_MM:
            raise SearchError(f"target {i} is {distance_mm:.3g} mm from the base: "
                              "targets are in mm (is this in another unit?)")
    return array


def compose_local(last: np.ndarray, rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """Base-frame tips (3, s*c, m) of s stems (R, t) each carrying c last modules (3, c, m)."""
    tips = (np.moveaxis(translations, -1, 0)[:, :, None, :]
            + np.einsum("smij,jcm->iscm", rotations, last, optimize=True))
    return tips.reshape(3, -1, last.shape[2])


def _targets_in_frames(targets, rotations, translations) -> np.ndarray:
    """(s, m, M, 3): R^T (T - t) for each stem and configuration."""
    offsets = targets[None, None, :, :] - translations[:, :, None, :]
    return offsets @ rotations          # row k: (R^T v_k)^T = v_k^T R


def _squared_distances(tips: np.ndarray, targets: np.ndarray, target: int) -> np.ndarray:
    """Squared distances of tips (3, c, m) to one target given per stem and configuration
    (s, m, M, 3): (s, c, m). Plain tips (3, N, m) with targets (1, m, M, 3) give (1, N, m)."""
    x, y, z = tips
    squared = (x[None] - targets[:, None, :, target, 0]) ** 2
    squared += (y[None] - targets[:, None, :, target, 1]) ** 2
    squared += (z[None] - targets[:, None, :, target, 2]) ** 2
    return squared


class Objective:
    """Base: `score_local` composes the tips and falls back on `score_tips`."""

    name = ""

    def context(self, table, diagram):
        """Per-signature data an objective needs beyond the tips (computed once, cached)."""
        return None

    def score_tips(self, tips: np.ndarray, context) -> np.ndarray:
        raise NotImplementedError

    def score_local(self, last, rotations, translations, context) -> np.ndarray:
        tips = compose_local(last, rotations, translations)
        return self.score_tips(tips, context).reshape(len(rotations), last.shape[1])

    def best_configurations(self, tips: np.ndarray, context) -> list[int]:
        """For one design's tips (3, m): the configuration index behind each term of Psi."""
        raise NotImplementedError


@dataclass
class TargetError(Objective):
    """Psi = 1/(M h) sum over targets of the distance to the nearest configuration tip."""

    targets_mm: np.ndarray
    height_mm: float
    name = "psi"

    def __post_init__(self):
        self.targets_mm = validate_targets(self.targets_mm)

    def _score(self, tips, targets):
        """(s, c) for tips (3, c, m) and targets per stem and configuration (s, m, M, 3)."""
        total = np.zeros((len(targets), tips.shape[1]))
        for k in range(len(self.targets_mm)):
            # min of squares then one sqrt per design: the same minimiser, far fewer roots
            total += np.sqrt(_squared_distances(tips, targets, k).min(axis=2))
        return total / (len(self.targets_mm) * self.height_mm)

    def _plain_targets(self, m: int) -> np.ndarray:
        return np.broadcast_to(self.targets_mm, (1, m) + self.targets_mm.shape)

    def score_tips(self, tips, context):
        return self._score(tips, self._plain_targets(tips.shape[2]))[0]

    def score_local(self, last, rotations, translations, context):
        return self._score(last, _targets_in_frames(self.targets_mm, rotations, translations))

    def best_configurations(self, tips, context):
        distances = np.linalg.norm(tips.T[:, None, :] - self.targets_mm[None], axis=-1)  # (m, M)
        return [int(i) for i in distances.argmin(axis=0)]


@dataclass
class OrderedTargetError(TargetError):
    """Psi with the targets met one after another on one monotone fall of pressure (Fig. S17).

    Psi = 1/(M h) min over chains c_1..c_M (each c_k+1 passed on a fall from c_k) of
    sum_k ||d(c_k) - T_k||, solved by dynamic programming over the configurations."""

    name = "ordered"

    def context(self, table, diagram):
        from .configurations import descent_reach
        reach = descent_reach(diagram, table.configurations)
        return [np.flatnonzero(reach[:, c]) for c in range(len(reach))]   # predecessors of c

    def _chain_costs(self, tips, targets, predecessors):
        """(N, m) best cost of meeting all targets with the last one at each configuration, and
        the per-step arg-predecessors (for one design's backtracking). N = s c."""
        m = tips.shape[2]
        cost = np.sqrt(_squared_distances(tips, targets, 0)).reshape(-1, m)
        choices = []
        for k in range(1, len(self.targets_mm)):
            best_before = np.empty_like(cost)
            argbest = np.empty(cost.shape, dtype=np.int64)
            for c, before in enumerate(predecessors):
                candidates = cost[:, before]
                where = candidates.argmin(axis=1)
                argbest[:, c] = before[where]
                best_before[:, c] = np.take_along_axis(candidates, where[:, None], axis=1)[:, 0]
            cost = best_before + np.sqrt(_squared_distances(tips, targets, k)).reshape(-1, m)
            choices.append(argbest)
        return cost, choices

    def _score(self, tips, targets, predecessors=None):
        cost, _ = self._chain_costs(tips, targets, predecessors)
        scores = cost.min(axis=1) / (len(self.targets_mm) * self.height_mm)
        return scores.reshape(len(targets), tips.shape[1])

    def score_tips(self, tips, context):
        return self._score(tips, self._plain_targets(tips.shape[2]), context)[0]

    def score_local(self, last, rotations, translations, context):
        targets = _targets_in_frames(self.targets_mm, rotations, translations)
        return self._score(last, targets, context)

    def best_configurations(self, tips, context):
        cost, choices = self._chain_costs(tips[:, None, :], self._plain_targets(tips.shape[1]),
                                          context)
        chain = [int(cost[0].argmin())]
        for argbest in reversed(choices):
            chain.append(int(argbest[0, chain[-1]]))
        return chain[::-1]


def lean_deg(tips: np.ndarray) -> np.ndarray:
    """theta_act in degrees for tips (3, ...): the angle between d and +z."""
    x, y, z = tips
    return np.degrees(np.arctan2(np.hypot(x, y), z))


@dataclass
class MaxLean(Objective):
    """Psi = -theta_act (deg) of the most leaning configuration."""

    name = "theta"

    def score_tips(self, tips, context):
        return -lean_deg(tips).max(axis=1)

    def best_configurations(self, tips, context):
        return [int(lean_deg(tips).argmax())]


@dataclass
class MaxDeployment(Objective):
    """Psi = -||d||/h of the most deployed configuration."""

    height_mm: float
    name = "deployment"

    def score_tips(self, tips, context):
        return -np.sqrt((tips ** 2).sum(axis=0)).max(axis=1) / self.height_mm

    def best_configurations(self, tips, context):
        return [int(np.sqrt((tips ** 2).sum(axis=0)).argmax())]


def make_objective(name: str, height_mm: float, targets=None) -> Objective:
    """An objective by name; target objectives need targets, the others take none."""
    if name in ("psi", "ordered"):
        if targets is None or np.size(targets) == 0:
            raise SearchError(f"objective {name!r} needs at least one target (X,Y,Z in mm)")
        cls = TargetError if name == "psi" else OrderedTargetError
        return cls(np.asarray(targets, dtype=float), height_mm)
    if name in ("theta", "deployment"):
        if targets is not None and np.size(targets):
            raise SearchError(f"objective {name!r} takes no targets")
        return MaxLean() if name == "theta" else MaxDeployment(height_mm)
    raise SearchError(f"objective must be one of {', '.join(OBJECTIVES)}, got {name!r}")

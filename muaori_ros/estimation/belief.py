"""Belief over an actuator's states, updated by snap events and by sweeps that saw none.

The hidden state is how many units of each group have their panel out (a group of n units
snaps as up to n separate events, docs/model.md, section 6), so the belief is a probability over
count vectors `(k_1..k_g)`, `0 <= k_i <= n_i`. The actuator state of the state diagram
(`2^g`, bit i = group i out) is the mass of the count vectors where every group is all in or
all out; the rest is reported as `partial` (a group caught half-way).

A snap event "+" at compensated pressure p with popped volume dV is explained by: group i
with units still in, m of them snapping at once, with likelihood
`N(p; mu_i+, s_i+) * N(dV; m dV_pop_i, ...) * prior(m)`; or by a false alarm (a small prior
times a flat density), so one spurious event cannot force a wrong state. Thresholds and pop
volumes come from the module library. A "+" event when every group is out in every state
with mass, or one no group explains, is a fault: reported, belief unchanged.

A sweep that reached pressure P without a snap of group i is evidence too. Each unit still
in either had its threshold above P (probability `1 - Phi((P - mu)/s)`, as a ratio over the
highest pressure already accounted for, so repeated sweeps to the same pressure count once),
or its threshold was passed and the detector missed its snap (the caller's miss probability
for the group: its step against the noise, or 1 where the readings did not show that
pressure), or it was passed and the unit did not snap at all (a defect, prior FAILURE_PRIOR).
So a sweep far past a threshold ends with the unit out, unseen, in proportion to how likely
the miss was against the defect; no silence is certainty, and a unit that cannot be missed
(a step far above the noise) is left in with the belief split, not with probability 1.

Hindsight: every update is kept as a transition over count vectors, so once a log is over a
backward pass gives each event's number of units given everything after it too
(`units_in_hindsight`). Two units that let go in one sample look, by their popped volume,
only somewhat more like two than one; that the sweep then went far past the group's
threshold without another snap of it settles it.
"""
from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.special import ndtr

from ..model.actuator import Actuator

# Prior odds of m units of one group snapping in one detected event, relative to one.
MULTI_UNIT_PRIOR = 0.05
# Prior probability that a detected event is not a snap, and its flat density over pressure.
FALSE_ALARM_PRIOR = 1e-4
FALSE_ALARM_DENSITY = 1.0 / 200.0   # per kPa, over the sensor's +-100 kPa
# Prior probability that a unit whose threshold was passed did not snap (a defect).
FAILURE_PRIOR = 1e-3
POP_VOLUME_REL_ERROR = 0.3
# At most this many units of a group are taken to let go in one event.
MAX_UNITS_A_SNAP = 3
# Updates kept for hindsight; older ones are folded into the start (a live node runs for days).
HINDSIGHT_UPDATES = 4096


@dataclass(frozen=True)
class GroupInfo:
    delta_mm: int
    n_units: int
    plus_mean_kpa: float
    plus_spread_kpa: float
    minus_mean_kpa: float
    minus_spread_kpa: float
    pop_volume_ml: float


@dataclass(frozen=True)
class Attribution:
    """What the belief made of one snap event."""

    direction: str
    group: int | None             # index of the most probable group (None: no explanation)
    delta_mm: int | None
    units: int                    # most probable number of units in the event
    probability: float            # posterior probability of that group
    group_probabilities: dict[int, float]   # delta_mm -> probability
    false_alarm_probability: float
    fault: str | None = None


@dataclass
class Belief:
    """Probability over unit-count vectors; see the module docstring."""

    groups: tuple[GroupInfo, ...]
    measurement_kpa: float = 0.5
    fault_sigma: float = 5.0
    counts: np.ndarray = field(init=False)
    probability: np.ndarray = field(init=False)
    faults: list[str] = field(default_factory=list, init=False)
    _accounted: dict = field(default_factory=dict, init=False)
    # Per update since the last reset: ("snap", [(row, target, weight, group, units)...],
    # false-alarm weight), ("unseen", [(row, target, weight, group, units)...], weight of
    # staying per row) or ("extreme", likelihood per row); and the probability it started from.
    _updates: deque = field(default_factory=deque, init=False)
    _start: np.ndarray | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        ranges = [range(g.n_units + 1) for g in self.groups]
        # (a design of plain Kresling modules has no group: one state, the empty count vector)
        self.counts = np.array(list(itertools.product(*ranges)), dtype=int).reshape(
            -1 if self.groups else 1, len(self.groups))
        self.probability = np.zeros(len(self.counts))
        self.reset(0)

    @classmethod
    def for_actuator(cls, actuator: Actuator, **kwargs) -> "Belief":
        groups = []
        for i, group in enumerate(actuator.diagram.groups):
            module_type = actuator.library.module_type(group.delta_mm)
            groups.append(GroupInfo(group.delta_mm, int(np.sum(actuator.module_groups == i)),
                                    group.p_plus.mean_kpa, group.p_plus.spread_kpa,
                                    group.p_minus.mean_kpa, group.p_minus.spread_kpa,
                                    module_type.cavity.pop_volume_ml))
        return cls(tuple(groups), **kwargs)

    # -- setting and reading ----------------------------------------------------------------
    def reset(self, state: int | None) -> None:
        """Certain of `state` (every unit of a set group out), or uniform over states if None."""
        full = self._full_state_index()
        self.probability[:] = 0.0
        if state is None:
            self.probability[list(full.values())] = 1.0 / len(full)
        else:
            self.probability[full[state]] = 1.0
        self._accounted.clear()
        self._updates = deque()
        self._start = self.probability.copy()

    def _full_state_index(self) -> dict[int, int]:
        index = {}
        n = np.array([g.n_units for g in self.groups])
        for row, counts in enumerate(self.counts):
            if np.all((counts == 0) | (counts == n)):
                index[int(sum(1 << i for i, c in enumerate(counts) if c > 0))] = row
        return index

    def state_probabilities(self) -> tuple[np.ndarray, float]:
        """(probability of each of the 2^g states, mass of partial count vectors)."""
        full = self._full_state_index()
        states = np.zeros(1 << len(self.groups))
        for state, row in full.items():
            states[state] = self.probability[row]
        return states, float(max(0.0, 1.0 - states.sum()))

    def most_probable_counts(self) -> tuple[int, ...]:
        return tuple(int(c) for c in self.counts[int(np.argmax(self.probability))])

    def projected_state_probabilities(self) -> np.ndarray:
        """Probability of each of the 2^g states, a group caught half-way counted where most
        of its units are (more than half out = out). Sums to 1; what the state topic carries."""
        return np.bincount(self._state_of_row, weights=self.probability,
                           minlength=1 << len(self.groups))

    @cached_property
    def _row_of_counts(self) -> dict[tuple, int]:
        """The row of each count vector (the counts never change)."""
        return {tuple(c): row for row, c in enumerate(self.counts)}

    @cached_property
    def _state_of_row(self) -> np.ndarray:
        """The state each row of `counts` projects to (the counts never change)."""
        n = np.array([g.n_units for g in self.groups])
        return (2 * self.counts > n).astype(int) @ (1 << np.arange(len(self.groups)))

    def most_probable_state(self) -> int:
        return int(np.argmax(self.projected_state_probabilities()))

    # -- evidence ---------------------------------------------------------------------------
    def threshold(self, i: int, direction: str) -> tuple[float, float]:
        """(mean, sigma) of group i's threshold in a direction, the measurement's error in."""
        return self._threshold(i, direction)

    def _threshold(self, i: int, direction: str) -> tuple[float, float]:
        g = self.groups[i]
        if direction == "+":
            return g.plus_mean_kpa, math.hypot(g.plus_spread_kpa, self.measurement_kpa)
        return g.minus_mean_kpa, math.hypot(g.minus_spread_kpa, self.measurement_kpa)

    def observe_snap(self, direction: str, pressure_kpa: float,
                     popped_volume_ml: float = math.nan, pressure_sd_kpa: float = 0.0) -> Attribution:
        """Update on one detected snap; returns the attribution (with a fault if impossible).
        `pressure_sd_kpa` widens the measurement where the pressure is known only to a span
        (a snap seen across a gap)."""
        if direction not in ("+", "-"):
            raise ValueError(f"direction must be '+' or '-', got {direction!r}")
        false_alarm = FALSE_ALARM_PRIOR * FALSE_ALARM_DENSITY
        live = np.flatnonzero(self.probability > 0)
        prior = self.probability[live]
        # Per live row, its false-alarm entry then each (group, units) it can move by, in
        # that order: the accumulations below add in the order of a loop over them.
        weights, targets, valid, groups_of, units_of = self._snap_moves(
            live, prior, direction, pressure_kpa, popped_volume_ml, pressure_sd_kpa)
        stay = prior * false_alarm
        total_fa = float(np.cumsum(stay)[-1]) if len(stay) else 0.0
        values = np.concatenate([stay[:, None], weights], axis=1)
        rows = np.concatenate([live[:, None], targets], axis=1)
        used = np.concatenate([np.ones((len(live), 1), bool), valid], axis=1)
        new = np.zeros_like(self.probability)
        np.add.at(new, rows[used], values[used])
        moved = weights[valid]
        possible = bool(len(moved))
        g_of, m_of = groups_of[valid], units_of[valid]
        group_mass = np.zeros(len(self.groups))
        np.add.at(group_mass, g_of, moved)
        unit_sum = np.zeros((len(self.groups), MAX_UNITS_A_SNAP))
        np.add.at(unit_sum, (g_of, m_of - 1), moved)
        seen = np.zeros_like(unit_sum, dtype=bool)
        seen[g_of, m_of - 1] = True
        unit_mass = {(int(i), int(m) + 1): float(unit_sum[i, m]) for i, m in zip(*np.nonzero(seen))}
        transitions = list(zip(np.repeat(live, valid.sum(axis=1)).tolist(), targets[valid].tolist(),
                               (moved / np.repeat(prior, valid.sum(axis=1))).tolist(),
                               g_of.tolist(), m_of.tolist()))
        if not possible:
            fault = (f"{'inflation' if direction == '+' else 'deflation'} snap at "
                     f"{pressure_kpa:.2f} kPa but every group is already "
                     f"{'out' if direction == '+' else 'in'}")
            self.faults.append(fault)
            self._record(("snap", [], 1.0))   # explained by nothing: a false alarm
            return Attribution(direction, None, None, 0, 0.0, {}, 1.0, fault)
        total = float(new.sum())
        group_probabilities = {g.delta_mm: float(group_mass[i] / total) for i, g in enumerate(self.groups)}
        fa_probability = total_fa / total
        # Among the groups that could have snapped: the most probable, and when a pressure far
        # from every threshold leaves them all at zero likelihood, the nearest in sigma.
        candidates = sorted({i for i, _ in unit_mass})
        best = max(candidates, key=lambda i: (group_mass[i],
                                              -abs(pressure_kpa - self._threshold(i, direction)[0])
                                              / self._threshold(i, direction)[1]))
        units = max((m for (i, m) in unit_mass if i == best), key=lambda m: unit_mass[(best, m)])
        mean, sd = self._threshold(best, direction)
        fault = None
        if abs(pressure_kpa - mean) > self.fault_sigma * sd or fa_probability > 0.5:
            fault = (f"snap {direction} at {pressure_kpa:.2f} kPa is inconsistent with every group "
                     f"the belief allows (nearest: Delta = {self.groups[best].delta_mm} mm, "
                     f"{mean:.1f} +- {sd:.1f} kPa)")
            self.faults.append(fault)
        self.probability = new / total
        self._record(("snap", transitions, false_alarm))
        for key in [k for k in self._accounted if k[0] == best]:
            del self._accounted[key]
        return Attribution(direction, best, self.groups[best].delta_mm, units,
                           group_probabilities[self.groups[best].delta_mm], group_probabilities,
                           fa_probability, fault)

    def _snap_moves(self, live, prior, direction, pressure_kpa, popped_volume_ml, pressure_sd_kpa):
        """For a snap, per live row and (group i, units m) in loop order (i, then m = 1..3):
        its weight prior * likelihood * MULTI_UNIT_PRIOR^(m-1) (* the popped volume's), the row
        it moves to, whether the row has m units of i left to move, and i and m."""
        G = len(self.groups)
        likelihood = np.zeros(G)
        pop = np.ones((G, MAX_UNITS_A_SNAP))
        for i in range(G):
            mean, sd = self._threshold(i, direction)
            sd = math.hypot(sd, pressure_sd_kpa)
            likelihood[i] = math.exp(-0.5 * ((pressure_kpa - mean) / sd) ** 2) / (sd * math.sqrt(2 * math.pi))
            if math.isfinite(popped_volume_ml):
                for m in range(1, MAX_UNITS_A_SNAP + 1):
                    expected = m * self.groups[i].pop_volume_ml
                    spread = POP_VOLUME_REL_ERROR * expected + 0.1
                    pop[i, m - 1] = math.exp(-0.5 * ((popped_volume_ml - expected) / spread) ** 2)
        multi = np.array([MULTI_UNIT_PRIOR ** (m - 1) for m in range(1, MAX_UNITS_A_SNAP + 1)])
        weight = prior[:, None, None] * likelihood[None, :, None] * multi[None, None, :]
        if math.isfinite(popped_volume_ml):
            weight = weight * pop[None, :, :]
        counts = self.counts[live]
        n_units = np.array([g.n_units for g in self.groups])
        available = n_units[None, :] - counts if direction == "+" else counts
        m = np.arange(1, MAX_UNITS_A_SNAP + 1)
        valid = m[None, None, :] <= available[:, :, None]
        sign = 1 if direction == "+" else -1
        targets = live[:, None, None] + sign * m[None, None, :] * self._strides[None, :, None]
        shape = (len(live), G * MAX_UNITS_A_SNAP)
        groups_of = np.broadcast_to(np.arange(G)[None, :, None], weight.shape).reshape(shape)
        units_of = np.broadcast_to(m[None, None, :], weight.shape).reshape(shape)
        return (weight.reshape(shape), np.where(valid, targets, 0).reshape(shape),
                valid.reshape(shape), groups_of, units_of)

    @cached_property
    def _strides(self) -> np.ndarray:
        """Rows between count vectors one unit apart in each group (itertools.product's order:
        the last group fastest)."""
        sizes = [g.n_units + 1 for g in self.groups]
        return np.array([math.prod(sizes[i + 1:]) for i in range(len(sizes))], dtype=int)

    def observe_sweep_extreme(self, direction: str, pressure_kpa: float,
                              miss_probability=None) -> None:
        """A sweep ("+" rising, "-" falling) reached `pressure_kpa` with no further snap.

        `miss_probability` (one per group, or None: all 0) is the chance that the detector
        missed a snap of the group on this sweep (see the module docstring)."""
        for i in range(len(self.groups)):
            mean, sd = self._threshold(i, direction)
            key = (i, direction)
            previous = self._accounted.get(key)
            sign = 1.0 if direction == "+" else -1.0
            if previous is not None and (pressure_kpa - previous) * sign <= 0:
                continue
            # P(threshold beyond p), in the sweep's direction
            beyond = (lambda p: float(ndtr(-(p - mean) / sd))) if sign > 0 else \
                (lambda p: float(ndtr((p - mean) / sd)))
            denominator = beyond(previous) if previous is not None else 1.0
            self._accounted[key] = pressure_kpa
            if denominator <= 0.0:
                continue
            ratio = min(beyond(pressure_kpa) / denominator, 1.0)
            miss = 0.0 if miss_probability is None else min(max(float(miss_probability[i]), 0.0), 1.0)
            stay = ratio + (1.0 - ratio) * FAILURE_PRIOR
            unseen = (1.0 - ratio) * miss
            remaining = self.counts[:, i] if direction == "-" else \
                self.groups[i].n_units - self.counts[:, i]
            self._snap_unseen(i, stay, unseen, remaining, direction)

    def _snap_unseen(self, i: int, ratio: float, per_unit: float, remaining: np.ndarray,
                     direction: str) -> None:
        """Group i's units still to snap, each stayed (`ratio`: not yet at its threshold, or a
        defect) or snapped unseen (`per_unit`): j of them snapped with C(remaining, j)
        per_unit^j ratio^(remaining - j), none with ratio^remaining."""
        index = self._row_of_counts
        transitions = []
        stay = ratio ** remaining.astype(float)
        for row in np.flatnonzero(self.probability > 0):
            left = int(remaining[row])
            if left == 0:
                continue
            for j in range(1, left + 1):
                weight = math.comb(left, j) * per_unit ** j * ratio ** (left - j)
                if weight <= 0.0:
                    continue
                target = self.counts[row].copy()
                target[i] += j if direction == "+" else -j
                transitions.append((row, index[tuple(target)], weight, i, j))
        # stay >= FAILURE_PRIOR^n > 0 on every row: the update never empties the belief.
        update = ("unseen", transitions, stay)
        self.probability = self._propagate(self.probability, update)
        self._record(update)

    def _record(self, update) -> None:
        self._updates.append(update)
        if len(self._updates) > HINDSIGHT_UPDATES:
            self._start = self._propagate(self._start, self._updates.popleft())

    def units_in_hindsight(self) -> list[tuple[int | None, int, float]]:
        """For each snap update kept (since the last reset, the last HINDSIGHT_UPDATES
        updates at most), in order: (group index, units, their probability) given all the
        evidence, before and after it (forward-backward over the recorded transitions).
        Group None: most probably a false alarm."""
        forward = []
        alpha = self._start.copy()
        for update in self._updates:
            forward.append(alpha)
            alpha = self._propagate(alpha, update)
        beta = np.ones(len(self.counts))
        result = []
        for alpha, update in zip(reversed(forward), reversed(self._updates)):
            if update[0] == "snap":
                _, transitions, false_alarm = update
                mass: dict[tuple[int | None, int], float] = {
                    (None, 0): float(alpha @ beta) * false_alarm}
                for row, target, weight, group, units in transitions:
                    key = (group, units)
                    mass[key] = mass.get(key, 0.0) + alpha[row] * weight * beta[target]
                total = sum(mass.values())
                by_group: dict[int | None, float] = {}
                for (group, _), value in mass.items():
                    by_group[group] = by_group.get(group, 0.0) + value
                group = max(by_group, key=by_group.get)
                units = max((u for g, u in mass if g == group), key=lambda u: mass[(group, u)])
                result.append((group, units, mass[(group, units)] / total if total > 0 else 0.0))
            if update[0] in ("snap", "unseen"):
                _, transitions, stay = update    # a snap's stay is its false-alarm weight
                previous = stay * beta
                for row, target, weight, _, _ in transitions:
                    previous[row] += weight * beta[target]
                beta = previous
            else:
                beta = update[1] * beta
            scale = float(np.max(beta))
            if scale > 0:
                beta = beta / scale
        return result[::-1]

    @staticmethod
    def _propagate(alpha: np.ndarray, update) -> np.ndarray:
        if update[0] == "extreme":
            out = alpha * update[1]
        else:
            _, transitions, stay = update     # a snap's stay is its false-alarm weight
            out = alpha * stay
            for row, target, weight, _, _ in transitions:
                out[target] += alpha[row] * weight
        total = float(out.sum())
        return out / total if total > 0 else out

"""The shared cavity of a stack: total volume against pressure with one branch per unit.

Every module's curve is `rest + popped * dV_pop + elastic(p)`, so the stack's volume is a
constant, plus the popped units' pop volumes, plus the sum of elastic parts, which does not
depend on the branches at all. A snap therefore only shifts volume by one pop volume. The
elastic sum is evaluated with `CavityCurve` (the library's physics); for piecewise-linear
curves it is itself piecewise linear on the union of the knots, which is what the exact
engine needs.

The plant calls these with one pressure at a time thousands of times per simulated minute,
so a Python float takes a scalar path (the `math` module over the distinct curves, no
arrays); arrays take the vectorised one. Both evaluate the same formulas and agree to a few
ULP (tests/test_cavity_forms.py).
"""
from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from functools import cached_property
from typing import Sequence

import numpy as np

from muaori_ros.errors import SimulationError
from muaori_ros.model.hydraulics import FLOOR_COMPLIANCE_FRACTION, FLOOR_RATIO, CavityCurve

from .scalar_solve import solve_increasing


@dataclass(frozen=True)
class PiecewiseLinear:
    """An increasing piecewise-linear function, extended linearly past its end knots."""

    knots: np.ndarray
    values: np.ndarray
    slope_below: float
    slope_above: float

    def piece_slopes(self) -> np.ndarray:
        """Slope of piece j, where piece 0 is below the first knot, piece m past the last."""
        inner = np.diff(self.values) / np.diff(self.knots)
        return np.concatenate(([self.slope_below], inner, [self.slope_above]))

    def piece_of(self, x, going_up: bool = True):
        """Index of the piece holding x (on a knot: the piece in the direction of travel)."""
        side = "right" if going_up else "left"
        return np.searchsorted(self.knots, x, side=side)

    def at(self, x: float) -> float:
        """The function at one float (the scalar path of `__call__`)."""
        knots, values = self.knots, self.values
        if x < knots[0]:
            return float(values[0] + self.slope_below * (x - knots[0]))
        if x > knots[-1]:
            return float(values[-1] + self.slope_above * (x - knots[-1]))
        return float(np.interp(x, knots, values))

    def slope_at(self, x: float) -> float:
        """Slope of the piece holding x, going up (as `piece_of` with going_up)."""
        return self._slopes[bisect_right(self.knots, x)]

    @cached_property
    def _slopes(self) -> list[float]:
        return self.piece_slopes().tolist()

    def __call__(self, x):
        x = np.asarray(x, dtype=float)
        inside = np.interp(x, self.knots, self.values)
        below = self.values[0] + self.slope_below * (x - self.knots[0])
        above = self.values[-1] + self.slope_above * (x - self.knots[-1])
        return np.where(x < self.knots[0], below, np.where(x > self.knots[-1], above, inside))

    def inverse(self, y):
        y = np.asarray(y, dtype=float)
        inside = np.interp(y, self.values, self.knots)
        below = self.knots[0] + (y - self.values[0]) / self.slope_below
        above = self.knots[-1] + (y - self.values[-1]) / self.slope_above
        return np.where(y < self.values[0], below, np.where(y > self.values[-1], above, inside))


class CavityStack:
    """Volume bookkeeping of n modules sharing one cavity (mL, kPa)."""

    def __init__(self, curves: Sequence[CavityCurve]):
        if not curves:
            raise SimulationError("a plant needs at least one module")
        self.n_units = len(curves)
        self.rest_volume_ml = float(sum(c.rest_volume_ml for c in curves))
        self.pop_volumes_ml = np.array([c.pop_volume_ml for c in curves], dtype=float)
        tanh = [c for c in curves if c.form == "tanh"]
        linear = [c for c in curves if c.form == "piecewise_linear"]
        # Units of one type share their elastic curve: evaluate each distinct curve once.
        distinct: dict[tuple, int] = {}
        for c in tanh:
            key = (c.compliance_ml_per_kpa, c.stiffening_plus_kpa, c.stiffening_minus_kpa)
            distinct[key] = distinct.get(key, 0) + 1
        self._tanh = CavityCurve.stack([CavityCurve(0.0, *key) for key in distinct]) if tanh else None
        self._tanh_weights = np.array(list(distinct.values()), dtype=float)
        # (weight, C0, p_c+, p_c-, C0 p_c+, C0 p_c-) per distinct tanh curve: the scalar
        # path's coefficients (C0 p_c is the first product of CavityCurve's expression)
        self._tanh_scalar = tuple((float(w), float(c0), float(plus), float(minus),
                                   float(c0) * float(plus), float(c0) * float(minus))
                                  for (c0, plus, minus), w in distinct.items())
        self.piecewise_linear = self._linear_sum(linear) if linear else None
        self.is_piecewise_linear = not tanh
        nothing = (math.nan, math.nan)
        self._kept_points = (math.nan, nothing, math.nan, nothing)   # (p, scalar_point(p)) twice

    @staticmethod
    def _linear_sum(curves: Sequence[CavityCurve]) -> PiecewiseLinear:
        knots = np.unique(np.concatenate([np.asarray(c.knots_kpa, dtype=float) for c in curves]))
        values = sum(np.asarray(c.elastic_volume_ml(knots)) for c in curves)
        below = sum(float(c.compliance(knots[0] - 1.0)) for c in curves)
        above = sum(float(c.compliance(knots[-1] + 1.0)) for c in curves)
        return PiecewiseLinear(knots, values, below, above)

    def elastic_ml(self, p_kpa):
        """Sum over units of the elastic volume change from rest (branch independent)."""
        if isinstance(p_kpa, float):
            return self.scalar_point(p_kpa)[0]
        p = np.asarray(p_kpa, dtype=float)
        total = np.zeros_like(p)
        if self._tanh is not None:
            total = total + self._tanh.elastic_volume_ml(p[..., None]) @ self._tanh_weights
        if self.piecewise_linear is not None:
            total = total + self.piecewise_linear(p)
        return total

    def compliance(self, p_kpa):
        """d(cavity volume)/dp (mL/kPa) of the whole stack."""
        if isinstance(p_kpa, float):
            return self.scalar_point(p_kpa)[1]
        p = np.asarray(p_kpa, dtype=float)
        total = np.zeros_like(p)
        if self._tanh is not None:
            total = total + self._tanh.compliance(p[..., None]) @ self._tanh_weights
        if self.piecewise_linear is not None:
            slopes = self.piecewise_linear.piece_slopes()
            total = total + slopes[self.piecewise_linear.piece_of(p)]
        return total

    def scalar_point(self, p: float) -> tuple[float, float]:
        """(elastic volume, compliance) at one float: the scalar path, both in one pass.

        The solvers want both wherever they ask (a Newton step takes the residual and the
        slope at the same pressure; the drop in the tube takes the compliance where the
        next solve starts) and the two share the pressure's scaling, so they come together.
        They ask again at a pressure they asked at just before (a Newton step's start is
        the last step's end, a segment's start is the last one's end, a solve's end is one
        of its last two steps) about every other call: the last two answers are kept.
        The expressions are `CavityCurve`'s, on floats (+0.0 and -0.0 compare equal and
        give the same sums; min/max written as comparisons, the same for NaN too)."""
        kept = self._kept_points
        if p == kept[0]:
            return kept[1]
        if p == kept[2]:
            return kept[3]
        elastic = compliance = 0.0
        ratio, floor, tanh, exp = FLOOR_RATIO, FLOOR_COMPLIANCE_FRACTION, math.tanh, math.exp
        for weight, c0, scale_plus, scale_minus, c0_scale_plus, c0_scale_minus in self._tanh_scalar:
            if p >= 0.0:
                x, c0_scale = p / scale_plus, c0_scale_plus
            else:
                x, c0_scale = p / scale_minus, c0_scale_minus
            # inside = min(max(x, -ratio), ratio): the tanh part, the floor's line beyond
            inside = -ratio if -ratio > x else x
            if ratio < inside:
                inside = ratio
            elastic += c0_scale * (tanh(inside) + floor * (x - inside)) * weight
            e = exp(-2.0 * abs(x))
            slope = 4.0 * e / (1.0 + e) ** 2     # sech^2, not below the floor
            if floor > slope:
                slope = floor
            compliance += c0 * slope * weight
        if self.piecewise_linear is not None:
            elastic += self.piecewise_linear.at(p)
            compliance += self.piecewise_linear.slope_at(p)
        point = (elastic, compliance)
        self._kept_points = (p, point, kept[0], kept[1])
        return point

    def popped_ml(self, branches) -> float:
        return float(np.dot(self.pop_volumes_ml, branches))

    def volume_ml(self, p_kpa, branches):
        """Total cavity volume (mL) at cavity pressure p with per-unit branches (0/1)."""
        return self.rest_volume_ml + self.popped_ml(branches) + self.elastic_ml(p_kpa)

    def pressure_for(self, target_ml, node_compliance: float, guess_kpa=0.0):
        """p with `node_compliance * p + elastic(p) = target_ml` (strictly increasing in p).

        Closed form for piecewise-linear curves; safeguarded Newton (vectorised, or on floats
        for one float target) otherwise."""
        scalar = isinstance(target_ml, float)
        if scalar and not self.is_piecewise_linear:
            return solve_increasing(self.scalar_point, node_compliance, target_ml, float(guess_kpa))
        target = np.asarray(target_ml, dtype=float)
        if self.is_piecewise_linear:
            line = self.piecewise_linear
            shifted = PiecewiseLinear(line.knots, line.values + node_compliance * line.knots,
                                      line.slope_below + node_compliance,
                                      line.slope_above + node_compliance)
            return float(shifted.inverse(target)) if scalar else shifted.inverse(target)
        return _solve_increasing(lambda p: node_compliance * p + self.elastic_ml(p),
                                 lambda p: node_compliance + self.compliance(p),
                                 target, np.broadcast_to(np.asarray(guess_kpa, float), target.shape))


def _solve_increasing(function, derivative, target, guess, tol_kpa=1e-12, max_iter=200):
    """Root of function(p) = target for a strictly increasing function, elementwise."""
    p = np.array(guess, dtype=float, copy=True)
    low = np.full_like(p, -np.inf)
    high = np.full_like(p, np.inf)
    for _ in range(max_iter):
        residual = function(p) - target
        low = np.where(residual < 0, p, low)
        high = np.where(residual > 0, p, high)
        step = residual / derivative(p)
        candidate = p - step
        # Newton leaving the bracket (the tanh flattens far out): bisect, or expand outwards.
        finite_bracket = np.isfinite(low) & np.isfinite(high)
        outside = (candidate <= low) | (candidate >= high) | ~np.isfinite(candidate)
        with np.errstate(invalid="ignore"):  # inf - inf where no bracket yet: not selected
            fallback = np.where(finite_bracket, 0.5 * (low + high),
                                np.where(np.isfinite(low), 2 * np.abs(low) + 1,
                                         -2 * np.abs(high) - 1))
        candidate = np.where(outside, fallback, candidate)
        done = (np.abs(candidate - p) <= tol_kpa * (1 + np.abs(p))) | (residual == 0)
        p = np.where(residual == 0, p, candidate)
        if np.all(done):
            return p
    raise SimulationError("cavity pressure did not converge (volume beyond the cavity's range?)")


DEFAULT_KNOTS_KPA = tuple(float(k) for k in range(-60, 61, 5))


def piecewise_linear_library(library, knots_kpa=DEFAULT_KNOTS_KPA):
    """The same library with every cavity curve in `piecewise_linear` form on `knots_kpa`.

    What a library file selects with `cavity.form`; handy for scenes and benchmarks that
    want the exact engine without editing the file."""
    from dataclasses import replace
    types = {key: replace(t, cavity=replace(t.cavity, form="piecewise_linear",
                                            knots_kpa=tuple(float(k) for k in knots_kpa)))
             for key, t in library.types.items()}
    return replace(library, types=types)


# Random streams of a plant's seed, apart from the thresholds' own (np.random.default_rng(seed),
# drawn first and unchanged): a library without cavity spreads gives the runs it always gave.
CAVITY_DRAW_STREAM = 26
THRESHOLD_SCATTER_STREAM = 27
# A drawn cavity number below this fraction of its mean is refused (the spread is too large
# for a normal draw of a positive number).
MIN_DRAWN_FRACTION = 0.2


def unit_cavity_curves(module_types: Sequence, seed: int) -> list[CavityCurve]:
    """Each unit's cavity curve: its type's, or, where the library gives a number a spread
    over specimens (`ModuleType.cavity_spreads`), drawn from N(value, spread) for this unit
    with the plant's seed. Five normals are drawn for every unit, in unit order, so a unit's
    draw does not depend on which numbers of the others have spreads."""
    from dataclasses import replace
    from muaori_ros.model.library import CAVITY_NUMBERS
    rng = np.random.default_rng([seed, CAVITY_DRAW_STREAM])
    curves = []
    for k, module_type in enumerate(module_types):
        normals = rng.standard_normal(len(CAVITY_NUMBERS))
        curve = module_type.cavity
        changes = {}
        for name, z in zip(CAVITY_NUMBERS, normals):
            spread = module_type.cavity_spreads.get(name, 0.0)
            if spread > 0:
                mean = getattr(curve, name)
                value = mean + spread * float(z)
                if not value > MIN_DRAWN_FRACTION * mean:
                    raise SimulationError(
                        f"unit {k}: cavity {name} drawn as {value:.4g} from {mean:.4g} +- "
                        f"{spread:.4g} (seed {seed}): the spread is too large for the number")
                changes[name] = value
        curves.append(replace(curve, **changes) if changes else curve)
    return curves

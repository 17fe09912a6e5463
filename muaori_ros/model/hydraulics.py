"""Cavity volume against pressure for one module, per branch (docs/model.md, section 6).

`V(p, s) = V_rest + s * dV_pop + C0 * p_c * tanh(p / p_c)` with `p_c` = stiffening scale on
the positive or negative side. Smooth (C2 at p = 0, where both sides have slope C0),
strictly increasing, and stiffening towards the structural limits as the module folds flat
under vacuum or reaches full extension. Far past them (where the tanh slope has fallen to
`FLOOR_COMPLIANCE_FRACTION` of C0, |p| > 4.1 p_c) the curve goes on as a straight line of
that slope: what the water and the PDMS wall still give when the origami has nothing left.
So the compliance never reaches zero in floating point (the bare tanh slope underflows
past |p| ~ 370 p_c, and an ODE on the cavity pressure would divide by zero), while inside
the structural limits the curve is the tanh unchanged. All parameters are estimates (the
paper gives no volumes).

Form `piecewise_linear` is the same estimated curve interpolated linearly between knot
pressures (and extended with the end pieces' slopes): a library can select it so that the
simulator's exact piecewise engine applies (each piece is a linear RC network with a closed
form). It is an approximation of the tanh estimate, not a second model.

The fields may be NumPy arrays of equal length (see `stack`): every method then broadcasts
over modules, so a stack of n modules is evaluated in one call.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

# estimate: the wall and water compliance left when the module is folded flat or fully
# extended, as a fraction of the rest compliance C0. The tanh slope falls to it at
# |p| / p_c = acosh(1 / sqrt(f)) = 4.1, far outside every structural limit of the library.
FLOOR_COMPLIANCE_FRACTION = 1e-3
FLOOR_RATIO = float(np.arccosh(1.0 / np.sqrt(FLOOR_COMPLIANCE_FRACTION)))
CURVE_FORMS = ("tanh", "piecewise_linear")


@dataclass(frozen=True)
class CavityCurve:
    rest_volume_ml: float
    compliance_ml_per_kpa: float
    stiffening_plus_kpa: float
    stiffening_minus_kpa: float
    pop_volume_ml: float = 0.0
    form: str = "tanh"
    knots_kpa: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.form not in CURVE_FORMS:
            raise ValueError(f"cavity curve form {self.form!r}: expected one of {CURVE_FORMS}")
        if self.form == "piecewise_linear":
            knots = np.asarray(self.knots_kpa, dtype=float)
            if knots.ndim != 1 or len(knots) < 2 or not np.all(np.diff(knots) > 0):
                raise ValueError("a piecewise_linear cavity curve needs >= 2 increasing knots")

    @classmethod
    def stack(cls, curves: Sequence["CavityCurve"]) -> "CavityCurve":
        """One curve whose fields are arrays over `curves` (same form and knots required)."""
        forms = {(c.form, tuple(c.knots_kpa)) for c in curves}
        if len(forms) != 1:
            raise ValueError("only curves of one form and one set of knots can be stacked")
        arrays = {name: np.array([getattr(c, name) for c in curves], dtype=float)
                  for name in ("rest_volume_ml", "compliance_ml_per_kpa", "stiffening_plus_kpa",
                               "stiffening_minus_kpa", "pop_volume_ml")}
        return replace(curves[0], **arrays)

    def _scale(self, p_kpa):
        return np.where(np.asarray(p_kpa) >= 0.0, self.stiffening_plus_kpa, self.stiffening_minus_kpa)

    def _tanh_elastic(self, p_kpa):
        scale = self._scale(p_kpa)
        x = np.asarray(p_kpa) / scale
        inside = np.clip(x, -FLOOR_RATIO, FLOOR_RATIO)     # beyond: the floor's straight line
        return self.compliance_ml_per_kpa * scale * (
            np.tanh(inside) + FLOOR_COMPLIANCE_FRACTION * (x - inside))

    def _pieces(self, p_kpa):
        """Knot volumes of the elastic part, piece index and slopes for the linear form."""
        knots = np.asarray(self.knots_kpa, dtype=float)
        at_knots = self._tanh_elastic(knots[:, None] if np.ndim(self.compliance_ml_per_kpa)
                                      else knots)
        at_knots = at_knots.T if np.ndim(self.compliance_ml_per_kpa) else at_knots
        slopes = np.diff(at_knots, axis=-1) / np.diff(knots)
        index = np.clip(np.searchsorted(knots, p_kpa, side="right") - 1, 0, len(knots) - 2)
        return knots, at_knots, slopes, index

    def elastic_volume_ml(self, p_kpa):
        """Volume change from rest on branch s0 (mL), the shape both branches share."""
        if self.form == "tanh":
            return self._tanh_elastic(p_kpa)
        knots, at_knots, slopes, index = self._pieces(p_kpa)
        return (np.take(at_knots, index, axis=-1) + np.take(slopes, index, axis=-1)
                * (np.asarray(p_kpa) - knots[index]))

    def volume_ml(self, p_kpa, popped):
        """Cavity volume (mL) at gauge pressure `p_kpa` on branch s1 if `popped` else s0."""
        return (self.rest_volume_ml + np.where(popped, self.pop_volume_ml, 0.0)
                + self.elastic_volume_ml(p_kpa))

    def compliance(self, p_kpa):
        """dV/dp (mL/kPa): C0 at rest, falling to the floor f C0 as the module stiffens."""
        if self.form == "piecewise_linear":
            _, _, slopes, index = self._pieces(p_kpa)
            return np.take(slopes, index, axis=-1)
        x = np.asarray(p_kpa) / self._scale(p_kpa)
        return self.compliance_ml_per_kpa * np.maximum(_sech_squared(x), FLOOR_COMPLIANCE_FRACTION)


def _sech_squared(x):
    """1 / cosh(x)^2 without overflow: 4 e^(-2|x|) / (1 + e^(-2|x|))^2."""
    e = np.exp(-2.0 * np.abs(x))
    return 4.0 * e / (1.0 + e) ** 2

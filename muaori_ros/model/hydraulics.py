"""Cavity volume against pressure for one module, per branch (MODEL.md section 6).

`V(p, s) = V_rest + s * dV_pop + C0 * p_c * tanh(p / p_c)` with `p_c` = stiffening scale on
the positive or negative side. Smooth (C2 at p = 0, where both sides have slope C0),
strictly increasing, and stiffening towards the structural limits: it saturates as the
module folds flat under vacuum or reaches full extension. All parameters are estimates
(the paper gives no volumes). The closed-form inverse lets a volume-controlled simulator
find the pressure after a snap without iterating.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CavityCurve:
    rest_volume_ml: float
    compliance_ml_per_kpa: float
    stiffening_plus_kpa: float
    stiffening_minus_kpa: float
    pop_volume_ml: float = 0.0

    def _scale(self, p_kpa):
        return np.where(np.asarray(p_kpa) >= 0.0, self.stiffening_plus_kpa, self.stiffening_minus_kpa)

    def volume_ml(self, p_kpa, popped):
        """Cavity volume (mL) at gauge pressure `p_kpa` on branch s1 if `popped` else s0."""
        scale = self._scale(p_kpa)
        return (self.rest_volume_ml + np.where(popped, self.pop_volume_ml, 0.0)
                + self.compliance_ml_per_kpa * scale * np.tanh(np.asarray(p_kpa) / scale))

    def compliance(self, p_kpa):
        """dV/dp (mL/kPa): C0 at rest, falling towards zero as the module stiffens."""
        scale = self._scale(p_kpa)
        return self.compliance_ml_per_kpa / np.cosh(np.asarray(p_kpa) / scale) ** 2

    def volume_span_ml(self) -> tuple[float, float]:
        """Open interval of elastic volume change (below, above rest) the curve can take."""
        return (-self.compliance_ml_per_kpa * self.stiffening_minus_kpa,
                self.compliance_ml_per_kpa * self.stiffening_plus_kpa)

"""Hard limits of the pump, enforced where the pump is driven, whatever it is told.

The guard sees every command and every pressure reading and pumped volume, and says when
the pump must stop: pressure at or past a limit while pumping towards it (or the sensor
saturated that way), pumped volume at a limit while pumping further, no valid pressure for
longer than the watchdog allows while running, a rate above the maximum, or a command that
does not read. A trip latches: the pump stays stopped, refusing flow commands, until a
reset command; pumping *away* from a crossed limit is allowed after the reset, pumping
towards it trips again at once. A halt command trips it on purpose (an operator's stop).
A flow command is refused (stop, no latch change) while the guard has not yet seen a fresh
valid pressure -- it never runs blind.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ParameterError


@dataclass(frozen=True)
class SafetyLimits:
    """Units at the human edge: kPa gauge, mL net pumped (+ = into the actuator), mL/min, s."""

    max_pressure_kpa: float = 60.0
    min_pressure_kpa: float = -60.0
    max_volume_ml: float = 25.0
    min_volume_ml: float = -25.0
    max_rate_ml_min: float = 30.0
    stale_pressure_s: float = 0.5

    def __post_init__(self):
        values = vars(self)
        bad = [k for k, v in values.items() if not math.isfinite(v)]
        if bad:
            raise ParameterError(f"pump limits must be finite: {', '.join(bad)}")
        if not self.min_pressure_kpa < 0.0 < self.max_pressure_kpa:
            raise ParameterError("pump limits need min_pressure_kpa < 0 < max_pressure_kpa, got "
                                 f"{self.min_pressure_kpa:g} and {self.max_pressure_kpa:g}")
        if not self.min_volume_ml < 0.0 < self.max_volume_ml:
            raise ParameterError("pump limits need min_volume_ml < 0 < max_volume_ml, got "
                                 f"{self.min_volume_ml:g} and {self.max_volume_ml:g}")
        if not (self.max_rate_ml_min > 0 and self.stale_pressure_s > 0):
            raise ParameterError("pump limits need max_rate_ml_min > 0 and stale_pressure_s > 0")


@dataclass(frozen=True)
class Decision:
    """What to do with a command: run at flow_ml_min (0 = stop); trip = latch this reason;
    refused = why a flow command was not obeyed without latching."""

    flow_ml_min: float
    trip: str | None = None
    refused: str | None = None


class PumpGuard:
    def __init__(self, limits: SafetyLimits):
        self.limits = limits
        self.latched: str | None = None
        self.pressure_kpa = math.nan
        self.pressure_t_s: float | None = None
        self.saturated: str | None = None      # "high" / "low" after a saturated reading
        self.volume_ml = 0.0

    # -- inputs ------------------------------------------------------------------------------
    def on_pressure(self, t_s: float, status: str, pressure_kpa: float) -> None:
        if status == "valid":
            self.pressure_kpa, self.pressure_t_s, self.saturated = pressure_kpa, t_s, None
        elif status == "saturated_high":
            self.saturated = "high"
        elif status == "saturated_low":
            self.saturated = "low"

    def on_volume(self, volume_ml: float) -> None:
        self.volume_ml = volume_ml

    def trip(self, reason: str) -> None:
        self.latched = self.latched or reason

    # -- decisions ---------------------------------------------------------------------------
    def violation(self, now_s: float, flow_ml_min: float) -> str | None:
        """Why running at flow_ml_min now is not allowed, or None."""
        if flow_ml_min == 0.0:
            return None
        lim = self.limits
        if abs(flow_ml_min) > lim.max_rate_ml_min:
            return f"rate {flow_ml_min:g} mL/min exceeds the limit {lim.max_rate_ml_min:g} mL/min"
        if self.pressure_t_s is None:
            return "no valid pressure reading yet"
        age = now_s - self.pressure_t_s
        if age > lim.stale_pressure_s:
            return f"pressure stale: no valid reading for {age:.3g} s (limit {lim.stale_pressure_s:g} s)"
        p, v = self.pressure_kpa, self.volume_ml
        if flow_ml_min > 0:
            if self.saturated == "high":
                return "pressure sensor saturated high while infusing"
            if p >= lim.max_pressure_kpa:
                return f"pressure {p:.2f} kPa reached the limit {lim.max_pressure_kpa:g} kPa"
            if v >= lim.max_volume_ml:
                return f"pumped volume {v:.3f} mL reached the limit {lim.max_volume_ml:g} mL"
        else:
            if self.saturated == "low":
                return "pressure sensor saturated low while withdrawing"
            if p <= lim.min_pressure_kpa:
                return f"pressure {p:.2f} kPa reached the limit {lim.min_pressure_kpa:g} kPa"
            if v <= lim.min_volume_ml:
                return f"pumped volume {v:.3f} mL reached the limit {lim.min_volume_ml:g} mL"
        return None

    def command(self, now_s: float, mode: str, flow_ml_min: float) -> Decision:
        if mode == "reset":
            self.latched = None
            return Decision(0.0)
        if mode == "stop":
            return Decision(0.0)
        if mode == "halt":
            return Decision(0.0, trip="halt commanded (an operator's stop)")
        if self.latched:
            return Decision(0.0, refused=f"safety stop latched ({self.latched}); send a reset first")
        if abs(flow_ml_min) > self.limits.max_rate_ml_min:
            return Decision(0.0, trip=f"invalid command: {self.violation(now_s, flow_ml_min)}")
        why = self.violation(now_s, flow_ml_min)
        if why is None:
            return Decision(flow_ml_min)
        if self.pressure_t_s is None:
            return Decision(0.0, refused=why)
        return Decision(0.0, trip=why)

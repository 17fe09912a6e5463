"""What each Harvard Apparatus pump model can do: syringe diameters, pusher speeds, forces.

One place for every part that needs a pump's limits (the pump twin, the driver, the nodes
and verbs that check a rate before they ask for it): `model_limits(model)` gives a
`PumpModelLimits`, whose `rate_range_ml_min(diameter_mm)` is the model's rate range with
that syringe and whose `check_diameter`, `check_force`, `check_rate` raise PumpLimitError.

It is also the one source of the fastest rate the stack asks of a pump it does not know yet:
`fastest_rate_ml_min()` is the fastest the simulated pump's model (`SIMULATED_MODEL`, the
paper's Pump 33 DDS) runs with the largest syringe it takes. The simulated plant's
`max_flow_ml_min` and the users' rate check (`muaori_ros.pump_rates`) read it here, so the
simulator, its twins and the verbs cannot disagree on what a pump runs at; `is_rate` is the
one test of what a rate is (a finite number, not a bool) for all of them.

Pump 11 Elite, from its User's Manual (publication 5420-002 Rev C), p. 8: 15,360 microsteps
per turn of the lead screw, 0.069 um each; step periods 26 us to 27.5 s; pusher travel
0.15 um/min to 159.00 mm/min; syringes 0.5 ul to 60 ml; flow 1.28 pl/min (0.5 ul syringe) to
25.99 ml/min (10 ml) and 88.28 ml/min (60 ml). The manual gives no diameter range. The pump's
own `metrics` answer, as flowchem's Elite11 driver quotes it from a real pump, does: 0.1 to
33 mm (the manual's syringe table, p. 59, runs from 0.103 to 32.573 mm), with a 24 threads
per inch lead screw and a low speed limit of 27 s per microstep. The manual's 27.5 s and its
own 1.28 pl/min disagree (27.5 s gives 1.25 pl/min with the 0.103 mm syringe it names); 27 s
gives 1.28 pl/min, so the model takes 27 s. With these the flows of p. 8 come out to 0.05 %
(tests/test_pump_twin.py).

The other models' numbers are estimates (no manual page at hand) and say so in `source`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import PumpLimitError

# Pump 11 Elite mechanics (see the module docstring for the pages).
ELITE_MICROSTEP_MM = 25.4 / 24.0 / 15360.0     # 24 TPI lead screw, 15,360 microsteps a turn
ELITE_FASTEST_STEP_S = 26e-6
ELITE_SLOWEST_STEP_S = 27.0


def is_rate(value) -> bool:
    """A rate in mL/min is a finite int or float (not a bool); its range is the caller's."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class PumpModelLimits:
    """A pump model's limits. Diameters in mm, pusher speeds in mm/min, rates in mL/min."""

    model: str
    diameter_mm: tuple[float, float]
    speed_mm_min: tuple[float, float]
    force_percent: tuple[int, int]
    source: str

    def check_diameter(self, diameter_mm: float) -> None:
        low, high = self.diameter_mm
        if not isinstance(diameter_mm, (int, float)) or not low <= diameter_mm <= high:
            raise PumpLimitError(f"syringe diameter {diameter_mm!r} mm outside the {self.model}'s "
                                 f"range {low:g} to {high:g} mm")

    def check_force(self, force_percent: float) -> None:
        """The pusher force setting, in percent of the model's maximum."""
        low, high = self.force_percent
        if not is_rate(force_percent) or not low <= force_percent <= high:
            raise PumpLimitError(f"force {force_percent!r} % outside the {self.model}'s range "
                                 f"{low} to {high} %")

    def rate_range_ml_min(self, diameter_mm: float) -> tuple[float, float]:
        """(lowest, highest) rate in mL/min with a syringe of this inner diameter: the pusher
        speed range times the plunger's area."""
        self.check_diameter(diameter_mm)
        area_mm2 = math.pi * diameter_mm ** 2 / 4.0
        return area_mm2 * self.speed_mm_min[0] * 1e-3, area_mm2 * self.speed_mm_min[1] * 1e-3

    @property
    def fastest_ml_min(self) -> float:
        """The fastest rate (mL/min) with the largest syringe the model takes."""
        return self.rate_range_ml_min(self.diameter_mm[1])[1]

    def check_rate(self, rate_ml_min: float, diameter_mm: float) -> None:
        low, high = self.rate_range_ml_min(diameter_mm)
        if not is_rate(rate_ml_min) or not low <= rate_ml_min <= high:
            raise PumpLimitError(f"rate {rate_ml_min!r} mL/min outside the {self.model}'s range "
                                 f"{low:.4g} to {high:.4g} mL/min with a {diameter_mm:g} mm syringe")


ELITE = PumpModelLimits(
    "elite", diameter_mm=(0.1, 33.0),
    speed_mm_min=(ELITE_MICROSTEP_MM / ELITE_SLOWEST_STEP_S * 60.0,
                  ELITE_MICROSTEP_MM / ELITE_FASTEST_STEP_S * 60.0),
    force_percent=(1, 100),
    source="Pump 11 Elite User's Manual 5420-002 p. 8 (speeds), p. 54 (force); the pump's "
           "metrics answer as flowchem records it (diameters, 27 s slowest step)")

# Estimates: no manual page at hand for these models' limits.
_ESTIMATED = dict(diameter_mm=(0.1, 50.0), speed_mm_min=(1.0e-4, 160.0), force_percent=(1, 100),
                  source="estimate (no manual page at hand)")
PUMP_MODELS = {"elite": ELITE,
               "pump33dds": PumpModelLimits("pump33dds", **_ESTIMATED),
               "phd_ultra": PumpModelLimits("phd_ultra", **_ESTIMATED),
               "model33": PumpModelLimits("model33", **_ESTIMATED)}


# The model the simulated pump stands in for: the paper's pump, the serial twin's default.
SIMULATED_MODEL = "pump33dds"


def model_limits(model: str) -> PumpModelLimits:
    """The limits of a pump model by its name (`PumpIdentity.model`)."""
    try:
        return PUMP_MODELS[model]
    except KeyError:
        raise PumpLimitError(f"no limits known for pump model {model!r}; known: "
                             f"{', '.join(sorted(PUMP_MODELS))}") from None


def fastest_rate_ml_min(model: str = SIMULATED_MODEL) -> float:
    """The fastest rate (mL/min) a model runs with any syringe it takes: by default the
    simulated pump's, the ceiling of every rate the stack is asked for before it knows the
    pump (the hardware driver then checks the identified model's range for its syringe)."""
    return model_limits(model).fastest_ml_min

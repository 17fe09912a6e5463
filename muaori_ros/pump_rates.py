"""The pump rates a command may ask for: one check, against the pump model's limits.

Every verb and node that takes a rate (`plan --flow`, `sim --rate`, the planner's and the
sequencer's `flow_ml_min`, the sweep's `rate_ml_min`) checks it here, so a rate no pump runs
at (`--flow 1e12`, "predicted 0.0 s") is refused where it is given, in the same words. The
limit is the pump models' own (`muaori_ros.drivers.pump_models.fastest_rate_ml_min`: the
simulated pump's model with its largest syringe, which the simulated plant and its Harvard
twins run at too), never copied: when the model's numbers change, the check follows. The
hardware driver checks a rate again against the identified pump's range for its syringe.
"""
from __future__ import annotations

from .drivers.pump_models import SIMULATED_MODEL, fastest_rate_ml_min, is_rate
from .errors import MuaoriError


def max_rate_ml_min() -> float:
    """The fastest rate (mL/min) the pump model runs, either way."""
    return fastest_rate_ml_min()


def check_rate(name: str, rate_ml_min: float, error: type[MuaoriError] = MuaoriError, *,
               zero_ok: bool = False) -> float:
    """`rate_ml_min` if a pump runs at it: finite, > 0 (>= 0 with `zero_ok`) and at most the
    pump model's fastest; else `error` naming `name` (an option or parameter as the user
    wrote it) and the limit."""
    fastest = max_rate_ml_min()
    if not is_rate(rate_ml_min) or not (rate_ml_min >= 0 if zero_ok else rate_ml_min > 0) \
            or rate_ml_min > fastest:
        raise error(f"{name} must be {'>= 0' if zero_ok else '> 0'} and at most the pump's "
                    f"{fastest:g} mL/min (pump model {SIMULATED_MODEL!r} with its largest "
                    f"syringe), got {rate_ml_min!r}")
    return float(rate_ml_min)

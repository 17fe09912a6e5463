"""The pump rates a command may ask for: one check, against the pump model's limits.

Every verb and node that takes a rate (`plan --flow`, `sim --rate`, the planner's and the
sequencer's `flow_ml_min`, the sweep's `rate_ml_min`) checks it here, so a rate no pump runs
at (`--flow 1e12`, "predicted 0.0 s") is refused where it is given, in the same words. The
limit is read from where the pump model keeps it (today the simulated pump's
`sim_driver.parameters.PlantParameters.max_flow_ml_min`, the fastest the plant and its
Harvard twins run), never copied: when the model's number changes, the check follows.
"""
from __future__ import annotations

import dataclasses
import math

from .errors import MuaoriError


def max_rate_ml_min() -> float:
    """The fastest rate (mL/min) the pump model runs, either way."""
    from sim_driver.parameters import PlantParameters
    return float(next(f.default for f in dataclasses.fields(PlantParameters)
                      if f.name == "max_flow_ml_min"))


def check_rate(name: str, rate_ml_min: float, error: type[MuaoriError] = MuaoriError, *,
               zero_ok: bool = False) -> float:
    """`rate_ml_min` if a pump runs at it: finite, > 0 (>= 0 with `zero_ok`) and at most the
    pump model's fastest; else `error` naming `name` (an option or parameter as the user
    wrote it) and the limit."""
    fastest = max_rate_ml_min()
    low_ok = rate_ml_min >= 0 if zero_ok else rate_ml_min > 0
    if isinstance(rate_ml_min, bool) or not isinstance(rate_ml_min, (int, float)) \
            or not math.isfinite(rate_ml_min) or not low_ok or rate_ml_min > fastest:
        raise error(f"{name} must be {'>= 0' if zero_ok else '> 0'} and at most the pump's "
                    f"{fastest:g} mL/min, got {rate_ml_min!r}")
    return float(rate_ml_min)

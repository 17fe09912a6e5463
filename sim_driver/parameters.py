"""Scene parameters of the simulated hydraulic plant, with their checks.

Units are in the names (mL, kPa, s, mL/min). The defaults are estimates for the paper's
bench: 1 m of 1/16" ID tubing with water (Poiseuille: about 6.4 kPa s/mL, so about +1 kPa
at the sensor at 10 mL/min), soft tubing and fittings lumped at the pump side (time constant
R C about 0.026 s), a 60 mL syringe half full. None of them is from the paper.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from muaori_ros.drivers.pump_models import fastest_rate_ml_min
from muaori_ros.errors import SimulationError

WATER_VISCOSITY_PA_S = 1.0e-3    # at 20 degC
WATER_COMPRESSIBILITY_PER_KPA = 4.6e-7
MODES = ("auto", "quasi-static", "dynamic")
METHODS = ("auto", "exact", "LSODA", "Radau", "BDF", "RK45", "DOP853")
SENSOR_POSITIONS = ("pump", "cavity")


def poiseuille_resistance(length_m: float, inner_diameter_mm: float,
                          viscosity_pa_s: float = WATER_VISCOSITY_PA_S) -> float:
    """Laminar tube resistance in kPa s / mL: 128 mu L / (pi D^4)."""
    if not (length_m > 0 and inner_diameter_mm > 0 and viscosity_pa_s > 0):
        raise SimulationError("tube length, inner diameter and viscosity must be > 0")
    d_m = inner_diameter_mm * 1e-3
    pa_s_per_m3 = 128.0 * viscosity_pa_s * length_m / (math.pi * d_m ** 4)
    return pa_s_per_m3 * 1e-9        # Pa s / m^3 -> kPa s / mL


def water_compliance(volume_ml: float) -> float:
    """Compliance (mL/kPa) of a rigid volume of water: its compressibility alone."""
    return volume_ml * WATER_COMPRESSIBILITY_PER_KPA


@dataclass(frozen=True)
class Faults:
    """Faults of a scene; the defaults are a healthy bench."""

    stall_at_pumped_ml: float | None = None     # occlusion: the pump stalls at this net volume
    leak_ml_min: float = 0.0                    # water lost from the cavity at a constant rate
    break_unit: int | None = None               # index of a unit that breaks...
    break_pressure_kpa: float = math.inf        # ...when the cavity pressure reaches this
    break_leak_ml_min: float = 0.0              # leak a broken unit adds (it is torn)

    def check(self, n_units: int) -> None:
        _finite_or_none("faults.stall_at_pumped_ml", self.stall_at_pumped_ml)
        _nonnegative("faults.leak_ml_min", self.leak_ml_min)
        _nonnegative("faults.break_leak_ml_min", self.break_leak_ml_min)
        if math.isnan(self.break_pressure_kpa):
            raise SimulationError("faults.break_pressure_kpa must be a number, got nan")
        if self.break_unit is not None and not 0 <= self.break_unit < n_units:
            raise SimulationError(f"faults.break_unit {self.break_unit}: the design has units "
                                  f"0..{n_units - 1}")


@dataclass(frozen=True)
class PlantParameters:
    """Everything about a scene's hydraulics except the actuator itself."""

    tube_resistance_kpa_s_per_ml: float = poiseuille_resistance(1.0, 1.5875)
    node_compliance_ml_per_kpa: float = 0.004
    syringe_capacity_ml: float = 60.0
    syringe_fill_ml: float | None = None        # water in it at start (None: half, so the
                                                # plant can both inflate and pull a vacuum)
    max_flow_ml_min: float = fastest_rate_ml_min()  # the simulated pump model's fastest
    stall_pressure_kpa: float = 200.0           # |p| at the pump that the drive cannot exceed
    sensor_position: str = "pump"
    mode: str = "auto"
    method: str = "auto"                        # dynamic engine
    output_period_s: float = 0.01               # the sensor's sample period
    quasi_static_ratio: float = 0.1             # quasi-static when R C <= ratio * period
    rtol: float = 1e-8
    atol_kpa: float = 1e-7
    max_step_s: float = math.inf
    max_rhs_evaluations: int = 2_000_000        # per advance(): a stiff solver never needs it
    thresholds_kpa: tuple[tuple[float, float], ...] | None = None  # per unit (p+, p-) override
    initial_unit_states: tuple[int, ...] | None = None
    snap_margin_kpa: float = 1e-6               # anti-Zeno: p+ - p- and post-snap clearance
    dry_start: bool = False                     # the cavity mounted empty, vented: primed by the pump
    faults: Faults = field(default_factory=Faults)

    @property
    def tube_time_constant_s(self) -> float:
        """Upper bound of the tube time constant R C1 (the cavity only shortens it)."""
        return self.tube_resistance_kpa_s_per_ml * self.node_compliance_ml_per_kpa

    @property
    def initial_fill_ml(self) -> float:
        return 0.5 * self.syringe_capacity_ml if self.syringe_fill_ml is None else self.syringe_fill_ml

    def check(self, n_units: int) -> None:
        """Refuse a scene that cannot be simulated, naming the parameter."""
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and math.isnan(value):
                raise SimulationError(f"plant parameter {f.name} is NaN")
        _positive("tube_resistance_kpa_s_per_ml", self.tube_resistance_kpa_s_per_ml)
        _positive("node_compliance_ml_per_kpa", self.node_compliance_ml_per_kpa)
        _positive("syringe_capacity_ml", self.syringe_capacity_ml)
        if not 0.0 <= self.initial_fill_ml <= self.syringe_capacity_ml:
            raise SimulationError(f"syringe_fill_ml {self.initial_fill_ml} must lie in "
                                  f"[0, syringe_capacity_ml = {self.syringe_capacity_ml}]")
        _positive("max_flow_ml_min", self.max_flow_ml_min)
        _positive("stall_pressure_kpa", self.stall_pressure_kpa, allow_inf=True)
        _positive("output_period_s", self.output_period_s)
        _positive("quasi_static_ratio", self.quasi_static_ratio)
        _positive("rtol", self.rtol)
        _positive("atol_kpa", self.atol_kpa)
        _positive("max_step_s", self.max_step_s, allow_inf=True)
        if self.max_rhs_evaluations < 1:
            raise SimulationError("max_rhs_evaluations must be >= 1")
        for name, value, allowed in (("sensor_position", self.sensor_position, SENSOR_POSITIONS),
                                     ("mode", self.mode, MODES), ("method", self.method, METHODS)):
            if value not in allowed:
                raise SimulationError(f"{name} {value!r}: expected one of {', '.join(allowed)}")
        if self.mode == "quasi-static" and self.method != "auto":
            raise SimulationError(f"method {self.method!r} is a dynamic engine: mode "
                                  "quasi-static integrates nothing (use mode dynamic or auto)")
        if self.thresholds_kpa is not None:
            if len(self.thresholds_kpa) != n_units:
                raise SimulationError(f"thresholds_kpa has {len(self.thresholds_kpa)} entries, "
                                      f"the design {n_units} units")
            for k, pair in enumerate(self.thresholds_kpa):
                if len(pair) != 2 or not all(math.isfinite(v) for v in pair):
                    raise SimulationError(f"thresholds_kpa[{k}] must be two finite numbers (p+, p-)")
        if self.initial_unit_states is not None:
            if (len(self.initial_unit_states) != n_units
                    or set(self.initial_unit_states) - {0, 1}):
                raise SimulationError(f"initial_unit_states must be {n_units} values of 0 or 1")
        _nonnegative("snap_margin_kpa", self.snap_margin_kpa)
        if not isinstance(self.dry_start, bool):
            raise SimulationError(f"dry_start must be true or false, got {self.dry_start!r}")
        self.faults.check(n_units)


def check_seed(seed, where: str = "seed") -> int:
    """A random seed as numpy takes it: an integer >= 0 (refused with a SimulationError)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise SimulationError(f"{where} must be an integer >= 0, got {seed!r}")
    return int(seed)


def _positive(name: str, value, allow_inf: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value) \
            or value <= 0 or (math.isinf(value) and not allow_inf):
        raise SimulationError(f"plant parameter {name} must be a finite number > 0, got {value!r}")


def _nonnegative(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or value < 0:
        raise SimulationError(f"{name} must be a finite number >= 0, got {value!r}")


def _finite_or_none(name: str, value) -> None:
    if value is not None and (not isinstance(value, (int, float)) or not math.isfinite(value)):
        raise SimulationError(f"{name} must be a finite number or None, got {value!r}")

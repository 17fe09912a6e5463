"""The simulated hydraulic plant: syringe pump, tubing, one shared cavity of snapping modules.

A hybrid system (docs/numerics.md, docs/model.md, section 6). Continuous: the pump-side pressure `p1`
and the cavity pressure `pa` (see `engines`). Discrete: one branch per unit, 0 (panel in)
or 1 (out). Each bistable unit has its own thresholds, drawn once from the library's mean
and spread with the scene's seed, so a group snaps as several events. A snap is a guard
plus a reset: the fluid volume is kept and the cavity pressure jumps to the new branch
(down on an outward snap, up on an inward one).

Each unit's cavity curve is its type's, or drawn for the unit with the seed where the library
gives its numbers a spread over specimens (`cavity.unit_cavity_curves`); a unit whose type
gives a `spread_within_specimen` snaps at a threshold drawn anew for every snap about its own
(drawn once), as a real module scatters from cycle to cycle. With `dry_start` the cavity
starts empty and vented (a specimen mounted dry): the first water fills it at 0 kPa, the air
leaving by the vent, until it holds its rest volume and the vent closes (`primed`).

Anti-Zeno by construction: a segment never starts on a satisfied guard (snaps due at an
instant are resolved first, lowest threshold then lowest index, at most 2n + 2 of them),
and after a reset the unit must lie strictly inside its new branch or the scene is refused.

Usage (the interface the pump/sensor twins and the estimator tests rely on):

    plant = Plant(actuator, PlantParameters(), seed=1)
    plant.set_flow(10.0)              # mL/min, + infuse, - withdraw, 0 stop
    snaps = plant.advance(30.0)       # -> list[SnapEvent] until t = 30 s
    plant.sensor_pressure_kpa, plant.pumped_volume_ml, plant.unit_states
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from muaori_ros.errors import SimulationError
from muaori_ros.drivers.pump_models import is_rate
from muaori_ros.control.planner import structural_limits_kpa
from muaori_ros.model.actuator import Actuator

from .cavity import THRESHOLD_SCATTER_STREAM, CavityStack, unit_cavity_curves
from .engines import (ExactEngine, IvpEngine, Levels, QuasiStaticEngine, Segment,
                      StepBudgetExceeded)
from .parameters import PlantParameters, check_seed

log = logging.getLogger(__name__)

__all__ = ["Plant", "SnapEvent", "FaultEvent", "PlantParameters", "StepBudgetExceeded"]


@dataclass(frozen=True)
class SnapEvent:
    """One unit snapping: direction "+" out (on inflation), "-" in (on deflation).

    `pressure_kpa` is the cavity pressure at which the unit snapped (its own threshold);
    the sensor saw `sensor_pressure_kpa` then, and the cavity jumped to
    `pressure_after_kpa`."""

    t_s: float
    unit: int
    delta_mm: float
    direction: str
    pressure_kpa: float
    sensor_pressure_kpa: float = math.nan
    pressure_after_kpa: float = math.nan


@dataclass(frozen=True)
class FaultEvent:
    """Something the scene's faults or limits did: a stall, a unit breaking."""

    t_s: float
    kind: str           # "stall", "break" or "structural"
    detail: str


class Plant:
    """Pump -> tubing -> cavity, advanced in time under a piecewise-constant flow command."""

    def __init__(self, actuator: Actuator, parameters: PlantParameters | None = None,
                 seed: int = 0):
        self.parameters = params = parameters if parameters is not None else PlantParameters()
        self.actuator = actuator
        self.seed = check_seed(seed)
        n = len(actuator.design)
        params.check(n)
        self.n_units = n
        self.delta_mm = tuple(m.delta_mm for m in actuator.design)
        self.bistable = np.array([t.bistable for t in actuator.module_types], dtype=bool)
        self.unit_cavities = tuple(unit_cavity_curves(actuator.module_types, self.seed))
        self.cavity = CavityStack(self.unit_cavities)
        self._scatter = self._threshold_scatter()
        self.p_plus, self.p_minus = self._thresholds()
        # Each unit's own thresholds, about which it scatters from snap to snap (if it does).
        self.unit_threshold_means_kpa = tuple(zip(self.p_plus.tolist(), self.p_minus.tolist()))
        self._snaps_of_unit = np.zeros((n, 2), dtype=int)     # (out, in) snaps so far
        if self._scatter is not None:
            for k in np.flatnonzero(self.bistable):
                self._scatter_threshold(int(k), "+")
                self._scatter_threshold(int(k), "-")
        self._p_plus_list, self._p_minus_list = self.p_plus.tolist(), self.p_minus.tolist()
        self.p_plus.flags.writeable = self.p_minus.flags.writeable = False   # the lists mirror them
        self._branches = np.array(params.initial_unit_states or (0,) * n, dtype=int)
        if np.any(self._branches[~self.bistable]):
            raise SimulationError("initial_unit_states: a K module has no popped state")
        self.mode, self.engine, self.mode_reason = self._choose_engine()
        self.events_enabled = bool(np.any(self.bistable))

        self._t = 0.0
        self._p1 = self._pa = 0.0
        self._flow = 0.0                  # mL/s actually pumped (0 while stalled)
        self._commanded = 0.0             # mL/s last commanded
        self._pumped = 0.0
        self._leaked = 0.0
        self._stalled = False
        self._structural_fault: FaultEvent | None = None
        self.structural_limits_kpa = structural_limits_kpa(actuator)
        self._broken = np.zeros(n, dtype=bool)
        self._snappable: _Snappable | None = None   # what the discrete state implies, until it changes
        self._levels_memo: tuple | None = None      # (until, Levels), until the flow or a unit changes
        fill = params.initial_fill_ml
        self._syringe_ends_ml = (fill, fill - params.syringe_capacity_ml)   # pumped when empty, full
        # Air in a cavity mounted dry: water fills it at 0 kPa until none is left (primed).
        self._air_ml = float(self.cavity.volume_ml(0.0, self._branches)) if params.dry_start else 0.0
        self._initial_fluid_ml = self.fluid_volume_ml
        self.snaps: list[SnapEvent] = []
        self.faults: list[FaultEvent] = []
        self.stats = {"segments": 0, "steps": 0, "rhs_evaluations": 0, "resets": 0}
        self.stopped_at_level = False
        self._recorder: _Recorder | None = None

    # -- construction ------------------------------------------------------------------------
    def _threshold_scatter(self) -> np.ndarray | None:
        """Per unit, the (p+, p-) spread of its own scatter from snap to snap (None: none)."""
        if self.parameters.thresholds_kpa is not None:
            return None
        within = np.array([(t.p_plus.spread_within_kpa, t.p_minus.spread_within_kpa)
                           if t.bistable else (0.0, 0.0) for t in self.actuator.module_types])
        return within if np.any(within > 0) else None

    def _scatter_threshold(self, unit: int, direction: str) -> None:
        """Draw the threshold of the unit's next snap in `direction` about its own, from a
        stream of the seed, the unit and the snap's number (so the same however the solver
        steps)."""
        side = 0 if direction == "+" else 1
        count = int(self._snaps_of_unit[unit, side])
        z = np.random.default_rng([self.seed, THRESHOLD_SCATTER_STREAM, unit, side, count]).standard_normal()
        value = self.unit_threshold_means_kpa[unit][side] + self._scatter[unit, side] * float(z)
        plus, minus = (value, self.p_minus[unit]) if side == 0 else (self.p_plus[unit], value)
        if not minus < 0.0 < plus:
            raise SimulationError(f"unit {unit}: threshold {direction} drawn as {value:.3f} kPa "
                                  f"for its snap {count + 1} (seed {self.seed}): its scatter "
                                  "from snap to snap is too large for p- < 0 < p+")
        array = self.p_plus if side == 0 else self.p_minus
        writeable = array.flags.writeable
        array.flags.writeable = True
        array[unit] = value
        array.flags.writeable = writeable
        if hasattr(self, "_p_plus_list"):
            (self._p_plus_list if side == 0 else self._p_minus_list)[unit] = value

    def _thresholds(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-unit (p+, p-) kPa: the override, else drawn N(mean, spread) in unit order
        (the part of the spread a unit has from snap to snap left out: it is drawn at each
        snap, `_scatter_threshold`)."""
        n, params = self.n_units, self.parameters
        plus = np.full(n, math.inf)
        minus = np.full(n, -math.inf)
        if params.thresholds_kpa is not None:
            for k, (p_plus, p_minus) in enumerate(params.thresholds_kpa):
                if self.bistable[k]:
                    plus[k], minus[k] = p_plus, p_minus
        else:
            rng = np.random.default_rng(self.seed)
            for k, module_type in enumerate(self.actuator.module_types):
                draw = rng.standard_normal(2)   # drawn for every unit: K units keep the stream
                if module_type.bistable:
                    plus[k] = module_type.p_plus.mean_kpa + _between(module_type.p_plus) * draw[0]
                    minus[k] = module_type.p_minus.mean_kpa + _between(module_type.p_minus) * draw[1]
        for k in np.flatnonzero(self.bistable):
            if not minus[k] < 0.0 < plus[k]:
                raise SimulationError(f"unit {k}: thresholds p+ = {plus[k]:.3f}, p- = {minus[k]:.3f} "
                                      "kPa must satisfy p- < 0 < p+ (seed "
                                      f"{self.seed}; spread too large?)")
            if plus[k] - minus[k] <= params.snap_margin_kpa:
                raise SimulationError(f"unit {k}: p+ - p- must exceed the snap margin")
        return plus, minus

    def _choose_engine(self):
        params = self.parameters
        r, c1 = params.tube_resistance_kpa_s_per_ml, params.node_compliance_ml_per_kpa
        tau = params.tube_time_constant_s
        limit = params.quasi_static_ratio * params.output_period_s
        if params.mode == "quasi-static":
            mode, reason = "quasi-static", "forced"
        elif params.mode == "dynamic":
            mode, reason = "dynamic", "forced"
        elif tau <= limit:
            mode, reason = "quasi-static", (f"tube time constant {tau:.3g} s <= "
                                            f"{params.quasi_static_ratio:g} x output period "
                                            f"{params.output_period_s:g} s")
        else:
            mode, reason = "dynamic", (f"tube time constant {tau:.3g} s > "
                                       f"{params.quasi_static_ratio:g} x output period "
                                       f"{params.output_period_s:g} s")
        if mode == "quasi-static":
            if params.method != "auto":   # auto chose quasi-static: say the method is unused
                reason += f"; method {params.method} unused (it applies in dynamic mode)"
            return mode, QuasiStaticEngine(self.cavity, r, c1), reason
        method = params.method
        if method == "auto":
            method = "exact" if self.cavity.is_piecewise_linear else "LSODA"
        if method == "exact":
            return mode, ExactEngine(self.cavity, r, c1), reason
        return mode, IvpEngine(self.cavity, r, c1, method, params.rtol, params.atol_kpa,
                               params.max_step_s, params.max_rhs_evaluations), reason

    # -- state -------------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        return self._t

    @property
    def pumped_volume_ml(self) -> float:
        """Net volume the syringe displaced since start (+ infused)."""
        return self._pumped

    @property
    def syringe_remaining_ml(self) -> float:
        """Water left in the syringe to infuse."""
        return self._syringe_ends_ml[0] - self._pumped

    @property
    def leaked_volume_ml(self) -> float:
        return self._leaked

    @property
    def cavity_pressure_kpa(self) -> float:
        return self._pa

    @property
    def pump_pressure_kpa(self) -> float:
        return self._p1

    @property
    def sensor_pressure_kpa(self) -> float:
        """True gauge pressure at the sensor position (no sensor noise)."""
        return self._p1 if self.parameters.sensor_position == "pump" else self._pa

    @property
    def unit_states(self) -> tuple[int, ...]:
        return tuple(int(b) for b in self._branches)

    @property
    def broken_units(self) -> tuple[int, ...]:
        return tuple(int(k) for k in np.flatnonzero(self._broken))

    @property
    def stalled(self) -> bool:
        """The pump is not moving: a stall, or the latched structural fault."""
        return self._stalled or self._structural_fault is not None

    @property
    def structural_fault(self) -> FaultEvent | None:
        """The cavity reached a structural limit of the library: latched for good."""
        return self._structural_fault

    @property
    def flow_ml_min(self) -> float:
        """Flow actually pumped now (0 while stalled)."""
        return self._flow * 60.0

    @property
    def commanded_flow_ml_min(self) -> float:
        return self._commanded * 60.0

    @property
    def fluid_volume_ml(self) -> float:
        """Water in node and cavity: kept by every snap, changed only by pump and leak."""
        return (self.parameters.node_compliance_ml_per_kpa * self._p1
                + float(self.cavity.volume_ml(self._pa, self._branches)) - self._air_ml)

    @property
    def primed(self) -> bool:
        """The cavity is full of water (always, unless the scene mounted it dry)."""
        return self._air_ml <= 0.0

    @property
    def air_volume_ml(self) -> float:
        """Air left in a cavity mounted dry (0 once primed)."""
        return self._air_ml

    @property
    def volume_balance_error_ml(self) -> float:
        """Fluid volume now minus what pump and leak account for (integration error)."""
        return self.fluid_volume_ml - (self._initial_fluid_ml + self._pumped - self._leaked)

    @property
    def thresholds_kpa(self) -> tuple[tuple[float, float], ...]:
        return tuple((float(a), float(b)) for a, b in zip(self.p_plus, self.p_minus))

    def describe(self) -> dict:
        """Which mode and engine run this scene, and why."""
        return {"mode": self.mode, "engine": self.engine.name, "reason": self.mode_reason,
                "tube_time_constant_s": self.parameters.tube_time_constant_s,
                "output_period_s": self.parameters.output_period_s,
                "events": "on" if self.events_enabled else "none (no bistable module)",
                "sensor_position": self.parameters.sensor_position}

    # -- commands ----------------------------------------------------------------------------
    def set_flow(self, flow_ml_min: float) -> None:
        """Command the pump: + infuse, - withdraw, 0 stop; effective from now.

        A new command clears a stall latch; if the cause persists the pump stalls again."""
        if not is_rate(flow_ml_min):
            raise SimulationError(f"flow must be a finite number of mL/min, got {flow_ml_min!r}")
        if abs(flow_ml_min) > self.parameters.max_flow_ml_min:
            raise SimulationError(f"flow {flow_ml_min} mL/min exceeds the pump's "
                                  f"{self.parameters.max_flow_ml_min} mL/min")
        self._commanded = flow_ml_min / 60.0
        if self._structural_fault is not None:
            return      # latched: the pump stays stopped whatever it is told
        self._stalled = False
        self._apply_flow(self._commanded)
        self._check_stall()

    def _apply_flow(self, flow: float) -> None:
        self._flow = flow
        self._levels_memo = None
        if self._air_ml > 0.0:       # vented: the cavity at 0 kPa, the tube's drop R Q at once
            p1 = self.parameters.tube_resistance_kpa_s_per_ml * flow
            # the node's water comes out of (or goes back to) the cavity
            self._air_ml = max(0.0, self._air_ml + self.parameters.node_compliance_ml_per_kpa
                               * (p1 - self._p1))
            self._p1, self._pa = p1, 0.0
            return
        if not self.engine.dynamic:  # the resistive drop R Q follows the flow at once
            self._p1, self._pa = self.engine.project(self._p1, self._pa, flow,
                                                     self._leak_rate())

    def _stall(self, reason: str) -> None:
        self._stalled = True
        self._apply_flow(0.0)
        self.faults.append(FaultEvent(self._t, "stall", reason))
        log.info("t = %.6g s: pump stalled (%s)", self._t, reason)

    def _check_stall(self) -> bool:
        """Stall now if the pump is pushing against a limit it has reached."""
        if self._flow == 0.0:
            return False
        params, faults = self.parameters, self.parameters.faults
        infusing = self._flow > 0
        remaining = self._syringe_ends_ml[0] - self._pumped     # syringe_remaining_ml
        reason = None
        if infusing and remaining <= 0.0:
            reason = "syringe empty"
        elif not infusing and remaining >= params.syringe_capacity_ml:
            reason = "syringe full"
        elif faults.stall_at_pumped_ml is not None and (
                (infusing and 0 <= faults.stall_at_pumped_ml <= self._pumped)
                or (not infusing and 0 > faults.stall_at_pumped_ml >= self._pumped)):
            reason = f"occlusion at {faults.stall_at_pumped_ml:g} mL pumped"
        elif infusing and self._p1 >= params.stall_pressure_kpa:
            reason = f"over-pressure {self._p1:.2f} kPa"
        elif not infusing and self._p1 <= -params.stall_pressure_kpa:
            reason = f"vacuum limit {self._p1:.2f} kPa"
        if reason:
            self._stall(reason)
        return reason is not None

    # -- time ----------------------------------------------------------------------------------
    def advance(self, t_end_s: float, until_sensor_kpa: float | None = None,
                until_stalled: bool = False) -> list[SnapEvent]:
        """Run to `t_end_s` under the current command; the snaps on the way, in order.

        With `until_sensor_kpa`, stop early when the sensor pressure reaches that level in
        the direction of the flow (pressure-triggered reversal); `stopped_at_level` tells.
        With `until_stalled`, stop as soon as the pump is stalled (or the plant faulted)."""
        if not isinstance(t_end_s, (int, float)) or not math.isfinite(t_end_s):
            raise SimulationError(f"advance: end time must be finite, got {t_end_s!r}")
        if t_end_s < self._t:
            raise SimulationError(f"advance: end time {t_end_s} s is before now ({self._t} s)")
        if until_sensor_kpa is not None and not math.isfinite(until_sensor_kpa):
            raise SimulationError("advance: until_sensor_kpa must be finite")
        new_snaps: list[SnapEvent] = []
        self.stopped_at_level = False
        budget = 100 * (self.n_units + 2) + 1000
        while True:
            # Inside the quiet band no break, snap or structural limit is due: the checks
            # below would all return at once (the common case: once before and once after
            # every segment).
            snappable = self._snappable or self._snappable_units()
            if not snappable.quiet_low < self._pa < snappable.quiet_high:
                new_snaps.extend(self._resolve_instant())
                self._check_structural_limits()
            if self._flow != 0.0:
                self._check_stall()
            if until_stalled and self.stalled:
                break
            if until_sensor_kpa is not None and self._level_reached(until_sensor_kpa):
                self.stopped_at_level = True
                break
            if self._t >= t_end_s:
                break
            budget -= 1
            if budget < 0:
                raise SimulationError("advance: too many segments in one call (Zeno behaviour?)")
            self._run_segment(t_end_s, until_sensor_kpa)
        self.snaps.extend(new_snaps)
        return new_snaps

    def _level_reached(self, level: float) -> bool:
        p = self.sensor_pressure_kpa
        return (self._flow > 0 and p >= level) or (self._flow < 0 and p <= level)

    def _check_structural_limits(self) -> None:
        """Latch the structural fault when the cavity reaches a limit of the library.

        Beyond it the module is folded flat or torn and the cavity curve no longer holds, so
        the plant stops there (pump stopped, leak stopped: nothing is integrated past it)."""
        if self._structural_fault is not None:
            return
        low, high = self.structural_limits_kpa
        if low < self._pa < high:
            return
        side = "maximum" if self._pa >= high else "minimum"
        limit = high if self._pa >= high else low
        self._structural_fault = FaultEvent(
            self._t, "structural", f"cavity at {self._pa:.2f} kPa reached the structural "
                                   f"{side} {limit:g} kPa of the modules")
        self.faults.append(self._structural_fault)
        self._unit_changed()
        self._stalled = True
        self._apply_flow(0.0)
        log.info("t = %.6g s: %s", self._t, self._structural_fault.detail)

    def _leak_rate(self) -> float:
        return (self._snappable or self._snappable_units()).leak_rate

    def _eligible(self) -> np.ndarray:
        return self.bistable & ~self._broken

    def _snappable_units(self) -> _Snappable:
        """What the discrete state (branches, broken units, the structural latch) implies,
        kept until it changes (`_unit_changed`): the plant asks at every segment."""
        if self._snappable is None:
            units = [(j, b, plus, minus) for j, (b, plus, minus, ok) in enumerate(zip(
                self._branches.tolist(), self._p_plus_list, self._p_minus_list,
                self._eligible().tolist())) if ok]
            up, down = math.inf, -math.inf
            for _, branch, plus, minus in units:
                if branch == 0:
                    up = min(up, plus)
                else:
                    down = max(down, minus)
            faults = self.parameters.faults
            broken = int(np.sum(self._broken))
            latched = self._structural_fault is not None
            leak = 0.0 if latched else (faults.leak_ml_min
                                        + faults.break_leak_ml_min * float(broken)) / 60.0
            quiet_low, quiet_high = down, up
            if faults.break_unit is not None and not self._broken[faults.break_unit]:
                quiet_high = min(quiet_high, faults.break_pressure_kpa)
            if not latched:
                quiet_low = max(quiet_low, self.structural_limits_kpa[0])
                quiet_high = min(quiet_high, self.structural_limits_kpa[1])
            self._snappable = _Snappable(units, up, down, leak, quiet_low, quiet_high)
        return self._snappable

    def _unit_changed(self) -> None:
        """A unit snapped or broke, or the structural latch closed: what depends on it goes."""
        self._snappable = None
        self._levels_memo = None

    def _levels(self, until: float | None) -> Levels:
        """The segment's levels, kept while the flow, the units and `until` stay."""
        memo = self._levels_memo
        if memo is not None and memo[0] == until:
            return memo[1]
        snappable = self._snappable_units()
        cavity_up, cavity_down = snappable.lowest_out, snappable.highest_in
        faults = self.parameters.faults
        if faults.break_unit is not None and not self._broken[faults.break_unit]:
            cavity_up = min(cavity_up, faults.break_pressure_kpa)
        if self._structural_fault is None:
            cavity_down = max(cavity_down, self.structural_limits_kpa[0])
            cavity_up = min(cavity_up, self.structural_limits_kpa[1])
        pump_up, pump_down = math.inf, -math.inf
        if self._flow > 0:
            pump_up = self.parameters.stall_pressure_kpa
        elif self._flow < 0:
            pump_down = -self.parameters.stall_pressure_kpa
        if until is not None and self._flow != 0:
            on_pump = self.parameters.sensor_position == "pump"
            if self._flow > 0 and on_pump:
                pump_up = min(pump_up, until)
            elif self._flow > 0:
                cavity_up = min(cavity_up, until)
            elif on_pump:
                pump_down = max(pump_down, until)
            else:
                cavity_down = max(cavity_down, until)
        levels = Levels(cavity_up, cavity_down, pump_up, pump_down)
        self._levels_memo = (until, levels)
        return levels

    def _volume_limit_time(self) -> float:
        """Time from now when a volume limit (syringe end, occlusion) is reached."""
        flow = self._flow
        if flow == 0.0:
            return math.inf
        pumped = self._pumped
        dt = ((self._syringe_ends_ml[0] if flow > 0 else self._syringe_ends_ml[1]) - pumped) / flow
        stall_at = self.parameters.faults.stall_at_pumped_ml
        if stall_at is not None and (stall_at - pumped) * flow > 0:
            dt = min(dt, (stall_at - pumped) / flow)
        return dt

    def _run_vented_segment(self, t_end_s: float) -> None:
        """A dry cavity filling at 0 kPa (the air leaves by the vent), until it is full, the
        pump reaches a volume limit, or t_end. Then the vent is closed: the curve holds."""
        t0, flow = self._t, self._flow
        leak = self.parameters.faults.leak_ml_min / 60.0
        dt_volume = self._volume_limit_time()
        inflow = flow - leak
        dt_full = self._air_ml / inflow if inflow > 0 else math.inf
        t1 = min(t_end_s, t0 + dt_volume, t0 + dt_full)
        p1 = self._p1
        segment = Segment(t1, p1, 0.0, None, lambda times: (np.full(np.shape(times), p1),
                                                            np.zeros(np.shape(times))))
        self.stats["segments"] += 1
        if self._recorder is not None:
            self._recorder.record(self, t0, segment)
        dt = t1 - t0
        self._pumped += flow * dt
        self._leaked += leak * dt
        if t0 + dt_volume <= t1:
            self._pumped = self._pumped_limit_value()
        self._t = t1
        if t0 + dt_full <= t1:
            self._air_ml = 0.0
            log.info("t = %.6g s: cavity primed (%.3f mL pumped)", t1, self._pumped)
            if not self.engine.dynamic:
                self._p1, self._pa = self.engine.project(self._p1, self._pa, flow, self._leak_rate())
        else:
            self._air_ml -= inflow * dt

    def _run_segment(self, t_end_s: float, until: float | None) -> None:
        if self._air_ml > 0.0:
            self._run_vented_segment(t_end_s)
            return
        t0 = self._t
        dt_volume = self._volume_limit_time()
        t1 = min(t_end_s, t0 + dt_volume)
        volume_limited = t0 + dt_volume <= t_end_s
        leak = self._leak_rate()
        segment = self.engine.segment(t0, t1, self._p1, self._pa, self._flow, leak,
                                      self._levels(until))
        stats = self.stats
        stats["segments"] += 1
        if segment.steps:
            stats["steps"] += segment.steps
            stats["rhs_evaluations"] += segment.rhs_evaluations
        if self._recorder is not None:
            self._recorder.record(self, t0, segment)
        dt = segment.t_end - t0
        self._pumped += self._flow * dt
        self._leaked += leak * dt
        if volume_limited and segment.hit is None:  # land exactly on the limit
            self._pumped = self._pumped_limit_value()
        self._t, self._p1, self._pa = segment.t_end, segment.p1, segment.pa
        if not (math.isfinite(self._p1) and math.isfinite(self._pa)):
            raise SimulationError(f"non-finite pressure at t = {self._t} s ({self.engine.name})")

    def _pumped_limit_value(self) -> float:
        candidates = [self._syringe_ends_ml[0] if self._flow > 0 else self._syringe_ends_ml[1]]
        stall_at = self.parameters.faults.stall_at_pumped_ml
        if stall_at is not None:
            candidates.append(stall_at)
        return min(candidates, key=lambda v: abs(v - self._pumped))

    def _resolve_instant(self) -> list[SnapEvent]:
        """Apply every reset due now: breaks, then snaps in a fixed order, at most 2n + 2."""
        faults = self.parameters.faults
        k = faults.break_unit
        if k is not None and not self._broken[k] and self._pa >= faults.break_pressure_kpa:
            self._broken[k] = True
            self._unit_changed()
            self.faults.append(FaultEvent(self._t, "break", f"unit {k} broke at "
                                                            f"{self._pa:.2f} kPa"))
            log.info("t = %.6g s: unit %d broke", self._t, k)
        events = []
        for _ in range(2 * self.n_units + 2):
            pa = self._pa
            snappable = self._snappable_units()
            units, lowest_out, highest_in = snappable.units, snappable.lowest_out, snappable.highest_in
            if highest_in < pa < lowest_out:
                return events       # no unit's threshold reached (the common case)
            out = [(plus, j) for j, branch, plus, _ in units if branch == 0 and pa >= plus]
            inward = [(-minus, j) for j, branch, _, minus in units if branch == 1 and pa <= minus]
            if out:
                unit = min(out)[1]
                direction, pop = "+", self.cavity.pop_volumes_ml[unit]
            elif inward:
                unit = min(inward)[1]
                direction, pop = "-", -self.cavity.pop_volumes_ml[unit]
            else:
                return events
            before_pa, before_sensor = self._pa, self.sensor_pressure_kpa
            self._p1, self._pa = self.engine.reset_after_snap(self._p1, self._pa, pop, self._flow,
                                                              self._leak_rate())
            self._branches[unit] ^= 1
            if self._scatter is not None:   # the next snap this way: its own draw
                self._snaps_of_unit[unit, 0 if direction == "+" else 1] += 1
                self._scatter_threshold(unit, direction)
            self._unit_changed()
            self.stats["resets"] += 1
            margin = self.parameters.snap_margin_kpa
            if (direction == "+" and not self._pa > self.p_minus[unit] + margin) or \
                    (direction == "-" and not self._pa < self.p_plus[unit] - margin):
                raise SimulationError(
                    f"unit {unit} snapped {direction} at {before_pa:.3f} kPa and the pressure "
                    f"jumped to {self._pa:.3f} kPa, past its opposite threshold: the "
                    "instantaneous-snap model does not hold for these parameters")
            events.append(SnapEvent(self._t, unit, self.delta_mm[unit], direction, before_pa,
                                    before_sensor, self._pa))
        raise SimulationError(f"more than {2 * self.n_units + 2} snaps at t = {self._t} s "
                              "(Zeno behaviour): thresholds or pop volumes inconsistent")

    # -- recording -----------------------------------------------------------------------------
    def start_recording(self, period_s: float | None = None, times_s=None) -> None:
        """Record samples from now on: on the grid k * period (default: the output period),
        or at the given increasing times."""
        if times_s is not None:
            times = np.asarray(times_s, dtype=float)
            if times.ndim != 1 or not np.all(np.isfinite(times)) or np.any(np.diff(times) < 0):
                raise SimulationError("recording times must be finite and increasing")
            self._recorder = _Recorder(times[times >= self._t], self)
            return
        period = self.parameters.output_period_s if period_s is None else period_s
        if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0):
            raise SimulationError(f"recording period must be > 0, got {period!r}")
        self._recorder = _Recorder(period, self)

    def recording(self) -> dict[str, np.ndarray]:
        """The recorded trace: t_s, pumped_volume_ml, sensor/cavity pressure, unit states."""
        if self._recorder is None:
            raise SimulationError("nothing recorded: call start_recording() first")
        return self._recorder.arrays()


def _between(threshold) -> float:
    """The part of a threshold's spread over units that is not a unit's own scatter."""
    return math.sqrt(max(threshold.spread_kpa ** 2 - threshold.spread_within_kpa ** 2, 0.0))


class _Snappable:
    """What the plant's discrete state implies: the units that can snap, the lowest p+ of
    those in and the highest p- of those out, the leak rate, and
    the quiet band of cavity pressure inside which no break, snap or structural limit is
    due (so the checks of an instant can be skipped)."""

    __slots__ = ("units", "lowest_out", "highest_in", "leak_rate", "quiet_low", "quiet_high")

    def __init__(self, units, lowest_out, highest_in, leak_rate, quiet_low, quiet_high):
        self.units, self.lowest_out, self.highest_in = units, lowest_out, highest_in
        self.leak_rate, self.quiet_low, self.quiet_high = leak_rate, quiet_low, quiet_high


class _Recorder:
    """Samples on a fixed time grid (or at given times), from each segment's dense output.

    At most MAX_SAMPLES on a grid: a period far too short for the run is refused before the
    samples are allocated, instead of filling memory."""

    MAX_SAMPLES = 10_000_000

    def __init__(self, schedule, plant: Plant):
        self.times = None if np.isscalar(schedule) else schedule
        self.period = float(schedule) if self.times is None else math.nan
        self.chunks: list[tuple[np.ndarray, ...]] = []
        if self.times is not None:
            self.next_index = 0
            at_start = len(self.times) and self.times[0] <= plant.t_s
            count = int(np.searchsorted(self.times, plant.t_s, side="right")) if at_start else 0
        else:
            self.next_index = math.ceil(plant.t_s / self.period - 1e-9)
            count = int(abs(self.next_index * self.period - plant.t_s)
                        <= 1e-12 * max(1.0, plant.t_s))
        if count:
            self._append(np.full(count, plant.t_s), np.full(count, plant.pump_pressure_kpa),
                         np.full(count, plant.cavity_pressure_kpa), plant)
            self.next_index += count

    def record(self, plant: Plant, t0: float, segment) -> None:
        if self.times is not None:
            last = int(np.searchsorted(self.times, segment.t_end, side="right"))
            times = self.times[self.next_index:last]
            self.next_index = last
            if not len(times):
                return
        else:
            last = math.floor(segment.t_end / self.period + 1e-9)
            if last < self.next_index:
                return
            if last + 1 > self.MAX_SAMPLES:
                raise SimulationError(
                    f"recording every {self.period:g} s until t = {segment.t_end:.6g} s needs "
                    f"more than {self.MAX_SAMPLES:,} samples: use a longer period")
            times = np.arange(self.next_index, last + 1) * self.period
            self.next_index = last + 1
        times = np.clip(times, t0, segment.t_end)
        p1, pa = segment.dense(times)
        self._append(times, np.asarray(p1, float), np.asarray(pa, float), plant, t0)

    def _append(self, times, p1, pa, plant: Plant, t0: float | None = None):
        elapsed = times - (t0 if t0 is not None else plant.t_s)
        pumped = plant.pumped_volume_ml + plant._flow * elapsed
        sensor = p1 if plant.parameters.sensor_position == "pump" else pa
        states = np.repeat(np.array(plant.unit_states, dtype=np.int8)[None, :], len(times), axis=0)
        self.chunks.append((times, pumped, sensor, pa, states))

    def arrays(self) -> dict[str, np.ndarray]:
        if not self.chunks:
            return {"t_s": np.empty(0), "pumped_volume_ml": np.empty(0),
                    "sensor_pressure_kpa": np.empty(0), "cavity_pressure_kpa": np.empty(0),
                    "unit_states": np.empty((0, 0), dtype=np.int8)}
        columns = list(zip(*self.chunks))
        return {"t_s": np.concatenate(columns[0]), "pumped_volume_ml": np.concatenate(columns[1]),
                "sensor_pressure_kpa": np.concatenate(columns[2]),
                "cavity_pressure_kpa": np.concatenate(columns[3]),
                "unit_states": np.concatenate(columns[4])}

"""The characterisation protocol for one specimen, as pure logic (no ROS, no clock of its own).

For a specimen of a design (one module, or a stack):

1. `filling` (a specimen mounted dry, `fill: pump`): infuse at the protocol's rate while the
   water fills the cavity at 0 kPa and the air leaves by the vent; the fill is over when the
   pressure rises `fill_rise_kpa` above what it read while filling (the cavity is full at
   its rest volume, the vent closed). The pumped volume there is the specimen's rest volume.
   A fill that takes far more water than the library's rest volume is stopped (a leak, or a
   vent left open).
2. `inflating`: infuse until the estimator believes every group out (every expected outward
   snap confirmed), then on until the pressure is `margin_kpa` past the last outward snap;
   stop, `holding` for `hold_s` (the module settles, and the tube's step R q at the stop is
   a clean one for the fits), reverse.
3. `deflating`: withdraw until every group is believed in, then `margin_kpa` past the last
   inward snap; hold, reverse. Steps 2 and 3 are one cycle, `cycles` times.
4. `returning`: back to 0 kPa (the cavity's, as the estimator compensates the tube), stop:
   `done`.

A design with no bistable module is swept over its types' characterised range instead.

Never past a limit: the ceiling and floor are the tightest of the modules' structural limits
(library), the pump's pressure limits and the sensor's range, each less `limit_guard_kpa`
(so the protocol turns before the pump's own safety stop trips), and the pump's volume
limits. A leg that reaches one before its snaps are confirmed ends the run safely: the pump
stops, the pressure goes back towards 0 (`safe_return`), and the outcome names the group
whose snap did not come and the limit it met (`aborted`). So does a pump fault or a silent
estimator. An event the estimator could not explain (its belief reports a fault and stays as
it was) is noted in the record; the protocol goes on by the belief. A confirmed leg that
meets a limit before its margin turns there and says so.

Pressures: the limits are judged on the sensor's reading (on the pump side it reads the
cavity plus the tube's drop: conservative while inflating); the margin on the estimator's
flow-compensated pressure, the same scale as its snaps' pressures.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..errors import ParameterError

FILL_MODES = ("pump", "prefilled")
# A fill that took less than this fraction of the library's rest volume found the specimen full.
FULL_ALREADY_FRACTION = 0.25
# The fill is refused past this many times the library's rest volume (plus FILL_EXTRA_ML).
FILL_VOLUME_FACTOR = 1.6
FILL_EXTRA_ML = 5.0
# Readings while the fill's flow settles (the tube's drop R q) are not its baseline.
FILL_SETTLE_S = 1.0
# The pressure counts as back at 0 within this much.
RETURN_TOLERANCE_KPA = 0.5
# A belief this old still stands for the cavity's pressure.
BELIEF_FRESH_S = 1.0


@dataclass(frozen=True)
class Limit:
    """A pressure the protocol must not pass, and what it is (for the report)."""

    kpa: float
    what: str


@dataclass(frozen=True)
class ProtocolPlan:
    """What the protocol knows before it starts (from the library, the pump and the sensor)."""

    groups: tuple[str, ...]             # the design's groups' names, in order (bits)
    rate_ml_min: float
    cycles: int
    margin_kpa: float
    ceiling: Limit                      # highest sensor reading allowed
    floor: Limit                        # lowest
    max_volume_ml: float                # the pump's net volume limits
    min_volume_ml: float
    fill: str = "pump"
    rest_volume_ml: float = math.nan    # the library's, for the fill's sanity limit
    sweep_range_kpa: tuple[float, float] = (math.nan, math.nan)   # no groups: turn here
    fill_rise_kpa: float = 2.0
    hold_s: float = 2.0                 # pump stopped at each turn before sweeping back
    volume_guard_ml: float = 1.0
    estimator_silence_s: float = 10.0

    def __post_init__(self) -> None:
        if self.fill not in FILL_MODES:
            raise ParameterError(f"fill must be one of {', '.join(FILL_MODES)}, got {self.fill!r}")
        checks = (("rate_ml_min", self.rate_ml_min > 0), ("cycles", self.cycles >= 1),
                  ("margin_kpa", self.margin_kpa > 0), ("fill_rise_kpa", self.fill_rise_kpa > 0),
                  ("estimator_silence_s", self.estimator_silence_s > 0),
                  ("hold_s", self.hold_s >= 0))
        for name, ok in checks:
            if not ok:
                raise ParameterError(f"characterisation protocol: {name} must be > 0 "
                                     f"(cycles >= 1), got {getattr(self, name)}")
        if not self.floor.kpa < 0.0 < self.ceiling.kpa:
            raise ParameterError(f"characterisation protocol: the limits leave no room: floor "
                                 f"{self.floor.kpa:g} kPa ({self.floor.what}), ceiling "
                                 f"{self.ceiling.kpa:g} kPa ({self.ceiling.what})")
        if not self.groups and not self.sweep_range_kpa[0] < 0.0 < self.sweep_range_kpa[1]:
            raise ParameterError("characterisation protocol: a design without bistable modules "
                                 "needs a sweep range min < 0 < max")

    @property
    def all_out(self) -> int:
        return (1 << len(self.groups)) - 1


@dataclass
class Leg:
    """One monotone sweep of the protocol, as it went."""

    phase: str                   # filling, inflating, deflating, returning, safe_return
    cycle: int
    t_start_s: float
    volume_start_ml: float
    t_end_s: float = math.nan
    volume_end_ml: float = math.nan
    pressure_end_kpa: float = math.nan
    snaps_kpa: list[float] = field(default_factory=list)   # the estimator's, in this leg
    confirmed_s: float = math.nan                           # every expected snap believed
    note: str = ""

    def as_dict(self) -> dict:
        return {"phase": self.phase, "cycle": self.cycle, "t_start_s": self.t_start_s,
                "t_end_s": self.t_end_s, "volume_start_ml": self.volume_start_ml,
                "volume_end_ml": self.volume_end_ml, "pressure_end_kpa": self.pressure_end_kpa,
                "snaps_kpa": list(self.snaps_kpa), "confirmed_s": self.confirmed_s,
                "note": self.note}


class Protocol:
    """The protocol's state machine. Feed it what the stack says (`on_*`), ask `tick(now)`
    for the pump command to send when it changes (mL/min: + infuse, - withdraw, 0 stop;
    None: no change)."""

    def __init__(self, plan: ProtocolPlan, start_s: float = 0.0):
        self.plan = plan
        self.start_s = start_s
        self.phase = "waiting"
        self.cycle = 0
        self.legs: list[Leg] = []
        self.outcome = ""
        self.fault: dict | None = None
        self.notes: list[str] = []
        self.rest_volume_ml = math.nan       # pumped by the fill, when it measured one
        self.fill_end_s = math.nan
        self.fill_start_volume_ml = math.nan
        self._sensor_kpa = math.nan
        self._volume_ml = math.nan
        self._belief: tuple[float, int, float] | None = None   # (received, bits, compensated kPa)
        self._fill_baseline = math.inf
        self._flow = 0.0
        self._pending: float | None = None
        self._next: tuple = ()          # the sweep after a hold: (phase, cycle, flow)

    # -- what the stack says -----------------------------------------------------------------
    def on_pressure(self, t_s: float, pressure_kpa: float) -> None:
        self._sensor_kpa = pressure_kpa
        leg = self._leg
        if self.phase == "filling" and leg is not None and t_s - leg.t_start_s >= FILL_SETTLE_S:
            self._fill_baseline = min(self._fill_baseline, pressure_kpa)

    def on_pump(self, t_s: float, state: str, volume_ml: float) -> None:
        self._volume_ml = volume_ml
        if state not in ("safety_stop", "lost", "stalled") or not self.active:
            return
        if self.phase == "safe_return":     # already ending: the pump will not take us back
            self._end_leg(t_s)
            self.phase = "aborted"
            self._command(0.0)
        else:
            self._abort(t_s, "pump_fault", f"pump {state.replace('_', ' ')} during "
                                           f"{self.phase}: the protocol stopped", pump_usable=False)

    def on_belief(self, received_s: float, state: int, pressure_kpa: float, fault: str = "") -> None:
        """The estimator's belief (most probable state, its compensated pressure), with the
        time it came on the protocol's clock."""
        self._belief = (received_s, state, pressure_kpa)
        if fault and f"the estimator reported: {fault}" not in self.notes:
            # an event the belief could not explain (it left the belief as it was): noted,
            # not a reason to stop; the protocol goes on the belief's state
            self.notes.append(f"the estimator reported: {fault}")

    def on_snap(self, t_s: float, direction: str, pressure_kpa: float) -> None:
        leg = self._leg
        if leg is not None and math.isfinite(pressure_kpa) and \
                (leg.phase, direction) in (("inflating", "+"), ("deflating", "-")):
            leg.snaps_kpa.append(pressure_kpa)

    # -- deciding ----------------------------------------------------------------------------
    @property
    def active(self) -> bool:
        return self.phase not in ("waiting", "done", "aborted")

    @property
    def finished(self) -> bool:
        return self.phase in ("done", "aborted")

    @property
    def _leg(self) -> Leg | None:
        return self.legs[-1] if self.legs and self.active else None

    def tick(self, now_s: float) -> float | None:
        """The pump command to send now, if it changed since the last tick (None: no change)."""
        self._decide(now_s)
        command, self._pending = self._pending, None
        return command

    def _decide(self, now_s: float) -> None:
        p, plan = self._sensor_kpa, self.plan
        if self.phase == "waiting":
            if now_s >= self.start_s and math.isfinite(p) and math.isfinite(self._volume_ml):
                self.fill_start_volume_ml = self._volume_ml
                if plan.fill == "pump":
                    self._begin(now_s, "filling", 0, plan.rate_ml_min)
                else:
                    self._begin(now_s, "inflating", 1, plan.rate_ml_min)
            return
        if not self.active or not math.isfinite(p):
            return
        if self.phase != "safe_return" and self._estimator_silent(now_s):
            return
        handler = {"filling": self._filling, "inflating": self._inflating,
                   "deflating": self._deflating, "holding": self._holding,
                   "returning": self._returning, "safe_return": self._safe_return}[self.phase]
        handler(now_s, p)

    def _estimator_silent(self, now_s: float) -> bool:
        """A design with groups needs the estimator's belief: silent too long, the run ends."""
        if not self.plan.groups:
            return False
        heard = self._belief[0] if self._belief is not None else self.legs[0].t_start_s
        if now_s - heard > self.plan.estimator_silence_s:
            self._abort(now_s, "estimator_silent", f"no belief from the estimator for "
                                                   f"{self.plan.estimator_silence_s:g} s")
            return True
        return False

    def _filling(self, now_s: float, p: float) -> None:
        plan, leg = self.plan, self._leg
        pumped = self._volume_ml - self.fill_start_volume_ml
        if math.isfinite(self._fill_baseline) and p >= self._fill_baseline + plan.fill_rise_kpa:
            self.fill_end_s = now_s
            expected = plan.rest_volume_ml
            if math.isfinite(expected) and pumped < FULL_ALREADY_FRACTION * expected:
                self.notes.append(f"the fill took {pumped:.2f} mL before the pressure rose: the "
                                  "specimen was full already; its rest volume is not measured")
            else:
                self.rest_volume_ml = pumped
            leg.note = f"filled with {pumped:.3f} mL"
            self._begin(now_s, "inflating", 1, None)
            return
        most = FILL_VOLUME_FACTOR * plan.rest_volume_ml + FILL_EXTRA_ML \
            if math.isfinite(plan.rest_volume_ml) else math.inf
        if pumped >= most or self._volume_ml >= plan.max_volume_ml - plan.volume_guard_ml:
            self._abort(now_s, "fill_failed", f"{pumped:.1f} mL pumped and the pressure has not "
                                              "risen: a leak, a vent left open, or a specimen far "
                                              "larger than the library's")
            return
        self._check_limits(now_s, p, confirmed=False)

    def _inflating(self, now_s: float, p: float) -> None:
        self._sweep(now_s, p, up=True)

    def _deflating(self, now_s: float, p: float) -> None:
        self._sweep(now_s, p, up=False)

    def _sweep(self, now_s: float, p: float, up: bool) -> None:
        plan, leg = self.plan, self._leg
        sign = 1.0 if up else -1.0
        if plan.groups:
            belief = self._belief
            confirmed = belief is not None and belief[0] >= leg.t_start_s and \
                belief[1] == (plan.all_out if up else 0)
            if confirmed and not math.isfinite(leg.confirmed_s):
                leg.confirmed_s = now_s
            compensated = belief[2] if belief is not None and math.isfinite(belief[2]) else p
            turn = confirmed and bool(leg.snaps_kpa) and \
                (compensated - (max(leg.snaps_kpa) if up else min(leg.snaps_kpa))) * sign >= plan.margin_kpa
        else:
            confirmed = True
            turn = (p - plan.sweep_range_kpa[1 if up else 0]) * sign >= 0
        if turn:
            self._turn(now_s, up)
            return
        self._check_limits(now_s, p, confirmed)

    def _check_limits(self, now_s: float, p: float, confirmed: bool) -> None:
        """Past a limit: turn if the leg's snaps are confirmed, else end the run safely."""
        plan, leg = self.plan, self._leg
        up = self._flow > 0
        limit = None
        if up and p >= plan.ceiling.kpa:
            limit = f"{plan.ceiling.what} ({plan.ceiling.kpa:g} kPa)"
        elif not up and p <= plan.floor.kpa:
            limit = f"{plan.floor.what} ({plan.floor.kpa:g} kPa)"
        elif up and self._volume_ml >= plan.max_volume_ml - plan.volume_guard_ml:
            limit = f"the pump's volume limit ({plan.max_volume_ml:g} mL)"
        elif not up and self._volume_ml <= plan.min_volume_ml + plan.volume_guard_ml:
            limit = f"the pump's volume limit ({plan.min_volume_ml:g} mL)"
        if limit is None:
            return
        if confirmed and leg.phase in ("inflating", "deflating"):
            leg.note = f"turned at {limit} before the full margin"
            self._turn(now_s, up)
            return
        what = self._missing(up)
        self._abort(now_s, "missing_snap", f"{what} by {p:.2f} kPa: reached {limit} "
                                           f"({leg.phase}, cycle {leg.cycle})")

    def _missing(self, up: bool) -> str:
        """Which groups the estimator does not yet believe snapped, in words."""
        belief = self._belief
        state = belief[1] if belief is not None else (0 if up else self.plan.all_out)
        names = [name for i, name in enumerate(self.plan.groups)
                 if bool(state >> i & 1) != up]
        kind = "outward" if up else "inward"
        if not names:
            return f"no {kind} snap confirmed"
        return f"no {kind} snap of Delta {', '.join(names)} mm confirmed"

    def _turn(self, now_s: float, up: bool) -> None:
        """Stop and hold (the tube's clean step R q for the fits, the module settling), then
        sweep back; after the last cycle's deflation, back to 0 kPa."""
        if up:
            after = ("deflating", self.cycle, -self.plan.rate_ml_min)
        elif self.cycle < self.plan.cycles:
            after = ("inflating", self.cycle + 1, self.plan.rate_ml_min)
        else:
            after = ("returning", self.cycle, self.plan.rate_ml_min)
        if self.plan.hold_s > 0:
            self._next = after
            self._begin(now_s, "holding", self.cycle, 0.0)
        else:
            self._begin(now_s, *after)

    def _holding(self, now_s: float, p: float) -> None:
        if now_s - self._leg.t_start_s >= self.plan.hold_s:
            self._begin(now_s, *self._next)

    def _cavity_kpa(self, now_s: float, p: float) -> float:
        """The cavity's pressure as the estimator has it (the reading less the tube's drop),
        where its belief is fresh; else the reading."""
        belief = self._belief
        if belief is not None and now_s - belief[0] <= BELIEF_FRESH_S and math.isfinite(belief[2]):
            return belief[2]
        return p

    def _returning(self, now_s: float, p: float) -> None:
        if self._cavity_kpa(now_s, p) >= 0.0:
            self._end_leg(now_s)
            self.phase, self.outcome = "done", "done"
            self._command(0.0)
            return
        self._check_limits(now_s, p, confirmed=True)

    def _safe_return(self, now_s: float, p: float) -> None:
        """Towards 0 kPa after an abort, until there (or at a volume limit), then stop."""
        plan = self.plan
        cavity = self._cavity_kpa(now_s, p)
        back = cavity <= RETURN_TOLERANCE_KPA if self._flow < 0 else cavity >= -RETURN_TOLERANCE_KPA
        at_limit = (self._flow > 0 and self._volume_ml >= plan.max_volume_ml - plan.volume_guard_ml) \
            or (self._flow < 0 and self._volume_ml <= plan.min_volume_ml + plan.volume_guard_ml)
        if self._flow == 0.0 or back or at_limit:
            self._end_leg(now_s)
            self.phase = "aborted"
            self._command(0.0)

    # -- transitions -------------------------------------------------------------------------
    def _begin(self, now_s: float, phase: str, cycle: int, flow: float | None) -> None:
        if self.legs and math.isnan(self.legs[-1].t_end_s):
            self._end_leg(now_s)
        self.phase, self.cycle = phase, cycle
        self.legs.append(Leg(phase, cycle, now_s, self._volume_ml))
        if flow is not None:
            self._command(flow)

    def _end_leg(self, now_s: float) -> None:
        leg = self.legs[-1]
        leg.t_end_s, leg.volume_end_ml, leg.pressure_end_kpa = now_s, self._volume_ml, self._sensor_kpa

    def _command(self, flow: float) -> None:
        if flow != self._flow:
            self._flow = flow
            self._pending = flow

    def _abort(self, now_s: float, kind: str, message: str, pump_usable: bool = True) -> None:
        """End the run safely: stop, then (if the pump still runs) back towards 0 kPa."""
        if self.fault is not None:
            return
        self.fault = {"kind": kind, "message": message, "t_s": now_s}
        self.outcome = f"aborted: {message}"
        p = self._sensor_kpa
        if pump_usable and math.isfinite(p) and abs(p) > RETURN_TOLERANCE_KPA:
            self._begin(now_s, "safe_return", self.cycle, -self.plan.rate_ml_min if p > 0
                        else self.plan.rate_ml_min)
        else:
            if self.legs and math.isnan(self.legs[-1].t_end_s):
                self._end_leg(now_s)
            self.phase = "aborted"
            self._command(0.0)

    # -- reporting ---------------------------------------------------------------------------
    def legs_total(self) -> int:
        """Sweeps of the whole protocol (the fill, two a cycle, the return; holds not counted)."""
        return (1 if self.plan.fill == "pump" else 0) + 2 * self.plan.cycles + 1

    def progress(self) -> tuple[float, float, str]:
        done = len([leg for leg in self.legs if not math.isnan(leg.t_end_s) and leg.phase != "holding"])
        return float(done), float(self.legs_total()), f"legs ({self.phase})"

    def report(self) -> dict:
        return {"outcome": self.outcome or self.phase, "phase": self.phase,
                "legs": [leg.as_dict() for leg in self.legs],
                "fill": self.plan.fill, "fill_start_volume_ml": self.fill_start_volume_ml,
                "fill_end_s": self.fill_end_s, "rest_volume_ml": self.rest_volume_ml,
                "notes": list(self.notes), "fault": self.fault,
                "limits": {"ceiling_kpa": self.plan.ceiling.kpa, "ceiling": self.plan.ceiling.what,
                           "floor_kpa": self.plan.floor.kpa, "floor": self.plan.floor.what,
                           "max_volume_ml": self.plan.max_volume_ml,
                           "min_volume_ml": self.plan.min_volume_ml}}


def plan_for(actuator, *, rate_ml_min: float, cycles: int, margin_kpa: float, fill: str,
             pump_pressure_kpa: tuple[float, float], pump_volume_ml: tuple[float, float],
             sensor_range_kpa: tuple[float, float], limit_guard_kpa: float = 1.0,
             **settings) -> ProtocolPlan:
    """The plan for a design: its groups, and the tightest of the modules' structural limits
    (the library's), the pump's pressure limits and the sensor's range, less the guard."""
    from ..control.planner import structural_limits_kpa
    if not (math.isfinite(limit_guard_kpa) and limit_guard_kpa >= 0):
        raise ParameterError(f"limit_guard_kpa must be a finite number >= 0, got {limit_guard_kpa}")
    low, high = structural_limits_kpa(actuator)
    ceilings = [(high, "the modules' structural limit"), (pump_pressure_kpa[1], "the pump's pressure limit"),
                (sensor_range_kpa[1], "the sensor's range")]
    floors = [(low, "the modules' structural limit"), (pump_pressure_kpa[0], "the pump's pressure limit"),
              (sensor_range_kpa[0], "the sensor's range")]
    ceiling = min(ceilings)
    floor = max(floors)
    groups = tuple(str(g.delta_mm) for g in actuator.diagram.groups)
    k_types = [t for t in actuator.module_types if not t.bistable]
    sweep = (max(t.key_pressures_kpa["F"] for t in k_types),
             min(t.key_pressures_kpa["B"] for t in k_types)) if k_types else (math.nan, math.nan)
    rest = float(sum(t.cavity.rest_volume_ml for t in actuator.module_types))
    return ProtocolPlan(groups=groups, rate_ml_min=rate_ml_min, cycles=int(cycles),
                        margin_kpa=margin_kpa,
                        ceiling=Limit(ceiling[0] - limit_guard_kpa, ceiling[1]),
                        floor=Limit(floor[0] + limit_guard_kpa, floor[1]),
                        max_volume_ml=pump_volume_ml[1], min_volume_ml=pump_volume_ml[0],
                        fill=fill, rest_volume_ml=rest, sweep_range_kpa=sweep, **settings)

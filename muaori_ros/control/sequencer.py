"""The sequencer: runs a plan's set-points on the pump, closed loop on pressure and state.

A state machine with no clock and no threads of its own: it is fed pressure samples, the
estimator's believed state and the pump's status, and `tick(t_s)` returns the flow to command
(mL/min, + infuse, - withdraw, 0 stop). Per waypoint it

1. drives pressure to the set-point with rate commands, full rate far away and slower
   inside `slow_band_kpa`, stopping when the set-point is met or passed;
2. lets the pressure settle with the pump stopped (the sensor sits behind the tubing's
   resistance, so it reads high while infusing and low while withdrawing), and re-approaches
   if the settled pressure is not within `tolerance_kpa`;
3. waits for the estimator to confirm the snaps the sweep expects; when they are late it
   pushes the set-point further in steps of `overshoot_step_kpa`, never more than
   `max_overshoot_kpa` and never into the band of a threshold the sweep must not cross.

Any of: a snap still missing after the overshoot, a state the plan does not expect,
pressure beyond the limits or saturated, a stale sensor, a pump fault, a set-point not
reached within its time or volume budget (a leak shows up here) or a cancel puts it in the
safe state: pump stopped, then pressure returned towards zero (by pressure feedback, or by
the pump's volume counter and the cavity model when the sensor is stale; not at all when
the pump itself has failed).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace

from ..errors import SequencerError
from ..pump_rates import check_rate
from ..model.actuator import Actuator
from ..model.pressure_path import holdable_interval
from .planner import Plan, Waypoint

log = logging.getLogger(__name__)

# What the machine is doing, as its status and the reach action's feedback name it:
#   approach     driving the pressure to a set-point (the pump running)
#   settle       pump stopped, waiting for the pressure to settle before judging it
#   confirm      at the set-point, waiting for the estimator to confirm the expected snaps
#   stopping     preempted by a new goal: pump stopped, settling, until the estimator's
#                belief has seen the settled pressure
#   safe_stop    a fault: pump stopped
#   safe_return  after a fault: returning the pressure towards 0 kPa
# and how a path ends: done (every set-point met and confirmed), safe (stopped in the safe
# state after a fault or a cancel) or preempted (stopped, unharmed, for a new goal).
PHASES = ("idle", "approach", "settle", "confirm", "stopping", "safe_stop", "safe_return",
          "done", "safe", "preempted")
FINISHED_PHASES = ("done", "safe", "preempted")
ACTIVE_PHASES = ("approach", "settle", "confirm")
SAFE_PHASES = ("safe_stop", "safe_return")
# A rate change of at least this fraction of the full rate is large enough to measure the
# tube's resistance from the pressure step it causes; the last few such steps are kept.
RATE_STEP_FRACTION = 0.2
# The step is read this long after the command: by then the pump has applied it (a command
# travels through the pump node) and the tube has relaxed (its time constant is ~0.03 s).
RATE_STEP_DELAY_S = 0.15
RESISTANCE_MEMORY = 7
# Flow commands remembered to pair each pressure sample with the flow it was taken under.
FLOW_MEMORY = 16
# A sensor is stale past `stale_after_s` or this many of its own sample intervals, whichever is longer.
STALE_SAMPLES = 5
# An estimator silent this long past the snap wait ends the wait (its belief would have come).
ESTIMATOR_SILENT_S = 5.0
FAULT_KINDS = ("missing_snap", "unexpected_state", "over_pressure", "stale_sensor", "pump_fault",
               "timeout", "volume_budget", "cancelled")


@dataclass(frozen=True)
class SequencerSettings:
    """Gains, waits and budgets. Pressures kPa, flows mL/min, volumes mL, times s."""

    flow_ml_min: float = 10.0
    min_flow_ml_min: float = 0.5
    slow_band_kpa: float = 1.5
    tolerance_kpa: float = 0.15
    settle_s: float = 1.0
    snap_wait_s: float = 3.0
    overshoot_step_kpa: float = 1.0
    max_overshoot_kpa: float = 3.0
    over_pressure_margin_kpa: float = 3.0   # past the plan's pressure limits
    stale_after_s: float = 0.5
    time_factor: float = 3.0
    time_slack_s: float = 30.0
    volume_factor: float = 1.2
    volume_slack_ml: float = 4.0
    return_tolerance_kpa: float = 1.0
    return_timeout_s: float = 600.0
    # Sensor-to-cavity resistance (kPa s/mL) if known; 0: measured here from the pressure step
    # at each rate change. Control acts on the cavity pressure, the sensor reading minus R q:
    # otherwise a fast pump behind a resistive tube overshoots its set-point at the sensor,
    # stops, and creeps towards it in a limit cycle.
    tube_resistance_kpa_s_per_ml: float = 0.0

    def check(self) -> None:
        for name, value in self.__dict__.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise SequencerError(f"sequencer setting {name} must be a finite number, got {value!r}")
            if value < 0:
                raise SequencerError(f"sequencer setting {name} must be >= 0, got {value}")
        for name in ("flow_ml_min", "min_flow_ml_min", "slow_band_kpa", "tolerance_kpa",
                     "stale_after_s", "return_tolerance_kpa"):
            if getattr(self, name) <= 0:
                raise SequencerError(f"sequencer setting {name} must be > 0")
        if self.min_flow_ml_min > self.flow_ml_min:
            raise SequencerError("min_flow_ml_min must not exceed flow_ml_min")
        check_rate("sequencer setting flow_ml_min", self.flow_ml_min, SequencerError)
        if self.time_factor < 1 or self.volume_factor < 1:
            raise SequencerError("time_factor and volume_factor must be >= 1")


@dataclass(frozen=True)
class Fault:
    kind: str
    message: str
    t_s: float
    waypoint: int | None


@dataclass(frozen=True)
class LegResult:
    """A leg of the plan finished: its last set-point met and its snaps confirmed."""

    leg: int
    t_s: float
    state: int
    pressure_kpa: float


@dataclass(frozen=True)
class Outcome:
    """How a path ended, judged on what the estimator believes at its end (not on what the
    plan expected): its status, the reach action's result and `muaori run` report it.

    kind: reached, not_reached (another state believed), belief_fault (the belief carried a
    fault during the path), uncertain (the final state's probability below the threshold),
    preempted, or the sequencer's fault kind (missing_snap, cancelled, ...)."""

    success: bool
    kind: str
    message: str


def judge_outcome(sequencer: "Sequencer", believed_state: int | None, probability: float,
                  belief_fault: str, min_probability: float) -> Outcome:
    """The outcome of a finished path. A path is a success only if every set-point was met
    and confirmed, the estimator believes the plan's last state with at least
    `min_probability`, and its belief carried no fault while the path ran."""
    label = sequencer.actuator.diagram.label
    if sequencer.phase == "preempted":
        return Outcome(False, "preempted", f"preempted: {sequencer.preempted_by}")
    if sequencer.fault is not None:
        return Outcome(False, sequencer.fault.kind, f"{sequencer.fault.kind}: {sequencer.fault.message}")
    if sequencer.phase != "done":
        return Outcome(False, "not_reached", f"the path has not ended ({sequencer.phase})")
    if belief_fault:
        return Outcome(False, "belief_fault", f"the estimator's belief carried a fault during the "
                                              f"path: {belief_fault}")
    plan = sequencer.plan
    expected = plan.waypoints[-1].expected_state if plan.waypoints else plan.start_state
    if believed_state is None:
        return Outcome(False, "not_reached", "no state belief from the estimator")
    if believed_state != expected:
        return Outcome(False, "not_reached", f"the path ended but the estimator believes "
                                             f"{label(believed_state)}, not {label(expected)}")
    if not probability >= min_probability:
        return Outcome(False, "uncertain", f"the estimator gives {label(believed_state)} a probability "
                                           f"of {probability:.3f}, below min_success_probability "
                                           f"{min_probability:g}")
    return Outcome(True, "reached", f"reached {label(believed_state)} (probability {probability:.3f})")


# The method that runs each phase of the machine, by name (looked up at every tick).
_PHASE_HANDLERS = {"approach": "_approach", "settle": "_settle", "confirm": "_confirm",
                   "stopping": "_stopping", "safe_stop": "_safe_stop", "safe_return": "_safe_return"}


@dataclass(frozen=True)
class Progress:
    phase: str
    waypoint: int
    n_waypoints: int
    setpoint_kpa: float | None
    overshoot_kpa: float
    pressure_kpa: float | None
    snaps_expected: int
    snaps_confirmed: int
    legs_done: tuple[LegResult, ...]
    fault: Fault | None
    elapsed_s: float


@dataclass
class _WaypointRun:
    """Book-keeping for the waypoint being executed."""

    waypoint: Waypoint
    allowed_states: frozenset
    t_start: float
    pumped_start_ml: float | None
    time_budget_s: float
    volume_budget_ml: float
    overshoot_kpa: float = 0.0
    overshoot_room_kpa: float = 0.0
    confirmed_groups: set = field(default_factory=set)
    phase_since: float = 0.0
    approaches: int = 0


class Sequencer:
    def __init__(self, plan: Plan, actuator: Actuator, settings: SequencerSettings = SequencerSettings()):
        settings.check()
        self.plan = plan
        self.actuator = actuator
        self.settings = settings
        low, high = plan.limits_kpa
        self.alarm_kpa = (low - settings.over_pressure_margin_kpa, high + settings.over_pressure_margin_kpa)
        for index, waypoint in enumerate(plan.waypoints):
            if not math.isfinite(waypoint.pressure_kpa) or not low <= waypoint.pressure_kpa <= high:
                raise SequencerError(f"waypoint {index + 1} set-point {waypoint.pressure_kpa!r} kPa is "
                                     f"outside the plan's limits [{low:g}, {high:g}] kPa")
        self.phase = "idle"
        self.index = 0
        self.fault: Fault | None = None
        self.legs_done: list[LegResult] = []
        self.snaps_confirmed = 0
        self.events: list[str] = []
        self.flow_ml_min = 0.0
        self._run: _WaypointRun | None = None
        self._t0: float | None = None
        self._now = 0.0
        self._pressure: float | None = None
        self._pressure_t: float | None = None
        self._last_good: tuple[float, float, float | None] | None = None   # (t, kPa, pumped mL)
        self._state: int | None = None
        self._state_t: float | None = None     # data time the estimator's belief is up to
        self._previous_tick: float | None = None
        self._pressure_received: float | None = None   # arrival of the newest sample (monotonic)
        self._monotonic: float | None = None
        self._sample_interval_s: float | None = None   # running estimate from the stamps
        self._pumped_ml: float | None = None
        self._pump_fault: str | None = None
        self._pending_fault: tuple[str, str] | None = None
        self._return: tuple[str, float] | None = None   # ("pressure", 0) or ("volume", target mL)
        self._return_since = 0.0
        self._return_settling_since: float | None = None
        self._rate_change: tuple[float, float, float] | None = None   # (t, kPa, flow before)
        self._resistances: list[float] = []
        # (t, flow) of the latest flow changes, and the flow the newest sample was taken under
        self._flows: list[tuple[float, float]] = [(-math.inf, 0.0)]
        self._sample_flow = 0.0
        self.preempted_by: str | None = None      # why a new goal stops this path
        self._stopping_since = 0.0

    # -- inputs ----------------------------------------------------------------------------------
    def on_pressure(self, t_s: float, pressure_kpa: float | None, saturated: str | None = None,
                    received_s: float | None = None) -> None:
        """A pressure sample (gauge kPa). `saturated` is "high"/"low" when the sensor is out of
        its band: that is an alarm, not a number. None or NaN is a dropped sample.
        `received_s`: when it arrived on the receiver's own (monotonic) clock, if that is not
        the clock of `t_s` (a graph on a simulated clock)."""
        if saturated is not None:
            self._pending_fault = ("over_pressure", f"pressure sensor saturated {saturated} {self._when(t_s)}")
            return
        if pressure_kpa is None or not math.isfinite(pressure_kpa):
            return
        if self._rate_change is not None and t_s >= self._rate_change[0] + RATE_STEP_DELAY_S:
            _, before_kpa, flow_before = self._rate_change
            change = self.flow_ml_min - flow_before     # the flow may have moved on since
            if abs(change) >= RATE_STEP_FRACTION * self.settings.flow_ml_min:
                self._learn_resistance((float(pressure_kpa) - before_kpa) / (change / 60.0))
            self._rate_change = None
        if self._pressure_t is not None and t_s > self._pressure_t:
            interval = float(t_s) - self._pressure_t
            self._sample_interval_s = interval if self._sample_interval_s is None else \
                self._sample_interval_s + 0.05 * (interval - self._sample_interval_s)
        self._pressure, self._pressure_t = float(pressure_kpa), float(t_s)
        self._sample_flow = self._flow_at(float(t_s))
        self._pressure_received = float(t_s) if received_s is None else float(received_s)
        self._last_good = (float(t_s), self._cavity_kpa(), self._pumped_ml)

    def on_state(self, t_s: float, state: int | None) -> None:
        """The estimator's believed state, or None while its belief is ambiguous."""
        if state is not None:
            self.actuator.diagram.check_state(state)
        self._state = state
        self._state_t = float(t_s)

    def on_pump(self, t_s: float, pumped_volume_ml: float | None, fault: str | None = None) -> None:
        """Pump status: net volume displaced since its start, and a fault text (stall, lost)."""
        if pumped_volume_ml is not None and math.isfinite(pumped_volume_ml):
            self._pumped_ml = float(pumped_volume_ml)
        if fault:
            self._pump_fault = fault

    def cancel(self, reason: str = "cancelled by the user") -> None:
        if self.phase in FINISHED_PHASES:
            return
        self._pending_fault = ("cancelled", reason)

    def preempt(self, reason: str) -> bool:
        """A new goal takes over: stop the pump where the path is, let the pressure settle and
        the estimator see it, then end as `preempted` (no fault, no return to 0 kPa: the new
        path is planned from there). False when there is nothing to preempt: the path has
        ended, or a fault's safe stop and return run (they are never cut short)."""
        if self.phase in FINISHED_PHASES or self.phase in SAFE_PHASES or self.phase == "idle":
            return False
        if self.preempted_by is None:
            self.preempted_by = reason
        return True

    # -- outputs ---------------------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        return self.phase in FINISHED_PHASES

    def progress(self) -> Progress:
        run = self._run
        setpoint = (run.waypoint.pressure_kpa + self._direction(run.waypoint) * run.overshoot_kpa
                    if run is not None and self.phase in ACTIVE_PHASES else None)
        # snaps of the waypoint under way count as soon as the estimator confirms them
        confirmed = self.snaps_confirmed + (len(run.confirmed_groups) if run is not None else 0)
        return Progress(self.phase, self.index, len(self.plan.waypoints), setpoint,
                        run.overshoot_kpa if run else 0.0, self._pressure, self.plan.snaps_expected,
                        confirmed, tuple(self.legs_done), self.fault,
                        self._now - self._t0 if self._t0 is not None else 0.0)

    def status_key(self) -> tuple[str, int, int]:
        """(phase, waypoint, snaps confirmed) of `progress()`: what a status report changes
        with, without building the whole progress at every tick."""
        run = self._run
        return (self.phase, self.index,
                self.snaps_confirmed + (len(run.confirmed_groups) if run is not None else 0))

    def drain_events(self) -> list[str]:
        events, self.events = self.events, []
        return events

    # -- the machine -----------------------------------------------------------------------------
    def start(self, t_s: float) -> None:
        if self.phase != "idle":
            raise SequencerError("the sequencer has already started")
        self._t0 = self._now = float(t_s)
        self._pressure_t = self._pressure_t if self._pressure_t is not None else float(t_s)
        if self._state is not None and self._state != self.plan.start_state:
            self._enter_safe("unexpected_state",
                             f"the plan starts in {self._label(self.plan.start_state)} but the "
                             f"estimator believes {self._label(self._state)}")
            return
        self._begin_waypoint(0)

    def tick(self, t_s: float, monotonic_s: float | None = None) -> float:
        """Advance to time t_s; returns the flow to command (mL/min). `monotonic_s`: the
        receiver's own clock now, as given with each sample's `received_s`."""
        if self.phase == "idle":
            raise SequencerError("call start() before tick()")
        self._now = float(t_s)
        self._monotonic = self._now if monotonic_s is None else float(monotonic_s)
        try:
            return self._step()
        finally:
            self._previous_tick = self._now

    def _step(self) -> float:
        if self.finished:
            return self._command(0.0)
        if self.preempted_by is not None and self.phase in ACTIVE_PHASES:
            self.phase, self._stopping_since = "stopping", self._now
            self.events.append(f"preempted ({self.preempted_by}): pump stopped at "
                               f"{self._pressure if self._pressure is not None else math.nan:.2f} kPa")
        problem = self._problem()
        if problem is not None:
            if self.phase in ACTIVE_PHASES or self.phase == "stopping":
                self._enter_safe(*problem)
            elif problem[0] in ("pump_fault", "stale_sensor") and self.phase == "safe_return":
                self._switch_return(problem)
        if self.finished:          # the problem just ended the safe return
            return self._command(0.0)
        if self._pressure is None and self.phase in ACTIVE_PHASES:
            return self._command(0.0)   # no sample yet: wait (the stale check bounds the wait)
        return self._command(getattr(self, _PHASE_HANDLERS[self.phase])())

    def _command(self, flow: float) -> float:
        flow = float(flow)
        big = abs(flow - self.flow_ml_min) >= RATE_STEP_FRACTION * self.settings.flow_ml_min
        if big and self._pressure is not None and self._rate_change is None:
            self._rate_change = (self._now, self._pressure, self.flow_ml_min)
        if flow != self.flow_ml_min:
            self._flows.append((self._now, flow))
            del self._flows[:-FLOW_MEMORY]
        self.flow_ml_min = flow
        return self.flow_ml_min

    # -- the tube between sensor and cavity ---------------------------------------------------
    @property
    def tube_resistance_kpa_s_per_ml(self) -> float:
        """The configured resistance, else the median of the steps seen at rate changes."""
        if self.settings.tube_resistance_kpa_s_per_ml > 0:
            return self.settings.tube_resistance_kpa_s_per_ml
        return float(sorted(self._resistances)[len(self._resistances) // 2]) if self._resistances else 0.0

    def _learn_resistance(self, value: float) -> None:
        # A snap in the same sample gives a step of the wrong sign or size: the median of the
        # recent estimates ignores a few of them.
        if math.isfinite(value) and value >= 0.0:
            self._resistances.append(value)
            del self._resistances[:-RESISTANCE_MEMORY]

    def _flow_at(self, t_s: float) -> float:
        """The flow commanded before time t_s: what the pump ran at when a sample stamped t_s
        was taken (a command takes effect after it is sent, never at its own stamp)."""
        for t_command, flow in reversed(self._flows):
            if t_command < t_s:
                return flow
        return self._flows[0][1]   # older than every change remembered: the oldest is the best guess

    def _cavity_kpa(self) -> float:
        """Cavity pressure: the newest sensor reading minus the tube drop at the flow it was
        taken under. Not the flow just commanded: the sample is older than that command, and
        while the pump slows down towards a set-point the new, smaller drop taken off a
        reading still carrying the old one put the cavity up to R dq above the truth -- the
        sequencer stopped short (by 1 kPa at 30 mL/min), found the settled pressure outside
        the tolerance, and went again, dozens of times at one set-point."""
        return self._pressure - self.tube_resistance_kpa_s_per_ml * self._sample_flow / 60.0

    def _when(self, t_s: float) -> str:
        """A moment as the events say it: seconds into the path. The node's clock is the
        epoch on a real-time graph (1.8e9 s) and the simulation's on a simulated one: the
        path's own time reads the same on both, and beside the other nodes' logs."""
        return f"t = {t_s:.2f} s" if self._t0 is None else f"{t_s - self._t0:.2f} s into the path"

    def _label(self, state: int) -> str:
        return self.actuator.diagram.label(state)

    @staticmethod
    def _direction(waypoint: Waypoint) -> float:
        if waypoint.snaps:
            return 1.0 if waypoint.snaps[0].direction == "+" else -1.0
        return 0.0

    @property
    def stale_limit_s(self) -> float:
        """`stale_after_s`, or more for a sensor sampling so slowly that the setting would
        fault between two good samples (STALE_SAMPLES of its own sample interval)."""
        interval = self._sample_interval_s or 0.0
        return max(self.settings.stale_after_s, STALE_SAMPLES * interval)

    def _sensor_stale(self) -> bool:
        """The newest sample is too old by its stamp, was so at the previous tick already, and
        nothing has arrived for as long on the receiver's own clock.

        Samples are judged by their stamps, but a late tick proves nothing about the sensor:
        when this node itself was held up (a long callback, a loaded machine) the samples
        sent meanwhile wait in its queue and are taken before the next tick, so a whole tick
        interval must go by in which the sensor could have been heard and was not. And on a
        simulated clock running N times faster than the wall, a moment's delay in delivery
        is N times longer in stamps: the silence must also last the limit in the receiver's
        own time (the same clock when the graph runs on the wall)."""
        if self._pressure_t is None:
            return True
        limit = self.stale_limit_s
        if self._now - self._pressure_t <= limit:
            return False
        if self._pressure_received is not None and self._monotonic - self._pressure_received <= limit:
            return False
        return self._previous_tick is not None and self._previous_tick - self._pressure_t > limit

    def _problem(self) -> tuple[str, str] | None:
        """The first reason to stop now, if any (checked before every decision)."""
        if self._pending_fault is not None:
            return self._pending_fault
        if self._pump_fault:
            return "pump_fault", f"pump reports a fault: {self._pump_fault}"
        if self._sensor_stale():
            age = self._now - (self._pressure_t if self._pressure_t is not None else self._now)
            silent = "" if self._pressure_received is None or self._pressure_received == self._pressure_t \
                else f", nothing received for {self._monotonic - self._pressure_received:.2f} s"
            return "stale_sensor", (f"no valid pressure for {age:.2f} s (limit {self.stale_limit_s:g} s"
                                    f"{silent})")
        p = self._pressure
        if p is not None and not self.alarm_kpa[0] <= p <= self.alarm_kpa[1]:
            return "over_pressure", (f"pressure {p:.2f} kPa beyond the alarm window "
                                     f"[{self.alarm_kpa[0]:g}, {self.alarm_kpa[1]:g}] kPa")
        run = self._run
        if run is None or self.phase not in ACTIVE_PHASES:
            return None
        if self._state is not None and self._state not in run.allowed_states:
            return "unexpected_state", (f"estimator believes {self._label(self._state)} during the sweep to "
                                        f"{run.waypoint.pressure_kpa:.2f} kPa, which expects "
                                        f"{self._label(run.waypoint.state_before)} -> "
                                        f"{self._label(run.waypoint.expected_state)}")
        if self._now - run.t_start > run.time_budget_s:
            return "timeout", (f"waypoint {self.index + 1} ({run.waypoint.pressure_kpa:.2f} kPa) not done after "
                               f"{self._now - run.t_start:.1f} s (budget {run.time_budget_s:.1f} s)")
        if self._pumped_ml is not None and run.pumped_start_ml is not None:
            pumped = abs(self._pumped_ml - run.pumped_start_ml)
            if pumped > run.volume_budget_ml:
                return "volume_budget", (f"pumped {pumped:.2f} mL towards {run.waypoint.pressure_kpa:.2f} kPa, "
                                         f"more than the budget of {run.volume_budget_ml:.2f} mL: "
                                         f"a leak, or the cavity model is wrong")
        return None

    # -- waypoints -------------------------------------------------------------------------------
    def _begin_waypoint(self, index: int) -> None:
        waypoints = self.plan.waypoints
        if index >= len(waypoints):
            self.index = len(waypoints)
            self.phase, self._run = "done", None
            self.events.append(f"done {self._when(self._now)}")
            return
        waypoint = waypoints[index]
        previous_volume = waypoints[index - 1].volume_ml if index else 0.0
        previous_p = waypoints[index - 1].pressure_kpa if index else self.plan.start_kpa
        expected_ml = abs(waypoint.volume_ml - previous_volume)
        settings = self.settings
        states = [waypoint.state_before]
        for snap in waypoint.snaps:
            bit = 1 << snap.group
            states.append(states[-1] | bit if snap.direction == "+" else states[-1] & ~bit)
        room = 0.0
        direction = self._direction(waypoint)
        if direction:
            low, high = holdable_interval(self.actuator.diagram, waypoint.expected_state, self.plan.k_sigma)
            low, high = max(low, self.plan.limits_kpa[0]), min(high, self.plan.limits_kpa[1])
            edge = high if direction > 0 else low
            room = max(0.0, min(settings.max_overshoot_kpa, direction * (edge - waypoint.pressure_kpa)))
        expected_s = expected_ml / settings.flow_ml_min * 60.0
        # overshoot retries and the waits each get their own share of the budget
        waits = (settings.settle_s + settings.snap_wait_s) * (2 + math.ceil(room / max(settings.overshoot_step_kpa, 1e-9)))
        self._run = _WaypointRun(
            waypoint=waypoint, allowed_states=frozenset(states), t_start=self._now,
            pumped_start_ml=self._pumped_ml,
            time_budget_s=expected_s * settings.time_factor + settings.time_slack_s + waits,
            volume_budget_ml=self._volume_between(waypoint, previous_p, room) * settings.volume_factor
            + settings.volume_slack_ml,
            overshoot_room_kpa=room, phase_since=self._now)
        self.index = index
        self.phase = "approach"
        self.events.append(f"waypoint {index + 1}/{len(waypoints)}: to {waypoint.pressure_kpa:.2f} kPa, "
                           f"expecting {self._label(waypoint.expected_state)}")

    def _volume_between(self, waypoint: Waypoint, previous_kpa: float, overshoot_kpa: float) -> float:
        """Model volume of the sweep, out to the furthest overshoot (the leak budget's base)."""
        volume = self.actuator.cavity_volume_ml
        direction = self._direction(waypoint)
        far = waypoint.pressure_kpa + direction * overshoot_kpa
        there = float(volume(waypoint.expected_state, far))
        back = float(volume(waypoint.expected_state, waypoint.pressure_kpa))
        return abs(there - float(volume(waypoint.state_before, previous_kpa))) + abs(there - back)

    def _setpoint(self) -> float:
        run = self._run
        return run.waypoint.pressure_kpa + self._direction(run.waypoint) * run.overshoot_kpa

    def _rate(self, error_kpa: float) -> float:
        """Full rate far from the set-point; inside the slow band the rate goes as the square
        root of the error (constant deceleration), so the set-point is met in finite time
        instead of the exponential tail a proportional law would give."""
        settings = self.settings
        magnitude = settings.flow_ml_min * min(1.0, math.sqrt(abs(error_kpa) / settings.slow_band_kpa))
        return math.copysign(max(settings.min_flow_ml_min, magnitude), error_kpa)

    def _arrived(self, error_kpa: float, tolerance_kpa: float) -> bool:
        """Stop now? On reaching or passing the set-point while moving, not on entering the
        tolerance: the sensor reads the cavity plus the tubing's drop R q, so stopping early
        would leave the settled pressure short and creep up in tiny re-approaches. From
        standstill, being within the tolerance is enough."""
        moving = self.flow_ml_min
        if moving == 0.0:
            return abs(error_kpa) <= tolerance_kpa
        return error_kpa == 0.0 or math.copysign(1.0, moving) != math.copysign(1.0, error_kpa)

    def _approach(self) -> float:
        run = self._run
        error = self._setpoint() - self._cavity_kpa()
        if self._arrived(error, self.settings.tolerance_kpa):
            self.phase, run.phase_since = "settle", self._now
            return 0.0
        return self._rate(error)

    def _settle(self) -> float:
        run = self._run
        if self._now - run.phase_since < self.settings.settle_s:
            return 0.0
        if abs(self._setpoint() - self._pressure) > self.settings.tolerance_kpa:
            run.approaches += 1
            self.phase, run.phase_since = "approach", self._now
            return self._approach()
        self.phase, run.phase_since = "confirm", self._now
        return self._confirm()

    def _confirm(self) -> float:
        run = self._run
        waypoint = run.waypoint
        if self._state is not None:
            for snap in waypoint.snaps:
                if (self._state >> snap.group & 1) == (1 if snap.direction == "+" else 0):
                    run.confirmed_groups.add(snap.group)
        if self._state == waypoint.expected_state:
            self.snaps_confirmed += len(waypoint.snaps)
            if waypoint.ends_leg:
                self.legs_done.append(LegResult(waypoint.leg, self._now, waypoint.expected_state, self._pressure))
                self.events.append(f"leg {waypoint.leg + 1} reached: {self._label(waypoint.expected_state)} at "
                                   f"{self._pressure:.2f} kPa, {self._when(self._now)}")
            self._begin_waypoint(self.index + 1)
            return 0.0 if self.phase == "done" else self._approach()
        if abs(self._setpoint() - self._pressure) > 2 * self.settings.tolerance_kpa:
            self.phase, run.phase_since = "approach", self._now   # hold the set-point
            return self._approach()
        if not self._snap_wait_over(run):
            return 0.0
        missing = [s for s in waypoint.snaps if s.group not in run.confirmed_groups]
        step = self.settings.overshoot_step_kpa
        if missing and step > 0 and run.overshoot_kpa + 1e-9 < run.overshoot_room_kpa:
            run.overshoot_kpa = min(run.overshoot_room_kpa, run.overshoot_kpa + step)
            self.events.append(f"snap late: overshooting to {self._setpoint():.2f} kPa")
            log.info("waypoint %d: snap late, set-point moved %.2f kPa past plan", self.index + 1, run.overshoot_kpa)
            self.phase, run.phase_since = "approach", self._now
            return self._approach()
        names = ", ".join(f"Delta = {s.delta_mm} mm {'out' if s.direction == '+' else 'in'}" for s in missing) \
            or "state " + self._label(waypoint.expected_state)
        self._enter_safe("missing_snap", f"no snap confirmed ({names}) by {self._setpoint():.2f} kPa "
                                         f"(planned {waypoint.pressure_kpa:.2f} kPa, overshoot "
                                         f"{run.overshoot_kpa:.2f} of at most {run.overshoot_room_kpa:.2f} kPa)")
        return 0.0

    def _snap_wait_over(self, run: _WaypointRun) -> bool:
        """Has the estimator had `snap_wait_s` of data since the set-point was held?

        Judged on the estimator's data time (the stamp of its belief), so a belief that is
        late in arriving is never taken for a snap that did not come; an estimator silent for
        ESTIMATOR_SILENT_S on top of the wait ends the wait all the same."""
        wait = self.settings.snap_wait_s
        heard = self._state_t if self._state_t is not None else -math.inf
        return (min(heard, self._now) - run.phase_since >= wait
                or self._now - run.phase_since >= wait + ESTIMATOR_SILENT_S)

    def _stopping(self) -> float:
        """Preempted: pump stopped; done once the pressure has settled for `settle_s` and the
        estimator's belief is stamped past that (it has seen the settled pressure, and any
        snap the sweep caused on its way), or the estimator stayed silent too long."""
        settled_at = self._stopping_since + self.settings.settle_s
        heard = self._state_t if self._state_t is not None else -math.inf
        if (self._now >= settled_at and heard >= settled_at) or \
                self._now >= settled_at + ESTIMATOR_SILENT_S:
            self.phase, self._run = "preempted", None
            pressure = self._pressure if self._pressure is not None else math.nan
            self.events.append(f"preempted: stopped at {pressure:.2f} kPa, {self._when(self._now)}")
        return 0.0

    # -- safe state ------------------------------------------------------------------------------
    def _enter_safe(self, kind: str, message: str) -> None:
        if self.fault is None:
            self.fault = Fault(kind, message, self._now, self.index)
            log.warning("sequencer fault %s: %s", kind, message)
            self.events.append(f"fault {kind}: {message}")
        self._pending_fault = None
        self.phase = "safe_stop"

    def _return_mode(self, kind: str) -> tuple[str, float] | None:
        if kind == "pump_fault" or self._pump_fault:
            return None
        if kind == "stale_sensor" or (kind == "over_pressure" and self._pressure is None):
            return self._volume_return()
        return "pressure", 0.0

    def _volume_return(self) -> tuple[str, float] | None:
        """Pumped-volume target that brings the cavity model back to 0 kPa, from the last good
        pressure; None when there is neither a belief nor a volume counter to go by."""
        state = self._state if self._state is not None else (
            self._run.waypoint.state_before if self._run else self.plan.start_state)
        if self._last_good is None or self._last_good[2] is None or self._pumped_ml is None:
            return None
        _, p_last, pumped_then = self._last_good
        volume = self.actuator.cavity_volume_ml
        return "volume", pumped_then - (float(volume(state, p_last)) - float(volume(state, 0.0)))

    def _switch_return(self, problem: tuple[str, str]) -> None:
        mode = self._return_mode(problem[0])
        if self._return is not None and mode is not None and mode[0] == self._return[0]:
            return
        self.events.append(f"safe return changed by {problem[0]}: {problem[1]}")
        self._return = mode
        if mode is None:
            self.phase = "safe"

    def _safe_stop(self) -> float:
        self._return = self._return_mode(self.fault.kind)
        self._return_since = self._now
        if self._return is None:
            self.phase = "safe"
            self.events.append("safe: pump stopped (pressure cannot be returned)")
        else:
            self.phase = "safe_return"
            self.events.append(f"safe: pump stopped, returning towards 0 kPa by {self._return[0]}")
        return 0.0

    def _safe_return(self) -> float:
        if self._return is None:
            self.phase = "safe"
            return 0.0
        if self._now - self._return_since > self.settings.return_timeout_s:
            self.phase = "safe"
            self.events.append("safe: return towards 0 kPa timed out, pump stopped")
            return 0.0
        mode, target = self._return
        if mode == "pressure":
            # as for a set-point: stop on reaching zero, then judge the settled pressure
            error = target - self._cavity_kpa()
            if self._return_settling_since is not None:
                if self._now - self._return_settling_since < self.settings.settle_s:
                    return 0.0
                if abs(error) <= self.settings.return_tolerance_kpa:
                    self.phase = "safe"
                    self.events.append(f"safe: pressure back at {self._pressure:.2f} kPa")
                    return 0.0
                self._return_settling_since = None
            if self._arrived(error, self.settings.return_tolerance_kpa):
                self._return_settling_since = self._now
                return 0.0
            return self._rate(error)
        error_ml = target - self._pumped_ml
        if abs(error_ml) <= 0.01:
            self.phase = "safe"
            self.events.append("safe: model volume at 0 kPa restored")
            return 0.0
        # convert the remaining volume to a rate: slow down over the last mL as over the slow band
        flow = self.settings.flow_ml_min * min(1.0, abs(error_ml))
        return math.copysign(max(self.settings.min_flow_ml_min, flow), error_ml)

"""Node `sequencer`: executes pressure paths on the pump, closed loop.

Takes paths from `/muaori/plan` (or plans its own through the planner's `/muaori/plan_path`
service when a `/muaori/reach_target` action goal arrives), and runs each with the
`Sequencer` state machine on `/muaori/pressure`, `/muaori/state` and `/muaori/pump/status`,
commanding `/muaori/pump/command`. It publishes its progress, faults and each path's outcome
as a DiagnosticStatus on `/muaori/sequencer/status`; the action gets feedback when it changes
(at most `feedback_rate_hz`) and a result when the path is done, preempted or has ended in the
safe state. A path is a success only if the estimator then believes the planned state with at
least `min_success_probability` and its belief carried no fault meanwhile (`judge_outcome`).

A new goal while a path runs (`busy_policy`, shared with the planner): `preempt` (default)
stops the running path where it is, waits for the pressure to settle and the belief to see
it, then plans the new goal from there (a reach goal: the old goal ends `preempted`); `refuse`
rejects a reach goal as an action server does. The planner sends topic targets the same way
(`/muaori/sequencer/preempt`, then a plan). A path that arrives on `/muaori/plan` while another
runs is refused, with the reason on the status. A fault's safe stop and return are never
preempted. The control timer runs only while a path does: an idle node wakes for messages only.
"""
from __future__ import annotations

import math
from functools import partial

from .model_parameters import actuator_from_parameters
from ..control.planner import plan_from_setpoints, structural_limits_kpa
from ..control.sequencer import SAFE_PHASES, Outcome, Sequencer, SequencerSettings, judge_outcome
from ..errors import MuaoriError, ParameterError
from ..io import messages, topics
from ..runtime.port import Runtime

NODE_NAME = "sequencer"
PUMP_FAULT_STATES = ("stalled", "safety_stop", "lost")
BUSY_POLICIES = ("preempt", "refuse")
# Feedback counts the pressure as changed when it moved by this much.
FEEDBACK_PRESSURE_STEP_KPA = 0.1


class SequencerNode:
    def __init__(self, rt: Runtime):
        self.rt = rt
        self.actuator = actuator_from_parameters(rt, NODE_NAME)
        self.k_sigma = rt.parameter("margin_sigma", 2.0, "threshold margin in spreads (as the planner)")
        low = rt.parameter("min_pressure_kpa", math.nan, "lowest allowed pressure (NaN: structural limit)")
        high = rt.parameter("max_pressure_kpa", math.nan, "highest allowed pressure (NaN: structural limit)")
        self.min_belief = rt.parameter("min_belief", 0.5, "trust the estimator's state above this probability")
        self.min_success = rt.parameter("min_success_probability", 0.9,
                                        "a path is a success only if the estimator gives the planned "
                                        "state at least this probability at its end")
        self.busy_policy = rt.parameter("busy_policy", "preempt",
                                        "a new goal while a path runs: preempt or refuse")
        feedback_hz = rt.parameter("feedback_rate_hz", 4.0, "most feedback messages a second")
        resistance = rt.parameter("tube_resistance_kpa_per_ml_min", 0.0,
                                  "sensor-to-cavity resistance R: kPa per mL/min of flow "
                                  "(0: measured at rate changes)")
        self.period_s = rt.parameter("period_s", 0.05, "control period (s)")
        defaults = SequencerSettings()
        try:
            values = {name: float(rt.parameter(name, getattr(defaults, name), description))
                      for name, description in SETTING_DESCRIPTIONS.items()}
            self.settings = SequencerSettings(**values, tube_resistance_kpa_s_per_ml=60.0 * resistance)
            self.settings.check()
        except ParameterError:
            raise   # already names the node and the parameter
        except MuaoriError as exc:
            raise ParameterError(f"node sequencer: {exc}") from exc
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise ParameterError(f"node sequencer: period_s must be > 0, got {self.period_s}")
        check_busy_policy(NODE_NAME, self.busy_policy)
        if not (math.isfinite(feedback_hz) and feedback_hz > 0):
            raise ParameterError(f"node sequencer: feedback_rate_hz must be > 0, got {feedback_hz}")
        if not 0.0 <= self.min_success <= 1.0:
            raise ParameterError(f"node sequencer: min_success_probability must lie in [0, 1], "
                                 f"got {self.min_success}")
        self.feedback_period_s = 1.0 / feedback_hz
        s_low, s_high = structural_limits_kpa(self.actuator)
        self.limits_kpa = (s_low if math.isnan(low) else max(low, s_low),
                           s_high if math.isnan(high) else min(high, s_high))
        self.diagram = self.actuator.diagram
        self.command_publisher = rt.publisher(topics.PUMP_COMMAND)
        self.status_publisher = rt.publisher(topics.SEQUENCER_STATUS)
        rt.subscription(topics.PLAN, self._on_plan)
        rt.subscription(topics.PREEMPT, self._on_preempt)
        rt.raw_subscription(topics.PRESSURE, self._on_pressure_bytes)
        rt.subscription(topics.STATE, self._on_state)
        rt.subscription(topics.PUMP_STATUS, self._on_pump)
        rt.action_server(topics.REACH_ACTION, self._on_goal, self._accept_goal)
        rt.on_shutdown(self._on_shutdown)
        self._timer = None               # the control timer, while a path runs
        self.sequencer: Sequencer | None = None
        self.belief: messages.BeliefReading | None = None
        self.pressure_messages = 0
        self._idle_pressure: tuple[bytes, float] | None = None   # newest sample at rest, unread
        self._goal_target_mm = None      # the reach goal's point (mm), None for a state goal
        self.plan_ns: int | None = None
        self.goal = None                 # the goal whose path runs (or is being planned)
        self._next_goal = None           # a goal waiting for the preempted path to stop
        self._belief_fault = ""          # the first fault the belief carried during the path
        self.runs: list[dict] = []
        self._last: dict = {}          # latest inputs, replayed into a new sequencer at start
        self._sent_flow: float | None = None
        self._last_status: tuple | None = None
        self._feedback: dict = {}      # goal -> (content, monotonic time) of its last feedback

    @property
    def busy(self) -> bool:
        return self.sequencer is not None and not self.sequencer.finished

    # -- inputs ------------------------------------------------------------------------------
    def _on_pressure_bytes(self, data: bytes) -> None:
        """Pressure as CDR: read at once while a path runs; at rest only the newest is kept,
        and read when a path starts (an idle sequencer does next to nothing per sample)."""
        self.pressure_messages += 1
        if self.busy:
            self._on_pressure(messages.deserialize(data, topics.PRESSURE.type), self.rt.monotonic_s())
        else:
            self._idle_pressure = (data, self.rt.monotonic_s())

    def _on_pressure(self, message, received: float) -> None:
        reading = messages.read_gauge_pressure(message)
        if reading.valid:
            self._last["pressure"] = (reading.t_s, reading.pressure_kpa, None, received)
        elif reading.status in ("saturated_high", "saturated_low"):
            self._last["pressure"] = (reading.t_s, None, reading.status.split("_")[1], received)
        else:
            return   # stale or fault readings are not pressures; staleness shows by their absence
        if self.busy:
            self.sequencer.on_pressure(*self._last["pressure"])

    def _on_state(self, message) -> None:
        belief = messages.read_actuator_state(message)
        self.belief = belief
        state = belief.state if belief.probability >= self.min_belief else None
        self._last["state"] = (belief.t_s, state)
        if self.busy:
            if belief.fault_reason and not self._belief_fault:
                self._belief_fault = belief.fault_reason
            self.sequencer.on_state(*self._last["state"])

    def _on_pump(self, message) -> None:
        status = messages.read_pump_status(message)
        fault = (status.fault or status.state) if status.state in PUMP_FAULT_STATES else None
        self._last["pump"] = (status.t_s, status.pumped_volume_ml, fault)
        if self.busy:
            self.sequencer.on_pump(*self._last["pump"])

    # -- paths ---------------------------------------------------------------------------------
    def _on_plan(self, message) -> None:
        refused = self.execute(message)
        if refused:
            # the sender sees it: a status for that plan, which names why
            self._publish_status_values("warn", f"path refused: {refused}", {
                "plan_ns": messages.stamp_ns(message.header.stamp), "phase": "refused",
                "success": False, "outcome": "refused"})

    def execute(self, path_message) -> str | None:
        """Start a PressurePath; returns why it was refused, or None."""
        if self.busy:
            reason = "a path is running (a new target preempts it through the planner)"
            self.rt.logger.warning(f"path refused: {reason}")
            return reason
        if self._idle_pressure is not None:
            data, received = self._idle_pressure
            self._idle_pressure = None
            self._on_pressure(messages.deserialize(data, topics.PRESSURE.type), received)
        setpoints = [(w.pressure_kpa, w.expected_state) for w in messages.read_waypoints(path_message)]
        try:
            start_state, start_kpa = messages.read_path_start(path_message)
            plan = plan_from_setpoints(
                self.actuator, start_state, start_kpa, setpoints,
                k_sigma=self.k_sigma, limits_kpa=self.limits_kpa, flow_ml_min=self.settings.flow_ml_min)
            sequencer = Sequencer(plan, self.actuator, self.settings)
        except MuaoriError as exc:
            self.rt.logger.error(f"path refused: {exc}")
            return str(exc)
        for key, feed in (("pressure", sequencer.on_pressure), ("state", sequencer.on_state),
                          ("pump", sequencer.on_pump)):
            if key in self._last:
                feed(*self._last[key])
        self.sequencer = sequencer
        self._belief_fault = self.belief.fault_reason if self.belief is not None else ""
        self.plan_ns = messages.stamp_ns(path_message.header.stamp)
        self.runs.append({"plan_ns": self.plan_ns, "started_s": self.rt.now_s(),
                          "waypoints": len(plan.waypoints), "snaps_expected": plan.snaps_expected})
        sequencer.start(self.rt.now_s())
        if self._timer is None:
            self._timer = self.rt.timer(self.period_s, self._on_tick)
        self.rt.logger.info(f"executing a path of {len(plan.waypoints)} waypoint(s)")
        return None

    def _preempt(self, reason: str) -> bool:
        """Stop the running path for a new goal; the goal it served ends `preempted`."""
        if not (self.busy and self.sequencer.preempt(reason)):
            return False
        self.rt.logger.warning(f"path preempted: {reason}")
        self._end_goal(self.goal, "preempted", reason)
        self.goal = None
        return True

    def _on_preempt(self, message) -> None:
        """The planner has a new target: stop what runs (and drop a goal waiting to run)."""
        reason = message.data or "a new target"
        self._end_goal(self._next_goal, "preempted", reason)
        self._next_goal = None
        if not self._preempt(reason) and not self.busy and self.goal is not None:
            self._end_goal(self.goal, "preempted", reason)   # still being planned
            self.goal = None

    # -- the reach action ----------------------------------------------------------------------
    def _accept_goal(self, goal) -> str | None:
        """None takes the goal; a reason rejects it (an action server's goal response)."""
        if self.busy and self.sequencer.phase in SAFE_PHASES:
            reason = "the sequencer is returning to safety after a fault; send the goal when it is safe"
        elif self.busy_policy == "refuse" and (self.busy or self.goal is not None or self._next_goal):
            reason = "a path is running and busy_policy is refuse"
        else:
            return None
        self.rt.logger.warning(f"reach goal rejected: {reason}")
        return reason

    def _on_goal(self, handle) -> None:
        if self._accept_goal(handle.goal) is not None:   # things changed since it was accepted
            handle.abort(messages.reach_result(False, "busy: a path is running", outcome="refused"))
            return
        reason = "preempted by a new reach goal"
        self._end_goal(self._next_goal, "preempted", reason)
        self._next_goal = None
        if self.busy:
            self._preempt(reason)
            self._next_goal = handle          # planned once the preempted path has stopped
            return
        self._end_goal(self.goal, "preempted", reason)   # one still being planned
        self._plan_goal(handle)

    def _plan_goal(self, handle) -> None:
        self.goal = handle
        self._goal_target_mm = None if handle.goal.target_state else \
            messages.read_point_stamped(handle.goal.target)[1]
        request = messages.plan_request(handle.goal.target, handle.goal.target_state)
        self.rt.call_service(topics.PLAN_SERVICE, request, partial(self._on_planned, handle),
                             partial(self._on_plan_failed, handle))

    def _on_plan_failed(self, handle, reason: str) -> None:
        """No planner answered: the goal ends here instead of waiting forever."""
        if handle is self.goal:
            self.goal = None
        self.rt.logger.error(f"reach goal aborted: {reason}")
        if handle.active:
            handle.abort(messages.reach_result(False, reason))

    def _on_planned(self, handle, response) -> None:
        if handle is not self.goal or not handle.active:
            return       # preempted or cancelled while it was being planned
        if not response.success:
            self.rt.logger.warning(f"reach goal rejected: {response.message}")
            handle.abort(messages.reach_result(False, response.message))
            self.goal = None
            return
        refused = self.execute(response.path)
        if refused:
            handle.abort(messages.reach_result(False, refused, outcome="refused"))
            self.goal = None

    def _end_goal(self, handle, outcome: str, reason: str) -> None:
        if handle is not None and handle.active:
            belief = self.belief
            handle.abort(messages.reach_result(
                False, f"{outcome}: {reason}", self.diagram, belief.state if belief else 0,
                belief.tip_mm if belief else (math.nan,) * 3, outcome=outcome,
                probability=belief.probability if belief else math.nan, belief_fault=self._belief_fault))

    def _finish_goal(self, outcome: Outcome) -> None:
        """The result is what the estimator believes now (state, tip and its distance to a
        point goal), not what the plan expected: a goal is reached only if the actuator is."""
        handle, self.goal = self.goal, None
        if handle is None or not handle.active:
            return
        belief = self.belief
        state, tip = (belief.state, belief.tip_mm) if belief else (0, (math.nan,) * 3)
        error = float(math.dist(tip, self._goal_target_mm)) if self._goal_target_mm is not None and belief \
            else math.nan
        result = messages.reach_result(outcome.success, outcome.message, self.diagram, state, tip, error,
                                       outcome=outcome.kind,
                                       probability=belief.probability if belief else math.nan,
                                       belief_fault=self._belief_fault)
        if outcome.success:
            handle.succeed(result)
        elif outcome.kind == "cancelled":
            handle.canceled(result)
        else:
            handle.abort(result)

    # -- control -------------------------------------------------------------------------------
    def _on_tick(self) -> None:
        sequencer = self.sequencer
        if sequencer is None:
            return
        now = self.rt.now_s()
        if self.goal is not None and self.goal.cancel_requested:
            sequencer.cancel("cancelled by the action client")
        was_finished = sequencer.finished
        flow = sequencer.tick(now, self.rt.monotonic_s())
        if flow != self._sent_flow:
            mode = "flow" if flow else "stop"
            self.command_publisher.publish(messages.pump_command(now, mode, flow))
            self._sent_flow = flow
        for event in sequencer.drain_events():
            self.rt.logger.info(f"sequencer: {event}")
            if event.startswith("fault"):
                self.rt.logger.info(f"sequencer: {self.pressure_messages} pressure messages so far; "
                                    f"clock {now:.3f} s, monotonic {self.rt.monotonic_s():.3f} s")
        progress = None
        if (self.plan_ns, *sequencer.status_key()) != self._last_status:
            progress = sequencer.progress()
            if not sequencer.finished:
                self._publish_status(progress)
        for handle in (self.goal, self._next_goal):
            if handle is not None and handle.active and not sequencer.finished:
                self._send_feedback(handle, progress or sequencer.progress())
        if sequencer.finished and not was_finished:
            self._path_ended(sequencer)

    def _send_feedback(self, handle, progress) -> None:
        """Feedback when it changes, at most once a feedback period (monotonic time): a
        console shows what the sequencer does, not a flood."""
        current = self._last.get("state", (0, None))[1] or 0
        pressure = progress.pressure_kpa if progress.pressure_kpa is not None else math.nan
        content = (progress.phase, progress.waypoint, current,
                   round(pressure / FEEDBACK_PRESSURE_STEP_KPA) if math.isfinite(pressure) else None)
        now = self.rt.monotonic_s()
        last = self._feedback.get(id(handle))
        if last is not None and (content == last[0] or now - last[1] < self.feedback_period_s):
            return
        self._feedback = {id(handle): (content, now)}   # per goal: a new goal hears at once
        handle.publish_feedback(messages.reach_feedback(
            progress.waypoint, progress.n_waypoints, current, pressure, progress.phase))

    def _path_ended(self, sequencer: Sequencer) -> None:
        """Judge the path, say so on the status (and to its goal), start a goal that waited."""
        belief = self.belief
        outcome = judge_outcome(sequencer, belief.state if belief else None,
                                belief.probability if belief else math.nan, self._belief_fault,
                                self.min_success)
        progress = sequencer.progress()
        self.runs[-1].update(self._run_summary(progress, outcome, belief))
        self._publish_status(progress, outcome)
        if not outcome.success and outcome.kind not in ("preempted", "cancelled") and sequencer.fault is None:
            self.rt.logger.warning(f"path ended without success: {outcome.message}")
        if self.goal is not None:
            self._finish_goal(outcome)
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        if self._next_goal is not None:
            handle, self._next_goal = self._next_goal, None
            if handle.active:
                self._plan_goal(handle)

    def _run_summary(self, progress, outcome: Outcome, belief) -> dict:
        fault = progress.fault
        return {"phase": progress.phase, "ended_s": self.rt.now_s(),
                "snaps_confirmed": progress.snaps_confirmed,
                "success": outcome.success, "outcome": outcome.kind, "message": outcome.message,
                "probability": belief.probability if belief else None,
                "belief_fault": self._belief_fault,
                "fault": None if fault is None else {"kind": fault.kind, "message": fault.message,
                                                     "t_s": fault.t_s}}

    def _publish_status(self, progress, outcome: Outcome | None = None) -> None:
        key = (self.plan_ns, progress.phase, progress.waypoint, progress.snaps_confirmed)
        if key == self._last_status and outcome is None:
            return
        self._last_status = key
        fault = progress.fault
        if outcome is not None:
            level = "ok" if outcome.success else "warn" if outcome.kind in ("preempted", "cancelled") \
                else "error"
            text = outcome.message
        else:
            level = "ok" if fault is None else ("warn" if fault.kind == "cancelled" else "error")
            text = fault.message if fault is not None else progress.phase
        values = {"plan_ns": self.plan_ns, "phase": progress.phase, "waypoint": progress.waypoint,
                  "waypoints": progress.n_waypoints, "snaps_expected": progress.snaps_expected,
                  "snaps_confirmed": progress.snaps_confirmed,
                  "setpoint_kpa": "" if progress.setpoint_kpa is None else f"{progress.setpoint_kpa:.3f}",
                  "fault_kind": "" if fault is None else fault.kind}
        if outcome is not None:
            belief = self.belief
            # belief_t: the stamp of the belief it was judged on (what a re-plan must not predate)
            values.update(success=outcome.success, outcome=outcome.kind,
                          probability="" if belief is None else f"{belief.probability:.4f}",
                          belief_fault=self._belief_fault,
                          belief_t="" if belief is None else repr(belief.t_s))
        self._publish_status_values(level, text, values)

    def _publish_status_values(self, level: str, text: str, values: dict) -> None:
        self.status_publisher.publish(messages.diagnostic_status(
            level, "muaori/sequencer", text, str(self.actuator.design),
            {k: (str(v).lower() if isinstance(v, bool) else v) for k, v in values.items()}))

    def _on_shutdown(self) -> None:
        # Pump stop first: it is the one message that must get out whatever else fails.
        self.command_publisher.publish(messages.pump_command(self.rt.now_s(), "stop"))
        if self.busy:
            self.sequencer.cancel("shutdown")
        for handle in (self.goal, self._next_goal):
            if handle is not None and handle.active:
                handle.abort(messages.reach_result(False, "shutdown: the sequencer node stopped",
                                                   outcome="cancelled"))
        self.goal = self._next_goal = None

    def report(self) -> dict:
        """The paths it ran, each with its outcome; a path that was no success (a sequencer
        fault, a faulted or uncertain belief, the wrong state) is one of the run's faults."""
        faults = [dict(run["fault"]) for run in self.runs if run.get("fault")]
        faults += [{"kind": run["outcome"], "message": run["message"], "t_s": run["ended_s"]}
                   for run in self.runs if run.get("fault") is None and "outcome" in run
                   and not run["success"] and run["outcome"] != "preempted"]
        return {"snaps_expected": sum(r["snaps_expected"] for r in self.runs),
                "snaps_confirmed": sum(r.get("snaps_confirmed", 0) for r in self.runs),
                "faults": sorted(faults, key=lambda f: f.get("t_s", 0.0)), "paths": self.runs}


def check_busy_policy(node: str, policy: str) -> None:
    if policy not in BUSY_POLICIES:
        raise ParameterError(f"node {node}: busy_policy must be one of {', '.join(BUSY_POLICIES)}, "
                             f"got {policy!r}")


SETTING_DESCRIPTIONS = {
    "flow_ml_min": "full pump rate (mL/min)",
    "min_flow_ml_min": "slowest rate near a set-point (mL/min)",
    "slow_band_kpa": "slow down inside this distance of a set-point (kPa)",
    "tolerance_kpa": "a settled pressure this close meets the set-point (kPa)",
    "settle_s": "wait with the pump stopped before judging the pressure (s)",
    "snap_wait_s": "time the estimator gets to confirm a snap (s)",
    "overshoot_step_kpa": "push a late snap's set-point this much further per retry (kPa)",
    "max_overshoot_kpa": "never push a set-point further than this (kPa)",
    "over_pressure_margin_kpa": "alarm this far past the pressure limits (kPa)",
    "stale_after_s": "a sensor silent this long is stale (s)",
    "return_tolerance_kpa": "the safe return ends this close to 0 kPa",
    "return_timeout_s": "give up the safe return after this long (s)",
}


def main(args: list[str] | None = None) -> int:
    from ..runtime.ros import run_node
    return run_node(SequencerNode, NODE_NAME, args)


if __name__ == "__main__":
    import sys
    sys.exit(main())

"""Node `sequencer`: executes pressure paths on the pump, closed loop.

Takes paths from `/muaori/plan` (or plans its own through the planner's `/muaori/plan_path`
service when a `/muaori/reach_target` action goal arrives), and runs each with the
`Sequencer` state machine on `/muaori/pressure`, `/muaori/state` and `/muaori/pump/status`,
commanding `/muaori/pump/command`. It publishes its progress and faults as a
DiagnosticStatus on `/muaori/sequencer/status`; the action gets feedback every tick and a
result when the path is done or has ended in the safe state. A path that arrives while
another runs is refused (cancel the action first).
"""
from __future__ import annotations

import math

from .model_parameters import actuator_from_parameters
from ..control.planner import plan_from_setpoints, structural_limits_kpa
from ..control.sequencer import Sequencer, SequencerSettings
from ..errors import MuaoriError, ParameterError
from ..io import messages, topics
from ..runtime.port import Runtime

NODE_NAME = "sequencer"
PUMP_FAULT_STATES = ("stalled", "safety_stop", "lost")


class SequencerNode:
    def __init__(self, rt: Runtime):
        self.rt = rt
        self.actuator = actuator_from_parameters(rt, NODE_NAME)
        self.k_sigma = rt.parameter("margin_sigma", 2.0, "threshold margin in spreads (as the planner)")
        low = rt.parameter("min_pressure_kpa", math.nan, "lowest allowed pressure (NaN: structural limit)")
        high = rt.parameter("max_pressure_kpa", math.nan, "highest allowed pressure (NaN: structural limit)")
        self.min_belief = rt.parameter("min_belief", 0.5, "trust the estimator's state above this probability")
        period_s = rt.parameter("period_s", 0.05, "control period (s)")
        defaults = SequencerSettings()
        try:
            self.settings = SequencerSettings(**{
                name: float(rt.parameter(name, getattr(defaults, name), description))
                for name, description in SETTING_DESCRIPTIONS.items()})
            self.settings.check()
        except ParameterError:
            raise   # already names the node and the parameter
        except MuaoriError as exc:
            raise ParameterError(f"node sequencer: {exc}") from exc
        if not (math.isfinite(period_s) and period_s > 0):
            raise ParameterError(f"node sequencer: period_s must be > 0, got {period_s}")
        s_low, s_high = structural_limits_kpa(self.actuator)
        self.limits_kpa = (s_low if math.isnan(low) else max(low, s_low),
                           s_high if math.isnan(high) else min(high, s_high))
        self.diagram = self.actuator.diagram
        self.command_publisher = rt.publisher(topics.PUMP_COMMAND)
        self.status_publisher = rt.publisher(topics.SEQUENCER_STATUS)
        rt.subscription(topics.PLAN, self._on_plan)
        rt.subscription(topics.PRESSURE, self._on_pressure)
        rt.subscription(topics.STATE, self._on_state)
        rt.subscription(topics.PUMP_STATUS, self._on_pump)
        rt.action_server(topics.REACH_ACTION, self._on_goal)
        rt.on_shutdown(self._on_shutdown)
        rt.timer(period_s, self._on_tick)
        self.sequencer: Sequencer | None = None
        self.belief: messages.BeliefReading | None = None
        self.pressure_messages = 0
        self._goal_target_mm = None      # the reach goal's point (mm), None for a state goal
        self.plan_ns: int | None = None
        self.goal = None
        self.runs: list[dict] = []
        self._last: dict = {}          # latest inputs, replayed into a new sequencer at start
        self._sent_flow: float | None = None
        self._last_status: tuple | None = None

    @property
    def busy(self) -> bool:
        return self.sequencer is not None and not self.sequencer.finished

    # -- inputs ------------------------------------------------------------------------------
    def _on_pressure(self, message) -> None:
        reading = messages.read_gauge_pressure(message)
        received = self.rt.monotonic_s()
        self.pressure_messages += 1
        if reading.valid:
            self._last["pressure"] = (reading.t_s, reading.pressure_kpa, None, received)
        elif reading.status in ("saturated_high", "saturated_low"):
            self._last["pressure"] = (reading.t_s, None, reading.status.split("_")[1], received)
        else:
            return   # stale or fault readings are not pressures; staleness shows by their absence
        if self.sequencer is not None:
            self.sequencer.on_pressure(*self._last["pressure"])

    def _on_state(self, message) -> None:
        belief = messages.read_actuator_state(message)
        self.belief = belief
        state = belief.state if belief.probability >= self.min_belief else None
        self._last["state"] = (belief.t_s, state)
        if self.sequencer is not None:
            self.sequencer.on_state(*self._last["state"])

    def _on_pump(self, message) -> None:
        status = messages.read_pump_status(message)
        fault = (status.fault or status.state) if status.state in PUMP_FAULT_STATES else None
        self._last["pump"] = (status.t_s, status.pumped_volume_ml, fault)
        if self.sequencer is not None:
            self.sequencer.on_pump(*self._last["pump"])

    # -- paths ---------------------------------------------------------------------------------
    def _on_plan(self, message) -> None:
        self.execute(message)

    def execute(self, path_message) -> str | None:
        """Start a PressurePath; returns why it was refused, or None."""
        if self.busy:
            reason = "a path is running; cancel it first"
            self.rt.logger.warning(f"path refused: {reason}")
            return reason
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
        self.plan_ns = messages.stamp_ns(path_message.header.stamp)
        self.runs.append({"plan_ns": self.plan_ns, "started_s": self.rt.now_s(),
                          "waypoints": len(plan.waypoints), "snaps_expected": plan.snaps_expected})
        sequencer.start(self.rt.now_s())
        self.rt.logger.info(f"executing a path of {len(plan.waypoints)} waypoint(s)")
        return None

    # -- the reach action ----------------------------------------------------------------------
    def _on_goal(self, handle) -> None:
        if self.busy or self.goal is not None:
            handle.abort(messages.reach_result(False, "busy: a path is running"))
            return
        self.goal = handle
        self._goal_target_mm = None if handle.goal.target_state else \
            messages.read_point_stamped(handle.goal.target)[1]
        request = messages.plan_request(handle.goal.target, handle.goal.target_state)
        self.rt.call_service(topics.PLAN_SERVICE, request, self._on_planned, self._on_plan_failed)

    def _on_plan_failed(self, reason: str) -> None:
        """No planner answered: the goal ends here instead of waiting forever."""
        handle, self.goal = self.goal, None
        self.rt.logger.error(f"reach goal aborted: {reason}")
        if handle is not None and handle.active:
            handle.abort(messages.reach_result(False, reason))

    def _on_planned(self, response) -> None:
        handle = self.goal
        if handle is None or not handle.active:
            self.goal = None
            return
        if not response.success:
            self.rt.logger.warning(f"reach goal rejected: {response.message}")
            handle.abort(messages.reach_result(False, response.message))
            self.goal = None
            return
        refused = self.execute(response.path)
        if refused:
            handle.abort(messages.reach_result(False, refused))
            self.goal = None

    def _finish_goal(self) -> None:
        """The result is what the estimator believes now (state, tip and its distance to a
        point goal), not what the plan expected: a goal is reached only if the actuator is."""
        handle, sequencer = self.goal, self.sequencer
        self.goal = None
        if handle is None or not handle.active:
            return
        fault = sequencer.fault
        belief = self.belief
        if belief is None:
            handle.abort(messages.reach_result(False, "no state belief from the estimator"))
            return
        tip = belief.tip_mm
        error = float(math.dist(tip, self._goal_target_mm)) if self._goal_target_mm is not None else math.nan
        expected = sequencer.plan.waypoints[-1].expected_state if sequencer.plan.waypoints \
            else sequencer.plan.start_state
        if fault is None and belief.state != expected:
            handle.abort(messages.reach_result(
                False, f"the path ended but the estimator believes {self.diagram.label(belief.state)}, "
                       f"not {self.diagram.label(expected)}", self.diagram, belief.state, tip, error))
        elif fault is None:
            handle.succeed(messages.reach_result(True, "reached", self.diagram, belief.state, tip, error))
        elif fault.kind == "cancelled":
            handle.canceled(messages.reach_result(False, fault.message, self.diagram, belief.state, tip, error))
        else:
            handle.abort(messages.reach_result(False, f"{fault.kind}: {fault.message}", self.diagram,
                                               belief.state, tip, error))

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
        feedback = self.goal is not None and self.goal.active and not sequencer.finished
        if feedback or (self.plan_ns, *sequencer.status_key()) != self._last_status:
            progress = sequencer.progress()
            if feedback:
                current = self._last.get("state", (0, None))[1]
                self.goal.publish_feedback(messages.reach_feedback(
                    progress.waypoint, progress.n_waypoints, current if current is not None else 0,
                    progress.pressure_kpa if progress.pressure_kpa is not None else math.nan,
                    progress.phase))
            self._publish_status(progress)
        if sequencer.finished and not was_finished:
            self.runs[-1].update(self._run_summary(sequencer))
            if self.goal is not None:
                self._finish_goal()

    def _run_summary(self, sequencer) -> dict:
        progress = sequencer.progress()
        fault = progress.fault
        return {"phase": progress.phase, "ended_s": self.rt.now_s(),
                "snaps_confirmed": progress.snaps_confirmed,
                "fault": None if fault is None else {"kind": fault.kind, "message": fault.message,
                                                     "t_s": fault.t_s}}

    def _publish_status(self, progress) -> None:
        key = (self.plan_ns, progress.phase, progress.waypoint, progress.snaps_confirmed)
        if key == self._last_status:
            return
        self._last_status = key
        fault = progress.fault
        level = "ok" if fault is None else ("warn" if fault.kind == "cancelled" else "error")
        values = {"plan_ns": self.plan_ns, "phase": progress.phase, "waypoint": progress.waypoint,
                  "waypoints": progress.n_waypoints, "snaps_expected": progress.snaps_expected,
                  "snaps_confirmed": progress.snaps_confirmed,
                  "setpoint_kpa": "" if progress.setpoint_kpa is None else f"{progress.setpoint_kpa:.3f}",
                  "fault_kind": "" if fault is None else fault.kind}
        text = fault.message if fault is not None else progress.phase
        self.status_publisher.publish(messages.diagnostic_status(
            level, "muaori/sequencer", text, str(self.actuator.design), values))

    def _on_shutdown(self) -> None:
        # Pump stop first: it is the one message that must get out whatever else fails.
        self.command_publisher.publish(messages.pump_command(self.rt.now_s(), "stop"))
        if self.busy:
            self.sequencer.cancel("shutdown")
        handle, self.goal = self.goal, None
        if handle is not None and handle.active:
            handle.abort(messages.reach_result(False, "shutdown: the sequencer node stopped"))

    def report(self) -> dict:
        faults = [run["fault"] for run in self.runs if run.get("fault")]
        return {"snaps_expected": sum(r["snaps_expected"] for r in self.runs),
                "snaps_confirmed": sum(r.get("snaps_confirmed", 0) for r in self.runs),
                "faults": faults, "paths": self.runs}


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
    "tube_resistance_kpa_s_per_ml": "sensor-to-cavity resistance (0: measured at rate changes)",
    "return_tolerance_kpa": "the safe return ends this close to 0 kPa",
    "return_timeout_s": "give up the safe return after this long (s)",
}


def main(args: list[str] | None = None) -> int:
    from ..runtime.ros import run_node
    return run_node(SequencerNode, NODE_NAME, args)


if __name__ == "__main__":
    import sys
    sys.exit(main())

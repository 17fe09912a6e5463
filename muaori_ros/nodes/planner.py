"""Node `planner`: targets in, pressure paths out (`ros2 run muaori_ros planner`).

- `/muaori/target` (PointStamped, frame checked): plans from the estimator's current belief
  (`/muaori/state`) and publishes the path on `/muaori/plan` for the sequencer to execute.
- Service `/muaori/plan_path` (PlanPath): the same plan, returned and not executed (the
  sequencer's reach action calls it).
- Parameters `targets_mm` / `target_states` make a tour (scenes): planned as a whole at start
  (order `given`, `shortest` or `decreasing`, `cycles` times), then sent leg by leg, each leg
  re-planned from the belief once the sequencer (`/muaori/sequencer/status`) has finished the
  one before. A fault there, or a path that was no success, ends the tour.

It plans nothing before it has the estimator's belief and the pump's status (the syringe's
content bounds every plan). Its answer to every target goes on `/muaori/planner/status`
(latched DiagnosticStatus: `event` planned, preempting, refused, rejected, ..., and why), so a
sender that cannot read the log -- `ros2 topic pub` -- can watch it; refusals and rejections
are also logged at WARN.

A target while a path runs (`busy_policy`, shared with the sequencer): `preempt` checks that
it can be planned, asks the sequencer to stop the running path (`/muaori/sequencer/preempt`),
and once it reports the path stopped, plans from the belief there and sends the new path (a
tour in progress ends `preempted`); `refuse` turns it away. While the sequencer returns to
safety after a fault every target is refused. A target that is not finite, in another frame
or out of reach is rejected with the reason; the node stays ready for the next one.
"""
from __future__ import annotations

import math

from .latest import Latest
from .model_parameters import actuator_from_parameters
from ..commands.plan import parse_point
from ..control.planner import ORDERS, Planner, PlannerSettings, PointGoal, StateGoal, Syringe
from ..control.sequencer import ACTIVE_PHASES, FINISHED_PHASES, SAFE_PHASES
from ..errors import MessageError, MuaoriError, ParameterError
from ..io import messages, topics
from ..runtime.port import Runtime
from .frames import DEFAULT_FRAME
from .sequencer import check_busy_policy

NODE_NAME = "planner"
# A path just sent counts as running until the sequencer's status names it, at most this long
# of the node's clock (no sequencer in the graph: the next target is planned all the same).
PLAN_ACK_S = 5.0
# A target waiting for a preempted path to stop is refused after this long (node clock).
PREEMPT_TIMEOUT_S = 30.0


class PlannerNode:
    def __init__(self, rt: Runtime):
        self.rt = rt
        self.actuator = actuator_from_parameters(rt, NODE_NAME)
        self.frame_id = rt.parameter("frame_id", DEFAULT_FRAME, "frame targets must be given in")
        low = rt.parameter("min_pressure_kpa", math.nan, "lowest pressure to plan for (NaN: structural limit)")
        high = rt.parameter("max_pressure_kpa", math.nan, "highest pressure to plan for (NaN: structural limit)")
        self.syringe_ml = rt.parameter("syringe_capacity_ml", 60.0, "syringe capacity (mL)")
        # text, not arrays: an empty array parameter has no type in ROS 2 (it cannot be declared)
        targets = rt.parameter("targets_mm", "", "tour targets 'x,y,z; x,y,z' (mm, base frame)")
        states = rt.parameter("target_states", "", "tour goal states, e.g. '10, 01, 11'")
        self.order = rt.parameter("order", "given", "tour order: given, shortest or decreasing")
        self.cycles = rt.parameter("cycles", 1, "repeat the tour this many times")
        self.start_delay_s = rt.parameter("start_delay_s", 1.0, "wait this long before the tour")
        self.busy_policy = rt.parameter("busy_policy", "preempt",
                                        "a target while a path runs: preempt or refuse")
        check_busy_policy(NODE_NAME, self.busy_policy)
        try:
            settings = PlannerSettings(
                k_sigma=rt.parameter("margin_sigma", 2.0, "threshold margin in spreads"),
                flow_ml_min=rt.parameter("flow_ml_min", 10.0, "flow rate plans are timed at (mL/min)"),
                pressure_limits_kpa=None if math.isnan(low) and math.isnan(high) else (
                    -math.inf if math.isnan(low) else low, math.inf if math.isnan(high) else high),
                max_error_mm=rt.parameter("max_error_mm", 5.0, "reject targets farther than this (mm)"),
                continuum=rt.parameter("continuum", True, "plan on the continuum, not only the paper's points"))
            self.planner = Planner(self.actuator, settings)
            if self.order not in ORDERS:
                raise ParameterError(f"order must be one of {', '.join(ORDERS)}")
            self.tour_goals = [PointGoal(parse_point(t)) for t in targets.split(";") if t.strip()]
            self.tour_goals += [StateGoal(self.actuator.diagram.parse_state(s))
                                for s in states.split(",") if s.strip()]
        except ParameterError:
            raise   # already names the node and the parameter
        except MuaoriError as exc:
            raise ParameterError(f"node planner: {exc}") from exc
        self.diagram = self.actuator.diagram
        self.design_text = str(self.actuator.design)
        self._belief = Latest(messages.read_actuator_state)
        self._pump_status = Latest(messages.read_pump_status)
        self._warned_syringe = False
        self._ready = False
        self._sequencer: messages.Diagnostic | None = None   # its newest status
        self._awaiting: tuple[int, float] | None = None      # (plan ns, sent at) not yet seen running
        self._pending: tuple[object, str, float] | None = None   # (goal, what, since): preempting for it
        self._preempting: str | None = None      # plan_ns the last preempt request was for
        self._replan_after: float | None = None  # belief stamp the waiting target is planned after
        self.plan_publisher = rt.publisher(topics.PLAN)
        self.status_publisher = rt.publisher(topics.PLANNER_STATUS)
        self.preempt_publisher = rt.publisher(topics.PREEMPT)
        rt.subscription(topics.STATE, self._on_state)
        rt.subscription(topics.PUMP_STATUS, self._on_pump)
        rt.subscription(topics.TARGET, self._on_target)
        rt.subscription(topics.SEQUENCER_STATUS, self._on_sequencer)
        rt.service(topics.PLAN_SERVICE, self._on_plan_request)
        self.rejections: list[str] = []
        self.tour = None                 # the whole tour's plan, once made
        self.legs: list[dict] = []       # per leg: what was planned and what came of it
        self.tour_state = "none" if not self.tour_goals else "waiting"
        self._sent_plan_ns: int | None = None
        self._start_s = rt.now_s() + self.start_delay_s
        # waits for the first belief (and the start delay), then plans the tour once
        self._tour_timer = rt.timer(0.1, self._on_tour_tick) if self.tour_goals else None
        self._say("waiting", "waiting for the estimator's belief and the pump's status")

    @property
    def finished(self) -> bool:
        return self.tour_state in ("done", "aborted", "rejected", "preempted")

    # -- inputs ------------------------------------------------------------------------------
    def _on_state(self, message) -> None:
        self._belief.take(message)
        self._check_ready()
        if self._replan_after is not None:
            self._replan()
        if self._pending is not None and self.rt.now_s() - self._pending[2] > PREEMPT_TIMEOUT_S:
            _, what, _ = self._pending
            self._pending = None
            self._refuse(what, f"the running path did not stop within {PREEMPT_TIMEOUT_S:g} s")

    def _on_pump(self, message) -> None:
        self._pump_status.take(message)
        self._check_ready()

    def _check_ready(self) -> None:
        if not self._ready and self._belief.value is not None and self._pump_status.value is not None:
            self._ready = True
            self.rt.logger.info("ready for targets: belief and pump status received")
            self._say("ready", "ready for targets")

    def _not_ready(self) -> str | None:
        if self._ready:
            return None
        missing = [what for what, latest in (("the estimator's belief (/muaori/state)", self._belief),
                                              ("the pump's status (/muaori/pump/status)", self._pump_status))
                   if latest.value is None]
        return "not ready: no " + " and no ".join(missing) + " yet"

    # -- what the sender sees --------------------------------------------------------------------
    def _say(self, event: str, text: str, level: str = "ok", **values) -> None:
        """The planner's status: its last answer, for whoever sent the target."""
        self.status_publisher.publish(messages.diagnostic_status(
            level, "muaori/planner", text, self.design_text,
            {"event": event, "busy_policy": self.busy_policy, **values}))

    def _refuse(self, what: str, reason: str) -> None:
        """Turned away while it could have been planned (busy, not ready): status and WARN."""
        text = f"{what} refused: {reason}"
        self.rejections.append(text)
        self.rt.logger.warning(text)
        self._say("refused", text, "warn")

    @property
    def sequencer_phase(self) -> str:
        return self._sequencer.values.get("phase", "idle") if self._sequencer is not None else "idle"

    @property
    def path_running(self) -> bool:
        """A path runs or stops, or one was just sent and the sequencer has not said so yet."""
        if self._awaiting is not None and self.rt.now_s() - self._awaiting[1] > PLAN_ACK_S:
            self._awaiting = None
        return self._awaiting is not None or self.sequencer_phase in ACTIVE_PHASES + ("stopping",)

    @property
    def belief(self) -> messages.BeliefReading | None:
        """The estimator's newest belief (None before its first)."""
        return self._belief.value

    @property
    def syringe_remaining_ml(self) -> float:
        """What the pump's newest status says is left in the syringe (NaN before one came)."""
        status = self._pump_status.value
        return math.nan if status is None else status.syringe_remaining_ml

    def _syringe(self) -> Syringe:
        remaining = self.syringe_remaining_ml
        if not math.isfinite(remaining):
            remaining = self.syringe_ml / 2.0   # unknown: assume the usual half-full start
            if not self._warned_syringe:        # once: a tour plans, then plans each leg
                self.rt.logger.warning("syringe content unknown: planning with a half-full syringe")
                self._warned_syringe = True
        return Syringe(self.syringe_ml, min(max(remaining, 0.0), self.syringe_ml))

    def _start(self) -> tuple[int, float]:
        if self.belief is None:
            raise MuaoriError("no state belief yet from the estimator (/muaori/state)")
        start_kpa = self.belief.pressure_kpa if math.isfinite(self.belief.pressure_kpa) else 0.0
        low, high = self.diagram.stable_interval(self.belief.state)
        # the believed pressure can sit a hair outside the believed state's interval (noise)
        return self.belief.state, min(max(start_kpa, low + 1e-6), high - 1e-6)

    def _goal_from(self, target, target_state: str):
        if target_state:
            return StateGoal(self.diagram.parse_state(target_state))
        frame, xyz = messages.read_point_stamped(target)
        if frame != self.frame_id:
            raise MuaoriError(f"target is in frame {frame!r}, expected {self.frame_id!r}")
        return PointGoal(tuple(float(v) for v in xyz))

    def plan_goal(self, goal):
        start_state, start_kpa = self._start()
        return self.planner.plan([goal], start_state, start_kpa, self._syringe())

    def _path_message(self, plan):
        leg = plan.legs[-1] if plan.legs else None
        volume = sum(abs(w.volume_ml - (plan.waypoints[i - 1].volume_ml if i else 0.0))
                     for i, w in enumerate(plan.waypoints))
        from ..model.pressure_path import PressurePath
        sweeps = tuple(s for leg_ in plan.legs for s in leg_.path.sweeps)
        path = PressurePath(plan.start_state, plan.start_kpa, plan.goal_state,
                            leg.goal.pressure_kpa if leg else plan.start_kpa, sweeps,
                            plan.predicted_seconds, "time")
        return messages.pressure_path(
            self.rt.now_s(), path, self.diagram, self.design_text,
            predicted_tip_mm=leg.goal.tip_mm if leg else (math.nan,) * 3,
            predicted_error_mm=plan.predicted_error_mm if plan.predicted_error_mm is not None else math.nan,
            predicted_seconds=plan.predicted_seconds, pumped_volume_ml=volume)

    def _reject(self, what: str, exc: Exception) -> None:
        text = f"{what} rejected: {exc}"
        self.rejections.append(text)
        self.rt.logger.warning(text)
        self._say("rejected", text, "warn")

    def _on_target(self, message) -> None:
        what = "target"
        try:
            goal = self._goal_from(message, "")
            what = f"target {_mm(goal.target_mm)}"
            if (why := self._not_ready()) is not None:
                self._refuse(what, why)
                return
            if self.sequencer_phase in SAFE_PHASES:
                self._refuse(what, "the sequencer is returning to safety after a fault "
                                   f"({self.sequencer_phase}); send it again when it is safe")
                return
            running = self.path_running or self._pending is not None
            if running and self.busy_policy == "refuse":
                self._refuse(what, "a path is running (busy_policy: refuse)")
                return
            plan = self.plan_goal(goal)     # a target that cannot be planned stops nothing
        except (MuaoriError, MessageError) as exc:
            self._reject(what, exc)
            return
        if running:
            self._preempt_for(goal, what)
        else:
            self._publish(plan, what)

    def _preempt_for(self, goal, what: str) -> None:
        """Stop the running path; `goal` is planned from the belief once it has stopped."""
        replaced = self._pending is not None
        self._pending = (goal, what, self.rt.now_s())
        if self._replan_after is not None:    # the path has stopped already: the newest target wins
            self._replan()
            return
        if self.tour_state == "running":
            self.tour_state = "preempted"
            self.rt.logger.warning(f"tour preempted by {what}")
        self._request_preempt(what)
        self.rt.logger.info(f"{what}: preempting the running path; planned from the belief once "
                            "it has stopped")
        self._say("preempting", f"{what}: stopping the running path"
                  + (" (it replaces the target that waited)" if replaced else ""))

    def _request_preempt(self, what: str) -> None:
        self._preempting = self._sequencer.values.get("plan_ns") if self._sequencer else None
        self.preempt_publisher.publish(messages.text(f"preempted by {what} on /muaori/target"))

    def _on_plan_request(self, request):
        try:
            if (why := self._not_ready()) is not None:
                raise MuaoriError(why)
            goal = self._goal_from(request.target, request.target_state)
            plan = self.plan_goal(goal)
        except (MuaoriError, MessageError) as exc:
            self._reject("plan request", exc)
            return messages.plan_response(False, str(exc))
        if self._pending is not None:   # a reach goal came after that target: it wins
            _, what, _ = self._pending
            self._pending = None
            self._refuse(what, "a reach goal came after it")
        self._say("planned", f"plan request: planned to {self.diagram.label(plan.goal_state)}, "
                             f"{plan.predicted_seconds:.1f} s")
        return messages.plan_response(True, "", self._path_message(plan))

    def _publish(self, plan, what: str) -> int:
        """Publish a plan; returns its stamp (ns), by which the sequencer's status names it."""
        message = self._path_message(plan)
        self.plan_publisher.publish(message)
        plan_ns = messages.stamp_ns(message.header.stamp)
        self._awaiting = (plan_ns, self.rt.now_s())
        text = (f"{what}: plan to {self.diagram.label(plan.goal_state)}, "
                f"{len(plan.waypoints)} waypoint(s), {plan.predicted_seconds:.1f} s")
        self.rt.logger.info(text)
        self._say("planned", text, plan_ns=plan_ns)
        return plan_ns

    # -- tours ---------------------------------------------------------------------------------
    def _on_tour_tick(self) -> None:
        if self.tour_state != "waiting" or self.rt.now_s() < self._start_s or not self._ready:
            return
        self._tour_timer.cancel()      # one try: planned, or rejected with the reason
        try:
            start_state, start_kpa = self._start()
            self.tour = self.planner.plan(self.tour_goals, start_state, start_kpa, self._syringe(),
                                          order=self.order, cycles=self.cycles)
        except MuaoriError as exc:
            self._reject("tour", exc)
            self.tour_state = "rejected"
            return
        self.tour_state = "running"
        self._send_leg(0)

    def _send_leg(self, index: int) -> None:
        leg = self.tour.legs[index]
        try:
            start_state, start_kpa = self._start()
            plan = self.planner.leg_from(leg.goal, start_state, start_kpa, self._syringe(), leg.target_mm)
        except MuaoriError as exc:
            self._reject(f"tour leg {index + 1}", exc)
            self.tour_state = "aborted"
            return
        self.legs.append({"target_mm": list(leg.target_mm) if leg.target_mm else None,
                          "planned_state": self.diagram.label(leg.goal.state),
                          "planned_pressure_kpa": leg.goal.pressure_kpa,
                          "predicted_tip_mm": list(leg.goal.tip_mm),
                          "predicted_error_mm": plan.predicted_error_mm,
                          "predicted_seconds": plan.predicted_seconds,
                          "snaps_expected": plan.snaps_expected,
                          "started_s": self.rt.now_s()})
        # only the tour's own legs: a target sent meanwhile (refused by a busy sequencer,
        # or run between legs) must not be taken for the leg the tour waits on
        self._sent_plan_ns = self._publish(plan, f"tour leg {index + 1}")

    def _on_sequencer(self, message) -> None:
        status = messages.read_diagnostic_status(message)
        self._sequencer = status
        phase = status.values.get("phase")
        if self._awaiting is not None and status.values.get("plan_ns") == str(self._awaiting[0]):
            self._awaiting = None
            if phase == "refused":
                self._refuse("plan", f"the sequencer refused it: {status.message}")
        if self._pending is not None and phase in ACTIVE_PHASES and \
                status.values.get("plan_ns") != self._preempting:
            # a path that started after the request went out (topics keep no order between
            # them): ask again, for this one
            self._request_preempt(self._pending[1])
        if self._pending is not None and phase in FINISHED_PHASES:
            # the sequencer judged the stop on a belief this recent: plan from one at least as new
            self._replan_after = float(status.values.get("belief_t") or "-inf")
            self._replan()
        self._tour_leg_status(status, phase)

    def _replan(self) -> None:
        """The waiting target, planned from where the preempted path stopped, as the estimator
        believes it now: once this node's belief is as recent as the one the stop was judged on
        (the sequencer may have heard it first)."""
        belief = self.belief
        if self._pending is None or self._replan_after is None or belief is None or \
                belief.t_s < self._replan_after:
            return
        goal, what, _ = self._pending
        self._pending = self._replan_after = None
        try:
            self._publish(self.plan_goal(goal), what)
        except MuaoriError as exc:
            self._reject(what, exc)

    def _tour_leg_status(self, status, phase: str) -> None:
        if self.tour_state not in ("running", "preempted") or \
                status.values.get("plan_ns") != str(self._sent_plan_ns):
            return
        if phase == "refused":
            self.tour_state = "aborted"
            return
        if phase not in FINISHED_PHASES or "seconds" in self.legs[-1]:
            return
        record = self.legs[-1]
        record["seconds"] = self.rt.now_s() - record["started_s"]
        belief = self.belief
        if belief is not None:
            record["reached_state"] = self.diagram.label(belief.state)
            record["reached_tip_mm"] = belief.tip_mm.tolist()
            if record["target_mm"] is not None:
                record["error_mm"] = float(math.dist(belief.tip_mm, record["target_mm"]))
        record["success"] = status.values.get("success") == "true"
        record["outcome"] = status.values.get("outcome", phase)
        if phase == "safe":
            record["fault"] = status.values.get("fault_kind", "")
        if self.tour_state == "preempted" or record["outcome"] == "preempted":
            self.tour_state = "preempted"
            return
        if not record["success"]:
            self.tour_state = "aborted"
            self.rt.logger.warning(f"tour aborted at leg {len(self.legs)}: {status.message}")
            return
        if len(self.legs) == len(self.tour.legs):
            self.tour_state = "done"
            self.rt.logger.info("tour done")
        else:
            self._send_leg(len(self.legs))

    def report(self) -> dict:
        return {"tour": self.tour_state, "targets": self.legs, "rejections": self.rejections}

    def progress(self) -> tuple[float, float, str] | None:
        """(seconds into the tour, seconds the plans predict for it, what): the end that
        stops a scene run `until: planner`. Finished legs count with the time they took,
        the current one with its plan's prediction; None before the tour is planned."""
        if self.tour is None or not self.legs:
            return None
        done = [leg["seconds"] for leg in self.legs if "seconds" in leg]
        current = self.legs[-1]
        elapsed = sum(done) + (0.0 if "seconds" in current else self.rt.now_s() - current["started_s"])
        planned_ahead = sum(leg.seconds for leg in self.tour.legs[len(self.legs):])
        total = sum(done) + (0.0 if "seconds" in current else current["predicted_seconds"]) + planned_ahead
        return elapsed, total, f"s of the plan (leg {len(self.legs)}/{len(self.tour.legs)})"


def _mm(point) -> str:
    return "(" + ", ".join(f"{v:.2f}" for v in point) + ") mm"


def main(args: list[str] | None = None) -> int:
    from ..runtime.ros import run_node
    return run_node(PlannerNode, NODE_NAME, args)


if __name__ == "__main__":
    import sys
    sys.exit(main())

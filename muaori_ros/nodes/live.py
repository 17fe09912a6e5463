"""Node `live`: the running graph on the Foxglove WebSocket protocol, and control from a viewer.

Every topic of the stack (muaori_ros.io.topics) is advertised from the start, taken with a
raw subscription and served as a channel with its ros2msg schema and the published CDR
bytes unchanged, stamped with the node's clock; with `sim_clock` the node also publishes the graph's time on the `/clock` channel
(for a graph where no node publishes /clock: the in-process runner's) and as the protocol's
server time, so a viewer follows simulated time. What a viewer sends (muaori_ros.live.gate) is taken into
the graph by a timer of this node, so it reaches the other nodes as any ROS message would:

- a target point is first put to the planner's `/muaori/plan_path` (the planner's own check:
  frame, finite, reachable, and a plan from the current belief); refused, the viewer gets the
  planner's reason as a status message; taken, it is published on `/muaori/target` for the
  planner, which plans it as every target;
- a target (point or state) while the sequencer runs a path is refused with that reason
  (the sequencer would refuse the path; the viewer would not hear why);
- a target state is asked of the planner's `/muaori/plan_path`, and the path it returns is
  published on `/muaori/plan` for the sequencer, as the planner itself does for a point (the
  label goes out on the server's `/muaori/target_state` channel, for the viewers);
- a `/muaori/plan_path` call goes to the planner and its answer back to the viewer;
- a stop publishes a pump `halt`: the pump node stops and latches a safety stop (the
  sequencer, seeing it, stops its path) until a reset, which `/muaori/reset_pump` sends.

Under rclpy the same node runs with `ros2 run muaori_ros live`.
"""
from __future__ import annotations

import math
from functools import partial

from .. import units
from ..control.sequencer import FINISHED_PHASES
from ..errors import ParameterError
from ..io import messages, topics
from ..live.address import DEFAULT_HOST, DEFAULT_PORT, format_address, is_loopback
from ..live import schemas
from ..live.gate import TARGET_STATE_TOPIC, ClientGate, GateSettings, Refused, Request
from ..runtime.port import Runtime, Topic

NODE_NAME = "live"


class LiveNode:
    def __init__(self, rt: Runtime):
        self.rt = rt
        host = rt.parameter("host", DEFAULT_HOST, "address to listen on (loopback unless changed)")
        port = rt.parameter("port", DEFAULT_PORT, "TCP port to listen on (0: any free port)")
        self.sim_clock = rt.parameter("sim_clock", False,
                                      "serve /clock and the server time (a graph on simulated time)")
        period_s = rt.parameter("period_s", 0.05, "how often viewer requests are taken into the graph (s)")
        interval_s = rt.parameter("control_interval_s", 0.5, "at most one viewer target this often (s)")
        self.lazy = rt.parameter("lazy_publishers", False,
                                 "create the control publishers at first use (in-process graphs, "
                                 "where a new publisher is connected at once)")
        if not (math.isfinite(period_s) and period_s > 0 and math.isfinite(interval_s) and interval_s >= 0):
            raise ParameterError("node live: period_s must be > 0 and control_interval_s >= 0")
        if not (isinstance(port, int) and 0 <= port <= 65535):
            raise ParameterError(f"node live: port must be 0..65535, got {port!r}")
        from ..live.server import LiveServer   # foxglove-sdk is imported only here
        self.gate = ClientGate(GateSettings(control_interval_s=interval_s))
        self.server = LiveServer(host, port, self.gate, name=f"muaori {rt.node_name}",
                                 sim_time=bool(self.sim_clock), served=topics.TOPICS)
        self.address = format_address(host, self.server.port)
        self._publishers: dict[str, object] = {}
        if not self.lazy:
            for topic in (topics.TARGET, topics.PLAN, topics.PUMP_COMMAND):
                self._publisher(topic)
        self.forwarded = 0
        self.sequencer_phase = ""
        for topic in topics.TOPICS:
            rt.raw_subscription(topic, partial(self._forward, topic))
        rt.subscription(topics.SEQUENCER_STATUS, self._on_sequencer_status)
        rt.timer(period_s, self._on_tick)
        rt.on_shutdown(self._on_shutdown)
        rt.logger.info(f"live view on ws://{self.address} (Foxglove WebSocket)")
        if not is_loopback(host):
            rt.logger.warning(f"live: listening on {self.address}, beyond this machine: the protocol has "
                              "no authentication, anyone who reaches this port can send targets to the "
                              "actuator" + (" (connect to this machine's own address)"
                                            if host in ("0.0.0.0", "::") else ""))

    # -- graph to viewer -----------------------------------------------------------------------
    def _forward(self, topic: Topic, data: bytes) -> None:
        self.server.log(topic, data, units.seconds_to_ns(self.rt.now_s()))
        self.forwarded += 1

    def _on_sequencer_status(self, message) -> None:
        self.sequencer_phase = messages.read_diagnostic_status(message).values.get("phase", "")

    # -- viewer to graph -----------------------------------------------------------------------
    def _path_running(self, request: Request) -> bool:
        """True (and the viewer told why) while the sequencer runs a path."""
        if self.sequencer_phase in ("", "idle") + FINISHED_PHASES:
            return False
        self.server.report(f"viewer {request.kind} refused: the sequencer is running a path "
                           f"(phase {self.sequencer_phase}); wait for it to end, or stop the pump")
        return True

    def _publisher(self, topic: Topic):
        if topic.name not in self._publishers:
            self._publishers[topic.name] = self.rt.publisher(topic)
        return self._publishers[topic.name]

    def _on_tick(self) -> None:
        for request in self.gate.take():
            try:
                self._serve(request)
            except Exception as exc:  # noqa: BLE001 - no viewer request may end the run
                reason = f"viewer {request.kind} from client {request.client} failed: {exc}"
                self.rt.logger.warning(reason)   # a warning: a viewer's mistake is no run fault
                self.server.report(reason)
                self._answer(request, error=reason)
        self.server.tick_time(units.seconds_to_ns(self.rt.now_s()))

    def _serve(self, request: Request) -> None:
        now = self.rt.now_s()
        if request.kind in ("stop", "reset"):
            mode = "halt" if request.kind == "stop" else "reset"
            self._publisher(topics.PUMP_COMMAND).publish(messages.pump_command(now, mode))
            self.rt.logger.warning(f"viewer {request.kind}: pump {mode} sent")
            self._answer(request, f"pump {mode} sent at t = {now:.2f} s")
        elif request.kind == "target":
            if self._path_running(request):
                return
            self.rt.call_service(topics.PLAN_SERVICE, messages.plan_request(target=request.message),
                                 partial(self._on_target_checked, request),
                                 lambda reason: self.server.report(f"viewer target not checked: {reason}"))
        elif request.kind == "target_state":
            if self._path_running(request):
                return
            self.rt.call_service(topics.PLAN_SERVICE, messages.plan_request(target_state=request.message),
                                 partial(self._on_state_plan, request),
                                 lambda reason: self.server.report(f"target state {request.message!r}: {reason}"))
        elif request.kind == "plan":
            self.rt.call_service(topics.PLAN_SERVICE, request.message,
                                 lambda response: self._answer(request, messages.serialize(response)),
                                 lambda reason: self._answer(request, error=reason))

    def _planned(self, what: str, response) -> bool:
        """The planner's answer to a viewer's request; a refusal goes to the viewers."""
        if not response.success:
            self.server.report(f"{what} rejected by the planner: {response.message}")
        return response.success

    def _on_target_checked(self, request: Request, response) -> None:
        if not self._planned("viewer target", response):
            return
        self._publisher(topics.TARGET).publish(request.message)
        self.rt.logger.info(f"viewer target from client {request.client} sent to the planner")

    def _on_state_plan(self, request: Request, response) -> None:
        if not self._planned(f"target state {request.message!r}", response):
            return
        now = self.rt.now_s()
        self._publisher(topics.PLAN).publish(messages.restamped(response.path, now))
        # viewers see the target states the graph took (the topic is a viewer's, not the graph's)
        self.server.log_bytes(TARGET_STATE_TOPIC, messages.serialize(
            messages.make(schemas.STRING, data=request.message), schemas.STRING), units.seconds_to_ns(now))
        self.rt.logger.info(f"viewer target state {request.message!r}: path sent to the sequencer")

    @staticmethod
    def _answer(request: Request, result=None, error: str | None = None) -> None:
        if request.reply is None or request.reply.done():
            return
        if error is not None:
            request.reply.set_exception(Refused(error))
        else:
            request.reply.set_result(result)

    def _on_shutdown(self) -> None:
        self.gate.close("the run has ended")
        self.server.stop()

    def report(self) -> dict:
        return {"live": {"address": self.address, "forwarded": self.forwarded,
                         "refused": self.gate.refusals}}


def main(args: list[str] | None = None) -> int:
    from ..runtime.ros import run_node
    return run_node(LiveNode, NODE_NAME, args)


if __name__ == "__main__":
    import sys
    sys.exit(main())

"""LocalRuntime: many node shells in one process on a deterministic scheduler.

One `LocalGraph` holds the clock (simulated, or the wall clock for real hardware), an event
queue ordered by (time, sequence number), the topic bus and an optional recorder. Every
callback -- timer, delivery, service, action -- is an event, so a run is a pure function of
its inputs: the same scene gives the same messages in the same order at the same times.

Published messages are serialised to CDR once (which checks them against the typestore),
recorded, and delivered to each subscription as its own copy, after the publishing callback
returns. The copy is the one a CDR round trip gives (`muaori_ros.io.cdr_copy`: the same
fields, types and float32 rounding, built without a second pass over the bytes);
`LocalGraph(delivery="cdr")` deserialises the bytes for every subscriber instead, the
reference the fast path is tested against (tests/test_runtime_local.py compares whole
scene bags). QoS follows ROS's request-vs-offer rule: an incompatible pair is
not connected and a warning is logged; a transient-local subscription receives the last
`depth` messages of transient-local publishers when it joins.

Events due at the current instant (deliveries, service calls, feedback: whatever a callback
schedules for now) wait in a first-in-first-out line beside the time-ordered heap; the next
event is the earlier of the two heads by (time, sequence number), so the order is exactly
the heap's, at a fraction of its cost.
"""
from __future__ import annotations

import heapq
import itertools
import logging
import math
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from functools import partial
from typing import Any, Callable, Mapping

from .. import units
from ..errors import MessageError, ParameterError
from ..io import messages
from ..io.cdr_copy import copier
from .params import checked_value, node_parameters, undeclared_overrides
from .port import ActionSpec, FinishVerbs, ServiceSpec, Topic
from .qos import Qos

log = logging.getLogger(__name__)


class SimClock:
    """Simulated time: jumps to each event's time; starts at start_s."""

    wall = False

    def __init__(self, start_s: float = 0.0):
        self.now_ns = units.seconds_to_ns(start_s)

    def wait_until(self, t_ns: int) -> None:
        self.now_ns = max(self.now_ns, t_ns)


class WallClock:
    """Wall time since the epoch (as ROS without use_sim_time); waits by sleeping.

    `source` gives time_ns(), monotonic_ns() and sleep(s): the `time` module, or in a test a
    stand-in whose sleep advances its own time, so wall-clock scheduling runs deterministically.
    """

    wall = True

    def __init__(self, source: Any = time):
        self._source = source
        self._epoch0 = source.time_ns()
        self._mono0 = source.monotonic_ns()

    @property
    def now_ns(self) -> int:
        return self._epoch0 + self._source.monotonic_ns() - self._mono0

    def wait_until(self, t_ns: int) -> None:
        delay = (t_ns - self.now_ns) / units.NS_PER_S
        if delay > 0:
            self._source.sleep(delay)


@dataclass
class _Subscription:
    node: str
    topic: Topic
    callback: Callable[[Any], None]
    raw: bool = False         # the callback takes the CDR bytes, not a message


DELIVERIES = ("copy", "cdr")


@dataclass
class _Latched:
    qos: Qos
    history: deque = field(default_factory=deque)


class LocalTimer:
    def __init__(self, graph: "LocalGraph", period_s: float, callback: Callable[[], None],
                 node: str = ""):
        if not (math.isfinite(period_s) and period_s > 0):
            raise ParameterError(f"timer period must be a positive number of seconds, got {period_s!r}")
        self._graph, self._callback, self._node = graph, callback, node
        self._period_ns = max(1, units.seconds_to_ns(period_s))
        self._start_ns = graph.now_ns
        self._ticks = 0
        self.cancelled = False
        self._arm()

    def _arm(self) -> None:
        # Ticks at start + k * period exactly: no drift however long the run. Ticks already
        # past (a wall-clock run whose callbacks ran late) are skipped, not fired in a burst,
        # as rcl's timers do.
        self._ticks += 1
        due = self._start_ns + self._ticks * self._period_ns
        now = self._graph.now_ns
        if due < now:      # late: the first tick not yet past
            self._ticks = -(-(now - self._start_ns) // self._period_ns)
            due = self._start_ns + self._ticks * self._period_ns
        self._graph.schedule(due, self._fire, self._node)

    def _fire(self) -> None:
        if self.cancelled:
            return
        self._arm()
        self._callback()

    def cancel(self) -> None:
        self.cancelled = True


class LocalPublisher:
    def __init__(self, graph: "LocalGraph", node: str, topic: Topic):
        self.topic, self._graph, self._node = topic, graph, node

    def publish(self, message: Any) -> None:
        self._graph.publish(self._node, self.topic, message)


class LocalGoalHandle(FinishVerbs):
    """Server side of one goal; feedback and the result reach the client as events."""

    def __init__(self, graph: "LocalGraph", spec: ActionSpec, goal: Any,
                 on_feedback: Callable[[Any], None] | None, on_result: Callable[[str, Any], None]):
        self.goal, self._graph, self._spec = goal, graph, spec
        self._on_feedback, self._on_result = on_feedback, on_result
        self._cancel_requested = False
        self.status = "executing"

    @property
    def cancel_requested(self) -> bool:
        return self._cancel_requested

    @property
    def active(self) -> bool:
        return self.status == "executing"

    def request_cancel(self) -> None:
        # The server sees it through `cancel_requested` (it polls, as with rclpy).
        if self.active:
            self._cancel_requested = True

    def publish_feedback(self, feedback: Any) -> None:
        self._check(feedback, "Feedback")
        if self._on_feedback is not None and self.active:
            copy = self._graph.copy(feedback)
            self._graph.schedule(self._graph.now_ns, lambda: self._on_feedback(copy))

    def _finish(self, status: str, result: Any) -> None:
        self._check(result, "Result")
        if not self.active:
            raise MessageError(f"action {self._spec.name}: goal already finished ({self.status})")
        self.status = status
        copy = self._graph.copy(result)
        self._graph.schedule(self._graph.now_ns, lambda: self._on_result(status, copy))

    def _check(self, message: Any, part: str) -> None:
        expected = f"{self._spec.type}_{part}"
        if messages.type_name(message) != expected:
            raise MessageError(f"action {self._spec.name}: expected {expected}, got "
                               f"{messages.type_name(message)}")


class LocalRuntime:
    """The Runtime port for one node shell inside a LocalGraph."""

    def __init__(self, graph: "LocalGraph", node_name: str, overrides: Mapping[str, Any]):
        self.node_name = node_name
        self.logger = logging.getLogger(f"muaori.node.{node_name}")
        self._graph = graph
        self._overrides = dict(overrides)
        self.declared: dict[str, Any] = {}
        self.shutdown_callbacks: list[Callable[[], None]] = []

    def now_s(self) -> float:
        return self._graph.clock.now_ns / units.NS_PER_S     # units.ns_to_seconds, inlined

    def monotonic_s(self) -> float:
        """The graph clock: in one process on one clock, nothing arrives late."""
        return self._graph.clock.now_ns / units.NS_PER_S

    def parameter(self, name: str, default: Any, description: str) -> Any:
        if name in self.declared:
            raise ParameterError(f"node {self.node_name}: parameter {name!r} declared twice")
        value = default
        if name in self._overrides:
            value = checked_value(self.node_name, name, default, self._overrides[name])
        self.declared[name] = value
        return value

    def unknown_parameters(self, shared: frozenset = frozenset()) -> list[str]:
        """Overrides given for this node that it never declared, beside the `shared` names
        (params.undeclared_overrides)."""
        return undeclared_overrides(self._overrides, self.declared, shared)

    def publisher(self, topic: Topic) -> LocalPublisher:
        self._graph.advertise(self.node_name, topic)
        return LocalPublisher(self._graph, self.node_name, topic)

    def subscription(self, topic: Topic, callback: Callable[[Any], None]) -> None:
        self._graph.subscribe(_Subscription(self.node_name, topic, callback))

    def raw_subscription(self, topic: Topic, callback: Callable[[bytes], None]) -> None:
        self._graph.subscribe(_Subscription(self.node_name, topic, callback, raw=True))

    def timer(self, period_s: float, callback: Callable[[], None]) -> LocalTimer:
        return LocalTimer(self._graph, period_s, callback, self.node_name)

    def service(self, spec: ServiceSpec, callback: Callable[[Any], Any]) -> None:
        self._graph.add_service(spec, callback)

    def call_service(self, spec: ServiceSpec, request: Any, on_response: Callable[[Any], None],
                     on_failure: Callable[[str], None] | None = None) -> None:
        self._graph.call_service(spec, request, on_response, on_failure)

    def action_server(self, spec: ActionSpec, on_goal: Callable[[Any], None],
                      accept: Callable[[Any], str | None] | None = None) -> None:
        self._graph.add_action_server(spec, on_goal, accept)

    def on_shutdown(self, callback: Callable[[], None]) -> None:
        self.shutdown_callbacks.append(callback)


class LocalGraph:
    """The in-process ROS graph: clock, scheduler, topic bus, services, actions, recorder."""

    def __init__(self, *, wall_clock: bool = False, start_s: float = 0.0,
                 parameters: Mapping[str, Mapping[str, Any]] | None = None,
                 recorder: Any = None, clock: SimClock | WallClock | None = None,
                 delivery: str = "copy"):
        if delivery not in DELIVERIES:
            raise ParameterError(f"delivery must be one of {', '.join(DELIVERIES)}, got {delivery!r}")
        self.delivery = delivery
        self.clock = clock or (WallClock() if wall_clock else SimClock(start_s))
        self.parameters = dict(parameters or {})
        self.recorder = recorder
        self.nodes: dict[str, tuple[Any, LocalRuntime]] = {}
        self.counts: Counter[str] = Counter()
        # CPU seconds spent in each node's callbacks (and "graph" for the bus's own work),
        # when a benchmark asks for it with `measure_nodes()`; None costs nothing.
        self.node_seconds: Counter[str] | None = None
        self._queue: list[tuple[int, int, str, Callable[[], None]]] = []
        self._now_line: deque[tuple[int, int, str, Callable[[], None]]] = deque()
        self._seq = itertools.count()
        self._subscriptions: dict[str, list[_Subscription]] = {}
        # (topic name, publisher's QoS, type) -> [(subscription, why it gets nothing or None,
        # its copier or None for the bytes)]: see _route
        self._routes: dict[tuple[str, Qos, str], list[tuple[_Subscription, str | None, Any]]] = {}
        self._offered: dict[str, list[tuple[str, Qos, str]]] = {}  # topic -> (node, qos, type)
        self._latched: dict[tuple[str, str], _Latched] = {}
        self._services: dict[str, tuple[ServiceSpec, Callable[[Any], Any]]] = {}
        self._actions: dict[str, tuple[ActionSpec, Callable[[Any], None]]] = {}
        self._shut_down = False

    # -- nodes ------------------------------------------------------------------------------
    @property
    def now_ns(self) -> int:
        return self.clock.now_ns

    def now_s(self) -> float:
        return units.ns_to_seconds(self.now_ns)

    def add_node(self, shell: Callable[[LocalRuntime], Any], name: str, namespace: str = "") -> Any:
        if name in self.nodes:
            raise ParameterError(f"a node named {name!r} already exists")
        runtime = LocalRuntime(self, name, node_parameters(self.parameters, name, namespace))
        instance = shell(runtime)
        self.nodes[name] = (instance, runtime)
        return instance

    def unknown_parameters(self, shared: frozenset = frozenset()) -> dict[str, list[str]]:
        return {name: unknown for name, (_, rt) in self.nodes.items()
                if (unknown := rt.unknown_parameters(shared))}

    # -- scheduling -------------------------------------------------------------------------
    def schedule(self, t_ns: int, callback: Callable[[], None], node: str = "") -> None:
        """Run callback at t_ns (not before now), on behalf of `node` ("" = the graph)."""
        now = self.clock.now_ns
        if t_ns <= now:
            self._now_line.append((now, next(self._seq), node, callback))
        else:
            heapq.heappush(self._queue, (t_ns, next(self._seq), node, callback))

    def measure_nodes(self) -> None:
        """From now on, add the CPU time of every callback to `node_seconds[node]`."""
        self.node_seconds = Counter()
        self._bus_seconds = 0.0

    def run_until(self, t_end_s: float) -> int:
        """Run every event due at or before t_end_s; the clock ends at t_end_s. Returns events run."""
        end_ns = units.seconds_to_ns(t_end_s)
        done = 0
        queue, line, clock, pop, take = self._queue, self._now_line, self.clock, heapq.heappop, \
            self._now_line.popleft
        waited = None      # the instant already waited for: later events at it need no wait
        while not self._shut_down:
            # The next event by (time, sequence): the line's head (due now) unless the heap
            # holds one due at the same instant that was scheduled before it.
            if line and (not queue or line[0] < queue[0]) and line[0][0] <= end_ns:
                t_ns, _, node, callback = take()
            elif queue and queue[0][0] <= end_ns:
                t_ns, _, node, callback = pop(queue)
            else:
                break
            if t_ns != waited:
                if clock.wall:
                    self._wait(t_ns)
                else:
                    clock.wait_until(t_ns)
                waited = t_ns
            if self.node_seconds is None:
                callback()
            else:
                self._bus_seconds, started = 0.0, time.process_time()
                try:
                    callback()
                finally:
                    self.node_seconds[node or "graph"] += (time.process_time() - started
                                                           - self._bus_seconds)
            done += 1
        if not self._shut_down:
            self._wait(end_ns)
        return done

    def _wait(self, t_ns: int) -> None:
        # Going idle on the wall clock: what the recorder holds goes to disk first, so a
        # process killed while it waits loses nothing (muaori_ros.io.bag).
        if self.clock.wall and t_ns > self.clock.now_ns and self.recorder is not None:
            flush = getattr(self.recorder, "flush", None)
            if flush is not None:
                flush()
        self.clock.wait_until(t_ns)

    def run_for(self, duration_s: float) -> int:
        return self.run_until(self.now_s() + duration_s)

    def shutdown(self) -> None:
        """Run every node's shutdown callbacks (last node first); later events are dropped."""
        if self._shut_down:
            return
        self._shut_down = True
        errors = []
        for name, (_, runtime) in reversed(list(self.nodes.items())):
            for callback in reversed(runtime.shutdown_callbacks):
                try:
                    callback()
                except Exception as exc:  # noqa: BLE001 - every node must get its turn to stop
                    log.error("node %s: shutdown callback failed: %s", name, exc)
                    errors.append(exc)
        self._queue.clear()
        self._now_line.clear()
        if errors:
            raise errors[0]

    # -- topics -----------------------------------------------------------------------------
    def advertise(self, node: str, topic: Topic) -> None:
        offered = self._offered.setdefault(topic.name, [])
        for _, _, other_type in offered:
            if other_type != topic.type:
                raise MessageError(f"topic {topic.name} already carries {other_type}, "
                                   f"node {node} offers {topic.type}")
        offered.append((node, topic.qos, topic.type))
        if self.recorder is not None:
            self.recorder.add_topic(topic)

    def subscribe(self, subscription: _Subscription) -> None:
        topic = subscription.topic
        self._subscriptions.setdefault(topic.name, []).append(subscription)
        self._routes = {}   # worked out again at the next publish on each topic
        if topic.qos.durability != "transient_local":
            return
        for (name, node), latched in self._latched.items():
            if name == topic.name and topic.qos.accepts(latched.qos) is None:
                for data in latched.history:
                    self._deliver(subscription, data)

    def publish(self, node: str, topic: Topic, message: Any) -> None:
        if self.node_seconds is None:
            self._publish(node, topic, message)
            return
        started = time.process_time()
        try:
            self._publish(node, topic, message)
        finally:
            spent = time.process_time() - started
            self._bus_seconds += spent
            self.node_seconds["bus (CDR, bag)"] += spent

    def _route(self, topic: Topic) -> list[tuple[_Subscription, str | None, Callable[[Any], Any] | None]]:
        """The subscriptions of a publisher's topic, each with why it gets nothing (or None)
        and how it gets its own message (a copier, or None for the CDR bytes), worked out
        once per topic, QoS and type until a subscription comes or goes."""
        key = (topic.name, topic.qos, topic.type)
        route = self._routes.get(key)
        if route is None:
            route = self._routes[key] = [
                (subscription, subscription.topic.qos.accepts(topic.qos),
                 None if subscription.raw or self.delivery == "cdr" else copier(topic.type))
                for subscription in self._subscriptions.get(topic.name, [])]
        return route

    def _publish(self, node: str, topic: Topic, message: Any) -> None:
        typename = topic.type
        if getattr(message, "__msgtype__", None) != typename:
            raise MessageError(f"node {node}: topic {topic.name} carries {typename}, "
                               f"got {messages.type_name(message)}")
        data = messages.serialize(message, typename)
        now = self.clock.now_ns
        self.counts[topic.name] += 1
        if self.recorder is not None:
            self.recorder.write(topic, now, data)
        if topic.qos.durability == "transient_local":
            latched = self._latched.setdefault((topic.name, node), _Latched(topic.qos))
            latched.history.append(data)
            while len(latched.history) > topic.qos.publisher_depth:
                latched.history.popleft()
        line, seq = self._now_line, self._seq
        for subscription, why, copy in self._route(topic):
            if why is not None:
                log.warning("topic %s: node %s gets nothing from node %s: %s", topic.name,
                            subscription.node, node, why)
                continue
            if subscription.topic.type != typename:
                raise MessageError(f"topic {topic.name}: node {subscription.node} subscribes with "
                                   f"{subscription.topic.type}, {node} publishes {typename}")
            if copy is None:
                self._deliver(subscription, data)
            else:   # the subscriber's own copy, due now
                line.append((now, next(seq), subscription.node, partial(subscription.callback, copy(message))))

    def _deliver(self, subscription: _Subscription, data: bytes) -> None:
        if subscription.raw:
            self.schedule(self.now_ns, lambda: subscription.callback(data))
            return
        typename = subscription.topic.type
        self.schedule(self.now_ns,
                      lambda: subscription.callback(messages.deserialize(data, typename)),
                      subscription.node)

    def copy(self, message: Any) -> Any:
        """A deserialised copy: what crosses a process boundary in ROS crosses CDR here too
        (serialised, which checks it; with the "copy" delivery built without the bytes)."""
        typename = messages.type_name(message)
        data = messages.serialize(message, typename)
        if self.delivery == "cdr":
            return messages.deserialize(data, typename)
        return copier(typename)(message)

    # -- services and actions ---------------------------------------------------------------
    def add_service(self, spec: ServiceSpec, callback: Callable[[Any], Any]) -> None:
        if spec.name in self._services:
            raise MessageError(f"service {spec.name} already has a server")
        self._services[spec.name] = (spec, callback)

    def call_service(self, spec: ServiceSpec, request: Any, on_response: Callable[[Any], None],
                     on_failure: Callable[[str], None] | None = None) -> None:
        """Asynchronous call: the server runs as an event, the response as the next one.

        No server: on_failure(reason) as that event, or MessageError without on_failure."""
        if messages.type_name(request) != f"{spec.type}_Request":
            raise MessageError(f"service {spec.name} takes {spec.type}_Request")
        request = self.copy(request)

        def serve():
            if spec.name not in self._services:
                if on_failure is None:
                    raise MessageError(f"service {spec.name} has no server")
                on_failure(f"service {spec.name} has no server")
                return
            _, callback = self._services[spec.name]
            response = callback(request)
            if messages.type_name(response) != f"{spec.type}_Response":
                raise MessageError(f"service {spec.name} must answer {spec.type}_Response")
            copy = self.copy(response)
            self.schedule(self.now_ns, lambda: on_response(copy))
        self.schedule(self.now_ns, serve)

    def add_action_server(self, spec: ActionSpec, on_goal: Callable[[Any], None],
                          accept: Callable[[Any], str | None] | None = None) -> None:
        if spec.name in self._actions:
            raise MessageError(f"action {spec.name} already has a server")
        self._actions[spec.name] = (spec, on_goal, accept)

    def send_goal(self, spec: ActionSpec, goal: Any, on_result: Callable[[str, Any], None],
                  on_feedback: Callable[[Any], None] | None = None) -> LocalGoalHandle:
        """Client side (tests, `muaori run`): the goal reaches the server as an event."""
        if messages.type_name(goal) != f"{spec.type}_Goal":
            raise MessageError(f"action {spec.name} takes {spec.type}_Goal")
        if spec.name not in self._actions:
            raise MessageError(f"action {spec.name} has no server")
        _, on_goal, accept = self._actions[spec.name]
        handle = LocalGoalHandle(self, spec, self.copy(goal), on_feedback, on_result)

        def arrive():
            # rejected before it is taken, as an action server's goal callback rejects one
            if accept is not None and accept(handle.goal) is not None:
                handle.status = "rejected"
                on_result("rejected", messages.make(f"{spec.type}_Result"))
                return
            on_goal(handle)
        self.schedule(self.now_ns, arrive)
        return handle

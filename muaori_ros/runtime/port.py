"""The Runtime port: the few verbs a node shell may use, whatever runs it.

A node shell is a class built as `Shell(runtime)`. It declares its parameters, publishers,
subscriptions, timers and services in `__init__` and reacts in callbacks; it never sleeps,
spins or reads a clock other than `runtime.now_s()`. Loggers take one finished string (rclpy's
loggers accept no %-arguments). Messages are the typestore dataclasses of
`muaori_ros.io.messages`; treat received ones as read-only.

`raw_subscription` is for shells that pass messages on without reading them (the `live`
node): the callback gets the CDR bytes exactly as published (encapsulation header included),
what a bag records, with no deserialisation on the way.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Protocol

from .qos import Qos


@dataclass(frozen=True)
class Topic:
    name: str
    type: str
    qos: Qos


@dataclass(frozen=True)
class ServiceSpec:
    name: str
    type: str          # e.g. "muaori_msgs/srv/PlanPath" (parts X_Request / X_Response)


@dataclass(frozen=True)
class ActionSpec:
    name: str
    type: str          # e.g. "muaori_msgs/action/ReachTarget" (parts X_Goal / X_Result / X_Feedback)


class Publisher(Protocol):
    topic: Topic

    def publish(self, message: Any) -> None: ...


class Timer(Protocol):
    """Cancelled for good: a node that needs a timer again (a path to run) makes a new one, so
    an idle node has no timer waking it."""

    def cancel(self) -> None: ...


class Logger(Protocol):
    def debug(self, message: str) -> Any: ...
    def info(self, message: str) -> Any: ...
    def warning(self, message: str) -> Any: ...
    def error(self, message: str) -> Any: ...


class GoalHandle(Protocol):
    """An accepted action goal. The shell finishes it exactly once (succeed, abort, canceled)."""

    goal: Any

    @property
    def cancel_requested(self) -> bool: ...
    @property
    def active(self) -> bool: ...

    def publish_feedback(self, feedback: Any) -> None: ...
    def succeed(self, result: Any) -> None: ...
    def abort(self, result: Any) -> None: ...
    def canceled(self, result: Any) -> None: ...


class FinishVerbs:
    """succeed/abort/canceled for a goal handle class that implements `_finish(status, result)`."""

    def _finish(self, status: str, result: Any) -> None:
        raise NotImplementedError

    def succeed(self, result: Any) -> None:
        self._finish("succeeded", result)

    def abort(self, result: Any) -> None:
        self._finish("aborted", result)

    def canceled(self, result: Any) -> None:
        self._finish("canceled", result)


class Runtime(Protocol):
    node_name: str
    logger: Logger

    def now_s(self) -> float: ...
    def monotonic_s(self) -> float:
        """Time as it passes for this process: the wall (monotonic) under ROS, also when the
        node clock follows a faster simulated /clock; the graph's own clock in the local runtime
        (where nothing can be late). For judging how long a node has really gone without news."""
    def parameter(self, name: str, default: Any, description: str) -> Any: ...
    def publisher(self, topic: Topic) -> Publisher: ...
    def subscription(self, topic: Topic, callback: Callable[[Any], None]) -> None: ...
    def raw_subscription(self, topic: Topic, callback: Callable[[bytes], None]) -> None: ...
    def timer(self, period_s: float, callback: Callable[[], None]) -> Timer: ...
    def service(self, spec: ServiceSpec, callback: Callable[[Any], Any]) -> None: ...
    def call_service(self, spec: ServiceSpec, request: Any, on_response: Callable[[Any], None],
                     on_failure: Callable[[str], None] | None = None) -> None:
        """Asynchronous call. No server (or a lost call) goes to on_failure(reason); without
        on_failure a missing server raises MessageError."""
    def action_server(self, spec: ActionSpec, on_goal: Callable[[GoalHandle], None],
                      accept: Callable[[Any], str | None] | None = None) -> None:
        """`accept(goal)` (optional) answers before a goal is taken: None accepts it, a reason
        rejects it (the client sees the goal rejected, as an action server rejects one)."""
    def on_shutdown(self, callback: Callable[[], None]) -> None: ...

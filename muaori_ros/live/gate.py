"""What a viewer may send into the graph, checked where it arrives, queued for the graph.

The server's threads call the gate; the graph's own thread takes the queued requests in a
timer callback of the `live` node, so nothing a client does ever runs inside the control
loop's callbacks or holds them up. A client may:

- publish `/muaori/target` (geometry_msgs/msg/PointStamped) and `/muaori/target_state`
  (std_msgs/msg/String, a state label such as `01` or `s^{01}`), CDR-encoded;
- call `/muaori/plan_path` (muaori_msgs/srv/PlanPath), `/muaori/stop_pump` and
  `/muaori/reset_pump` (std_srvs/srv/Trigger).

Everything else is refused with a reason: another topic, encoding or schema, a payload that
is too large or does not decode as its type, data on a channel that was never accepted, a
target sooner than `control_interval_s` after the last one, a second plan call while one is
open. The gate decodes the wire format only; what a target means (its frame, finiteness,
reach) is the planner's to judge, as for a target from ROS. A stop is never refused and
never waits behind other requests: the graph takes stops first.
"""
from __future__ import annotations

import logging
import threading
import time
from collections import deque
from concurrent.futures import Future, TimeoutError as FutureTimeout
from dataclasses import dataclass, field
from typing import Any, Callable

from ..errors import MessageError, MuaoriError
from ..io import messages, topics
from . import schemas

log = logging.getLogger("muaori.live")

TARGET_STATE_TOPIC = "/muaori/target_state"
STOP_SERVICE = "/muaori/stop_pump"
RESET_SERVICE = "/muaori/reset_pump"
# topic -> type a client may publish there
CLIENT_TOPICS = {topics.TARGET.name: topics.TARGET.type, TARGET_STATE_TOPIC: schemas.STRING}
CLIENT_ENCODING = "cdr"
MAX_PAYLOAD_BYTES = 4096          # a PointStamped is about 60 bytes, a PlanPath request 100
MAX_STATE_LABEL = 32
MAX_PENDING = 64                  # queued requests; beyond this the graph is not taking them


class Refused(MuaoriError):
    """A client request the gate (or the graph) will not carry out; the message says why."""


@dataclass
class Request:
    """One thing a client asked for. kind: target, target_state, plan, stop or reset."""

    kind: str
    message: Any = None
    client: int = 0
    reply: Future | None = None


@dataclass
class _ClientChannel:
    topic: str
    typename: str | None      # None: refused at advertise time
    refusal: str = ""


@dataclass
class GateSettings:
    control_interval_s: float = 0.5      # at most one target (of either kind) this often
    plan_timeout_s: float = 10.0         # a plan call the graph has not answered by then fails
    stop_confirm_s: float = 2.0          # a stop the graph has not confirmed by then is reported so


class ClientGate:
    def __init__(self, settings: GateSettings = GateSettings(),
                 clock: Callable[[], float] = time.monotonic):
        self.settings = settings
        self._clock = clock
        self._lock = threading.Lock()
        self._channels: dict[tuple[int, int], _ClientChannel] = {}
        self._queue: deque[Request] = deque()
        self._stops: deque[Request] = deque()
        self._last_control: float | None = None
        self._plan_open = False
        self._closed: str | None = None
        self.refusals = 0

    # -- client channels (server threads) ------------------------------------------------------
    def advertise(self, client: int, channel: int, topic: str, encoding: str, schema_name: str) -> str | None:
        """Record a client channel; returns why data on it will be refused, or None."""
        expected = CLIENT_TOPICS.get(topic)
        if expected is None:
            why = (f"clients may publish only {', '.join(sorted(CLIENT_TOPICS))}; "
                   f"channel {channel} on {topic!r} refused")
        elif encoding != CLIENT_ENCODING:
            why = f"{topic} takes {CLIENT_ENCODING}-encoded messages, not {encoding!r}"
        elif schema_name != expected:
            why = f"{topic} carries {expected}, not {schema_name!r}"
        else:
            why = None
        with self._lock:
            self._channels[(client, channel)] = _ClientChannel(topic, None if why else expected, why or "")
        if why:
            self._refused(why)
        return why

    def unadvertise(self, client: int, channel: int) -> None:
        with self._lock:
            self._channels.pop((client, channel), None)

    def message(self, client: int, channel: int, data: bytes) -> str | None:
        """A client's message on one of its channels; returns why it was refused, or None."""
        try:
            self._accept_message(client, channel, data)
        except Refused as exc:
            return self._refused(str(exc))
        return None

    def _accept_message(self, client: int, channel: int, data: bytes) -> None:
        with self._lock:
            known = self._channels.get((client, channel))
        if known is None:
            raise Refused(f"client {client}: no accepted channel {channel}")
        if known.typename is None:
            raise Refused(f"client {client}: channel {channel} was refused: {known.refusal}")
        checked_size(data, known.topic)
        try:
            message = messages.deserialize(data, known.typename)
        except MessageError as exc:
            raise Refused(f"{known.topic}: {exc}") from None
        if known.typename == schemas.STRING:
            label = message.data.strip()
            if not label or len(label) > MAX_STATE_LABEL:
                raise Refused(f"{known.topic}: a state label of 1..{MAX_STATE_LABEL} characters, "
                              f"got {message.data[:MAX_STATE_LABEL]!r}")
            request = Request("target_state", label, client)
        else:
            request = Request("target", message, client)
        with self._lock:
            now = self._clock()
            if self._last_control is not None and now - self._last_control < self.settings.control_interval_s:
                raise Refused(f"{known.topic}: one target per {self.settings.control_interval_s:g} s; "
                              "this one came too soon")
            self._put(request)
            self._last_control = now

    # -- services (server threads; these block the calling thread, never the graph) ------------
    def call_plan(self, payload: bytes, encoding: str = CLIENT_ENCODING) -> bytes:
        """A PlanPath call: the response's CDR bytes, or Refused with the reason."""
        if encoding != CLIENT_ENCODING:
            raise self._refused_error(f"{topics.PLAN_SERVICE.name} takes cdr, not {encoding!r}")
        try:
            checked_size(payload, topics.PLAN_SERVICE.name)
            request = messages.deserialize(payload, f"{topics.PLAN_SERVICE.type}_Request")
        except (Refused, MessageError) as exc:
            raise self._refused_error(str(exc)) from None
        with self._lock:
            if self._plan_open:
                raise self._refused_error(f"{topics.PLAN_SERVICE.name}: a plan call is already open")
            reply: Future = Future()
            try:
                self._put(Request("plan", request, reply=reply))
            except Refused as exc:
                raise self._refused_error(str(exc)) from None
            self._plan_open = True
        try:
            return reply.result(timeout=self.settings.plan_timeout_s)
        except FutureTimeout:
            raise self._refused_error(f"{topics.PLAN_SERVICE.name}: no answer within "
                                      f"{self.settings.plan_timeout_s:g} s") from None
        finally:
            with self._lock:
                self._plan_open = False

    def stop_pump(self, reset: bool = False) -> tuple[bool, str]:
        """Queue a pump halt (or a reset of it) ahead of everything; (confirmed, message)."""
        reply: Future = Future()
        with self._lock:
            closed = self._closed
            if not closed:
                self._stops.append(Request("reset" if reset else "stop", reply=reply))
        if closed:
            return False, f"not sent: {closed}"
        try:
            return True, reply.result(timeout=self.settings.stop_confirm_s)
        except FutureTimeout:
            return False, (f"queued, but the graph did not confirm it within "
                           f"{self.settings.stop_confirm_s:g} s")
        except Refused as exc:
            return False, str(exc)

    # -- the graph's side ------------------------------------------------------------------------
    def take(self) -> list[Request]:
        """Everything queued, stops and resets first (called on the graph's thread)."""
        with self._lock:
            taken = list(self._stops) + list(self._queue)
            self._stops.clear()
            self._queue.clear()
        return taken

    def close(self, reason: str) -> None:
        """No more requests: every open reply is refused with the reason."""
        with self._lock:
            self._closed = reason
            pending = list(self._stops) + list(self._queue)
            self._stops.clear()
            self._queue.clear()
        for request in pending:
            if request.reply is not None and not request.reply.done():
                request.reply.set_exception(Refused(f"not done: {reason}"))

    # -- helpers -------------------------------------------------------------------------------
    def _put(self, request: Request) -> None:
        """Queue (the lock held). A full queue means the graph is not taking requests."""
        if self._closed:
            raise Refused(f"not accepted: {self._closed}")
        if len(self._queue) >= MAX_PENDING:
            raise Refused(f"{len(self._queue)} requests are waiting for the graph; try again later")
        self._queue.append(request)

    def _refused(self, why: str) -> str:
        self.refusals += 1
        return why

    def _refused_error(self, why: str) -> Refused:
        return Refused(self._refused(why))


def checked_size(data: bytes, what: str) -> None:
    if len(data) > MAX_PAYLOAD_BYTES:
        raise Refused(f"{what}: a {len(data)}-byte payload is over the {MAX_PAYLOAD_BYTES}-byte limit")

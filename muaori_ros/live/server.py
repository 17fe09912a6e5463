"""The Foxglove WebSocket server of live mode, on foxglove-sdk (an optional dependency).

The SDK's server listens on a loopback port of its own behind the front door
(`front_door`), which listens where the user asked and takes both names of the protocol,
`foxglove.websocket.v1` and `foxglove.sdk.v1`. Each stack topic is a channel with encoding
`cdr` and a `ros2msg` schema, all of them made before the server starts listening: a channel
added while a client is connected can reach the client's subscription before the server knows
it (the SDK then answers "Unknown channel ID"), so none is. `/muaori/target_state`, which only
viewers publish, has a channel too: a viewer learns a topic's message definition from the
channels it is offered (Foxglove and Lichtblick build a published message from it), and the
channel carries each target state the graph took from a viewer. `log` hands the server the
published bytes unchanged; a latched topic's last message is sent again when a client
subscribes, as ROS gives a late subscriber of a transient_local topic (an idle actuator's
markers are not drawn again until it moves). The server's own threads run the listener and the service
handlers; they only talk to the ClientGate, never to the graph. Refusals go back to the
clients as status messages, at most one per reason per `STATUS_INTERVAL_S` so that a hostile
client cannot flood the others, sent by a thread of our own: nothing calls back into the SDK
from inside one of its callbacks (a call there would hold the GIL while the SDK may be waiting
for it elsewhere, stalling every thread of the process, the control loop's too).
"""
from __future__ import annotations

import logging
import queue
import threading
import time
from typing import Any

from ..errors import ParameterError
from ..io import topics
from ..runtime.port import Topic
from . import schemas
from .address import format_address
from .front_door import BACKEND_HOST, FrontDoor
from .gate import (CLIENT_ENCODING, RESET_SERVICE, STOP_SERVICE, TARGET_STATE_TOPIC, ClientGate, Refused)

log = logging.getLogger("muaori.live")

STATUS_INTERVAL_S = 1.0
TIME_INTERVAL_S = 0.05  # wall seconds between the server's time messages
STATUS_QUEUE = 100      # status messages waiting to be sent; more are dropped (and logged)
SDK_HINT = "live mode needs foxglove-sdk: python3 -m pip install -e '.[live]' in the checkout (or foxglove-sdk)"


def import_sdk() -> Any:
    try:
        import foxglove
        from foxglove import websocket
    except ImportError as exc:
        raise ParameterError(f"{SDK_HINT} ({exc})") from None
    return foxglove, websocket


class _Listener:
    """foxglove's ServerListener protocol: client channels and their data, to the gate."""

    def __init__(self, gate: ClientGate, report, on_subscribe):
        self._gate, self._report, self._on_subscribe = gate, report, on_subscribe

    def on_client_advertise(self, client, channel) -> None:
        why = self._gate.advertise(client.id, channel.id, channel.topic, channel.encoding,
                                   channel.schema_name)
        if why:
            self._report(why)

    def on_client_unadvertise(self, client, client_channel_id) -> None:
        self._gate.unadvertise(client.id, client_channel_id)

    def on_message_data(self, client, client_channel_id, data) -> None:
        why = self._gate.message(client.id, client_channel_id, data)
        if why:
            self._report(why)

    def on_subscribe(self, client, channel) -> None:
        self._on_subscribe(channel.topic)

    # The protocol's other callbacks (parameters, graph) need nothing from us.
    def on_unsubscribe(self, client, channel) -> None: ...


class LiveServer:
    """One server: channels for the graph's topics, the client gate's services."""

    def __init__(self, host: str, port: int, gate: ClientGate, *, name: str, sim_time: bool,
                 served: tuple[Topic, ...]):
        foxglove, websocket = import_sdk()
        self._foxglove = foxglove
        self._gate = gate
        self._context = foxglove.Context()
        self._channels: dict[str, Any] = {}
        # A latched topic's last message, sent again when a client subscribes (ROS gives a
        # late subscriber of a transient_local topic the last message; the protocol does not).
        self._latched = {topic.name for topic in served if topic.qos.durability == "transient_local"}
        self._last: dict[str, tuple[bytes, int]] = {}
        for topic in served:
            self._channel(topic.name, topic.type)
        if TARGET_STATE_TOPIC not in self._channels:
            self._channel(TARGET_STATE_TOPIC, schemas.STRING)
        self.clock_channel = None
        if sim_time:   # the graph's /clock channel when it is served, else one of our own
            self.clock_channel = self._channels.get("/clock") or self._channel("/clock", schemas.CLOCK)
        self._last_status: dict[str, float] = {}
        self._status_lock = threading.Lock()
        self._statuses: queue.Queue = queue.Queue(STATUS_QUEUE)
        self._last_time = -float("inf")
        capabilities = [websocket.Capability.ClientPublish, websocket.Capability.Services]
        if sim_time:   # the viewer's clock follows the graph's (simulated) time
            capabilities.append(websocket.Capability.Time)
        try:
            self._server = foxglove.start_server(
                name=name, host=BACKEND_HOST, port=0, context=self._context,
                server_listener=_Listener(gate, self.report, self._replay_latched), capabilities=capabilities,
                supported_encodings=[CLIENT_ENCODING], services=self._services())
        except (RuntimeError, OSError, ValueError, TypeError, OverflowError) as exc:
            raise ParameterError(f"live: cannot start the server on {BACKEND_HOST}: {exc}") from None
        try:
            self._door = FrontDoor(host, port, self._server.port)
        except (OSError, OverflowError, UnicodeError) as exc:
            self._server.stop()
            raise ParameterError(f"live: cannot listen on {format_address(host, port)}: {exc}") from None
        self.host, self.port = host, self._door.port
        self.backend_port = self._server.port
        self._status_levels = {"info": foxglove.StatusLevel.Info, "warning": foxglove.StatusLevel.Warning,
                               "error": foxglove.StatusLevel.Error}
        self._reporter = threading.Thread(target=self._send_statuses, name="live-status", daemon=True)
        self._reporter.start()

    # -- channels ------------------------------------------------------------------------------
    def _schema(self, typename: str, text: str) -> Any:
        return self._foxglove.Schema(name=typename, encoding="ros2msg", data=text.encode())

    def _channel(self, name: str, typename: str) -> Any:
        channel = self._foxglove.Channel(name, schema=self._schema(typename, schemas.definition(typename)),
                                         message_encoding=CLIENT_ENCODING, context=self._context)
        self._channels[name] = channel
        return channel

    def log(self, topic: Topic, data: bytes, t_ns: int) -> None:
        """One published message of a served topic, as bytes, at graph time t_ns."""
        self.log_bytes(topic.name, data, t_ns)

    def log_bytes(self, name: str, data: bytes, t_ns: int) -> None:
        channel = self._channels[name]
        if name in self._latched:
            self._last[name] = (data, t_ns)
        if channel.has_sinks():   # a subscribed client; a bare log costs the loop ~20x more
            channel.log(data, log_time=t_ns)

    def _replay_latched(self, name: str) -> None:
        """A client subscribed to `name`: its last message (if latched) again, from our thread.
        The channel's other subscribers get it once more too: the same drawing, state or plan."""
        if name in self._latched:
            self._enqueue(lambda: self._resend(name))

    def _resend(self, name: str) -> None:
        last = self._last.get(name)
        if last is not None:
            self._channels[name].log(last[0], log_time=last[1])

    def tick_time(self, t_ns: int) -> None:
        """The graph's time, for a viewer on simulated time (/clock and the protocol's time),
        at most every TIME_INTERVAL_S of wall time however fast the simulation runs (a time
        message is a control message: a flood of them would get a slow viewer disconnected)."""
        now = time.monotonic()
        if now - self._last_time < TIME_INTERVAL_S:
            return
        self._last_time = now
        if self.clock_channel is not None:
            if self.clock_channel.has_sinks():
                self.clock_channel.log(schemas.clock(t_ns), log_time=t_ns)
            self._server.broadcast_time(t_ns)

    # -- services ------------------------------------------------------------------------------
    def _services(self) -> list[Any]:
        foxglove = self._foxglove
        plan = topics.PLAN_SERVICE

        def message_schema(name: str, text: str) -> Any:
            return foxglove.MessageSchema(encoding=CLIENT_ENCODING, schema=self._schema(name, text))

        def trigger(name: str, reset: bool) -> Any:
            return foxglove.Service(name=name, schema=foxglove.ServiceSchema(
                name=schemas.TRIGGER,
                request=message_schema(f"{schemas.TRIGGER}_Request", schemas.trigger_definition("Request")),
                response=message_schema(f"{schemas.TRIGGER}_Response", schemas.trigger_definition("Response"))),
                handler=lambda request: self._on_trigger(reset))

        return [foxglove.Service(name=plan.name, schema=foxglove.ServiceSchema(
                    name=plan.type,
                    request=message_schema(f"{plan.type}_Request", schemas.definition(f"{plan.type}_Request")),
                    response=message_schema(f"{plan.type}_Response", schemas.definition(f"{plan.type}_Response"))),
                    handler=self._on_plan),
                trigger(STOP_SERVICE, reset=False), trigger(RESET_SERVICE, reset=True)]

    def _on_plan(self, request) -> bytes:
        try:
            return self._gate.call_plan(request.payload, request.encoding)
        except Refused as exc:
            self.report(str(exc))
            raise RuntimeError(str(exc)) from None   # the SDK answers serviceCallFailure

    def _on_trigger(self, reset: bool) -> bytes:
        # The request's content is not read: a stop works whatever a client sends with it.
        done, message = self._gate.stop_pump(reset=reset)
        (log.warning if done else log.error)(f"live: {'reset' if reset else 'stop'} requested: {message}")
        return schemas.trigger_response(done, message)

    # -- status --------------------------------------------------------------------------------
    def report(self, message: str, level: str = "warning") -> None:
        """A status message to the clients (and the log), rate-limited per message."""
        now = time.monotonic()
        with self._status_lock:
            last = self._last_status.get(message)
            if last is not None and now - last < STATUS_INTERVAL_S:
                return
            self._last_status[message] = now
            if len(self._last_status) > 1000:   # reasons carry client numbers: keep it bounded
                self._last_status = {message: now}
        log.warning(f"live: {message}")
        self._enqueue(lambda: self._server.publish_status(message, self._status_levels[level]))

    def _enqueue(self, send) -> None:
        try:
            self._statuses.put_nowait(send)
        except queue.Full:
            log.warning("live: too many messages waiting for the viewers; this one is dropped")

    def _send_statuses(self) -> None:
        """Our own thread's calls into the SDK: status messages and latched messages again."""
        while True:
            send = self._statuses.get()
            if send is None:
                return
            send()

    def stop(self) -> None:
        while True:
            try:
                self._statuses.put_nowait(None)
                break
            except queue.Full:   # the last reports are not worth waiting for at shutdown
                self._statuses.get_nowait()
        self._reporter.join(timeout=5)
        self._door.close()
        self._server.stop()

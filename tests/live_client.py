"""A real client of the Foxglove WebSocket protocol for the live tests, on `websockets`.

It speaks the protocol's messages itself (JSON control messages, binary data frames), as a
viewer does, so the tests check the server from the outside, under the spec's subprotocol
name `foxglove.websocket.v1` unless told another (the server takes `foxglove.sdk.v1` too).
"""
from __future__ import annotations

import json
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.websocket.v1"
OP_MESSAGE_DATA, OP_TIME, OP_SERVICE_RESPONSE = 1, 2, 3
OP_CLIENT_MESSAGE, OP_SERVICE_REQUEST = 1, 2


@dataclass
class Received:
    topic: str
    t_ns: int
    payload: bytes


@dataclass
class ProtocolClient:
    url: str
    channels: dict[str, dict] = field(default_factory=dict)      # topic -> advertised channel
    services: dict[str, dict] = field(default_factory=dict)      # name -> advertised service
    messages: list[Received] = field(default_factory=list)
    statuses: list[dict] = field(default_factory=list)
    times: list[int] = field(default_factory=list)
    server_info: dict | None = None
    subprotocols: tuple[str, ...] = (SUBPROTOCOL,)

    def __post_init__(self):
        self.ws = connect(self.url, subprotocols=list(self.subprotocols), max_size=None,
                          open_timeout=10).__enter__()
        self._subscriptions: dict[int, str] = {}
        self._wanted: set[str] = set()
        self._responses: dict[int, tuple[str, Any]] = {}
        self._next_id = 1
        self._lock = threading.Condition()
        self._closed = False
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    # -- reading ---------------------------------------------------------------------------------
    def _read(self) -> None:
        try:
            for frame in self.ws:
                with self._lock:
                    if isinstance(frame, str):
                        self._on_json(json.loads(frame))
                    else:
                        self._on_binary(frame)
                    self._lock.notify_all()
        except Exception:  # noqa: BLE001 - the connection ended (closed by either side)
            pass
        with self._lock:
            self._closed = True
            self._lock.notify_all()

    def _on_json(self, message: dict) -> None:
        op = message.get("op")
        if op == "serverInfo":
            self.server_info = message
        elif op == "advertise":
            for channel in message["channels"]:
                self.channels[channel["topic"]] = channel
                if channel["topic"] in self._wanted:
                    self._subscribe_now(channel)
        elif op == "advertiseServices":
            for service in message["services"]:
                self.services[service["name"]] = service
        elif op == "status":
            self.statuses.append(message)
        elif op == "serviceCallFailure":
            self._responses[message["callId"]] = ("failure", message["message"])

    def _on_binary(self, frame: bytes) -> None:
        op = frame[0]
        if op == OP_MESSAGE_DATA:
            subscription, t_ns = struct.unpack_from("<IQ", frame, 1)
            self.messages.append(Received(self._subscriptions.get(subscription, "?"), t_ns, bytes(frame[13:])))
        elif op == OP_TIME:
            self.times.append(struct.unpack_from("<Q", frame, 1)[0])
        elif op == OP_SERVICE_RESPONSE:
            _, call_id, length = struct.unpack_from("<III", frame, 1)
            self._responses[call_id] = ("response", bytes(frame[13 + length:]))

    def wait(self, condition, timeout: float = 60.0) -> bool:
        """Wait (on the reader's notifications) until condition() holds; False on time-out."""
        deadline = time.monotonic() + timeout
        with self._lock:
            while not condition():
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self._closed:
                    return bool(condition())
                self._lock.wait(remaining)
            return True

    @property
    def closed(self) -> bool:
        return self._closed

    # -- requests ----------------------------------------------------------------------------------
    def send_json(self, message: dict) -> None:
        self.ws.send(json.dumps(message))

    def send_raw(self, data: bytes | str) -> None:
        self.ws.send(data)

    def subscribe(self, *topics: str) -> None:
        """Subscribe to each topic now, or as soon as it is advertised."""
        with self._lock:
            self._wanted.update(topics)
            for topic in topics:
                if topic in self.channels:
                    self._subscribe_now(self.channels[topic])

    def _subscribe_now(self, channel: dict) -> None:
        if channel["topic"] in self._subscriptions.values():
            return
        subscription = self._next_id
        self._next_id += 1
        self._subscriptions[subscription] = channel["topic"]
        self.send_json({"op": "subscribe", "subscriptions": [{"id": subscription, "channelId": channel["id"]}]})

    def received(self, topic: str) -> list[Received]:
        with self._lock:
            return [m for m in self.messages if m.topic == topic]

    def advertise(self, channel_id: int, topic: str, schema_name: str, encoding: str = "cdr") -> None:
        self.send_json({"op": "advertise", "channels": [
            {"id": channel_id, "topic": topic, "encoding": encoding, "schemaName": schema_name}]})

    def publish(self, channel_id: int, payload: bytes) -> None:
        self.ws.send(bytes([OP_CLIENT_MESSAGE]) + struct.pack("<I", channel_id) + payload)

    def call_service(self, name: str, payload: bytes, timeout: float = 60.0) -> tuple[str, Any]:
        """("response", bytes) or ("failure", message)."""
        assert self.wait(lambda: name in self.services, timeout), f"service {name} never advertised"
        with self._lock:
            call_id = self._next_id
            self._next_id += 1
        service_id = self.services[name]["id"]
        self.ws.send(bytes([OP_SERVICE_REQUEST]) + struct.pack("<III", service_id, call_id, 3) + b"cdr" + payload)
        assert self.wait(lambda: call_id in self._responses, timeout), f"{name}: no answer"
        return self._responses[call_id]

    def close(self) -> None:
        self.ws.close()
        self._reader.join(timeout=10)


def bag_schemas(bag: Path) -> dict[str, tuple[str, str]]:
    """topic -> (type, ros2msg definition) as the bag's mcap file holds them."""
    from rosbags.rosbag2 import Reader
    with Reader(bag) as reader:
        return {c.topic: (c.msgtype, c.msgdef.data) for c in reader.connections}


def raw_handshake(url: str, protocol_lines: list[str]):
    """A WebSocket upgrade request by hand, with the given Sec-WebSocket-Protocol lines:
    (the reply's bytes up to the end of its head and whatever came with it, the socket)."""
    import base64
    import os
    import socket
    host, port = url.removeprefix("ws://").rsplit(":", 1)
    sock = socket.create_connection((host, int(port)), timeout=30)
    key = base64.b64encode(os.urandom(16)).decode()
    request = ["GET / HTTP/1.1", f"Host: {host}:{port}", "Upgrade: websocket", "Connection: Upgrade",
               f"Sec-WebSocket-Key: {key}", "Sec-WebSocket-Version: 13", *protocol_lines, "", ""]
    sock.sendall("\r\n".join(request).encode())
    reply = b""
    while b"\r\n\r\n" not in reply:
        chunk = sock.recv(4096)
        if not chunk:
            break
        reply += chunk
    return reply, sock


def stalled_subscriber(url: str, channel_ids: list[int]):
    """A client that subscribes to the channels and then never reads a byte (a raw socket
    with a small receive buffer): the server must drop what it cannot send, not wait."""
    import base64
    import os
    import socket
    host, port = url.removeprefix("ws://").rsplit(":", 1)
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect((host, int(port)))
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall((f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
                  f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                  f"Sec-WebSocket-Protocol: {SUBPROTOCOL}\r\n\r\n").encode())
    reply = b""
    while b"\r\n\r\n" not in reply:
        reply += sock.recv(1)
    assert reply.startswith(b"HTTP/1.1 101"), reply
    payload = json.dumps({"op": "subscribe", "subscriptions": [
        {"id": i + 1, "channelId": c} for i, c in enumerate(channel_ids)]}).encode()
    mask = os.urandom(4)
    masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
    sock.sendall(bytes([0x81, 0x80 | 126]) + struct.pack(">H", len(payload)) + mask + masked)
    return sock

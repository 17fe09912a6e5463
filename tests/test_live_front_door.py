"""The live server takes both names of the Foxglove WebSocket protocol, at the address it was
given only: a server of live mode (no graph behind it) and clients offering what the viewers
offer (the spec's `foxglove.websocket.v1`: older Lichtblick and Foxglove Studio; the SDK's
`foxglove.sdk.v1`: PlotJuggler; both: the current Foxglove app and Lichtblick)."""
from __future__ import annotations

import socket
import time

import pytest

pytest.importorskip("foxglove", reason="foxglove-sdk is not installed (pip install foxglove-sdk)")
pytest.importorskip("websockets", reason="websockets is not installed")

from muaori_ros.io import topics  # noqa: E402
from muaori_ros.live import front_door  # noqa: E402
from muaori_ros.live.front_door import (MAX_HEAD_BYTES, offered_subprotocols,  # noqa: E402
                                        with_subprotocol)
from muaori_ros.live.gate import ClientGate  # noqa: E402
from muaori_ros.live.server import LiveServer  # noqa: E402
from tests.live_client import ProtocolClient, raw_handshake, stalled_subscriber  # noqa: E402
from tests.ros_support import wait_for  # noqa: E402


@pytest.fixture
def server():
    live = LiveServer("127.0.0.1", 0, ClientGate(), name="muaori test", sim_time=False,
                      served=topics.TOPICS)
    try:
        yield live
    finally:
        live.stop()


def handshake(port: int, protocol_lines: list[str]):
    return raw_handshake(f"ws://127.0.0.1:{port}", protocol_lines)


@pytest.mark.parametrize("offered, chosen", [
    (("foxglove.websocket.v1",), "foxglove.websocket.v1"),              # the spec; older viewers
    (("foxglove.sdk.v1",), "foxglove.sdk.v1"),                          # PlotJuggler, the SDK's own
    (("foxglove.websocket.v1", "foxglove.sdk.v1"), "foxglove.sdk.v1"),  # Lichtblick 1.22.1 on
    (("foxglove.sdk.v1", "foxglove.websocket.v1"), "foxglove.sdk.v1"),  # the Foxglove app
])
def test_a_viewer_offering_either_name_of_the_protocol_connects_and_gets_the_server_info(
        server, offered, chosen):
    client = ProtocolClient(f"ws://127.0.0.1:{server.port}", subprotocols=offered)
    try:
        assert client.ws.subprotocol == chosen
        assert client.wait(lambda: client.server_info is not None and topics.PRESSURE.name in client.channels, 30)
        assert client.server_info["name"] == "muaori test"
        assert "clientPublish" in client.server_info["capabilities"]
    finally:
        client.close()


@pytest.mark.parametrize("lines", [[], ["Sec-WebSocket-Protocol: chat, superchat"]])
def test_a_request_without_an_accepted_name_is_refused_with_the_names_to_offer(server, lines):
    reply, sock = handshake(server.port, lines)
    sock.close()
    assert reply.startswith(b"HTTP/1.1 400")
    assert b"foxglove.sdk.v1" in reply and b"foxglove.websocket.v1" in reply


def test_the_name_is_read_from_split_headers_and_the_reply_names_the_one_chosen(server):
    reply, sock = handshake(server.port, ["Sec-WebSocket-Protocol: other",
                                          "sec-websocket-protocol: foxglove.websocket.v1"])
    sock.close()
    assert reply.startswith(b"HTTP/1.1 101")
    assert offered_subprotocols(reply) == ["foxglove.websocket.v1"]


def test_an_oversized_request_head_is_refused_and_the_server_goes_on(server):
    reply, sock = handshake(server.port, [f"X-Junk: {'x' * (MAX_HEAD_BYTES + 10)}",
                                          "Sec-WebSocket-Protocol: foxglove.sdk.v1"])
    sock.close()
    assert reply.startswith(b"HTTP/1.1 431")
    client = ProtocolClient(f"ws://127.0.0.1:{server.port}")
    assert client.wait(lambda: client.server_info is not None, 30)
    client.close()


def test_a_viewer_that_reads_nothing_is_dropped_and_the_server_goes_on(server, monkeypatch):
    monkeypatch.setattr(front_door, "STALLED_S", 1.0)
    watcher = ProtocolClient(f"ws://127.0.0.1:{server.port}")
    assert watcher.wait(lambda: topics.MARKERS.name in watcher.channels, 30)
    stalled = stalled_subscriber(f"ws://127.0.0.1:{server.port}", [watcher.channels[topics.MARKERS.name]["id"]])
    watcher.close()
    assert wait_for(lambda: server._door.clients == 1, 30)
    chunk = bytes(64 * 1024)
    deadline = time.monotonic() + 60      # data for it until the door gives up on it
    while server._door.clients and time.monotonic() < deadline:
        server.log_bytes(topics.MARKERS.name, chunk, 0)
        time.sleep(0.01)
    assert server._door.clients == 0
    stalled.close()
    client = ProtocolClient(f"ws://127.0.0.1:{server.port}")
    assert client.wait(lambda: client.server_info is not None, 30)
    client.close()


def test_the_sdks_own_port_listens_on_the_loopback_only(server):
    with socket.create_connection(("127.0.0.1", server.backend_port), timeout=10):
        pass
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.2", server.backend_port), timeout=10).close()


def test_a_subprotocol_header_is_replaced_and_nothing_else_changes():
    head = (b"GET / HTTP/1.1\r\nHost: h\r\nSec-WebSocket-Protocol: a, foxglove.websocket.v1\r\n"
            b"Sec-WebSocket-Key: k\r\n\r\n")
    rewritten = with_subprotocol(head, "foxglove.sdk.v1")
    assert rewritten == (b"GET / HTTP/1.1\r\nHost: h\r\nSec-WebSocket-Key: k\r\n"
                         b"Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n")
    assert offered_subprotocols(head) == ["a", "foxglove.websocket.v1"]


def test_idle_sockets_that_never_handshake_cannot_lock_a_viewer_out(server, monkeypatch):
    """More silent connections than the door relays, well within the handshake's time limit:
    the oldest in their handshake are dropped for newer ones, so a viewer (the operator
    reaching for the pump stop) still gets in."""
    monkeypatch.setattr(front_door, "HEAD_TIMEOUT_S", 300.0)
    idle = [socket.create_connection(("127.0.0.1", server.port), timeout=30)
            for _ in range(front_door.MAX_CONNECTIONS + front_door.MAX_PENDING + 8)]
    try:
        assert wait_for(lambda: server._door.clients <= front_door.MAX_PENDING, 30)
        assert idle[0].recv(1) == b""          # the oldest were dropped by the door
        viewer = ProtocolClient(f"ws://127.0.0.1:{server.port}")
        assert viewer.wait(lambda: viewer.server_info is not None, 30)
        assert viewer.wait(lambda: topics.MARKERS.name in viewer.channels, 30)
        viewer.close()
    finally:
        for sock in idle:
            sock.close()


def test_a_viewer_that_subscribes_late_gets_a_latched_topics_last_message(server):
    """ROS hands a late subscriber of a transient_local topic its last message (an idle
    actuator's markers are drawn once and then not again); the server does the same."""
    server.log_bytes(topics.MARKERS.name, b"drawing 1", 1)
    server.log_bytes(topics.MARKERS.name, b"drawing 2", 2)
    server.log_bytes(topics.PRESSURE.name, b"sample", 3)      # not latched: not sent again
    viewer = ProtocolClient(f"ws://127.0.0.1:{server.port}")
    viewer.subscribe(topics.MARKERS.name, topics.PRESSURE.name)
    assert viewer.wait(lambda: viewer.received(topics.MARKERS.name), 30)
    time.sleep(0.2)
    assert [m.payload for m in viewer.received(topics.MARKERS.name)] == [b"drawing 2"]
    assert viewer.received(topics.PRESSURE.name) == []
    viewer.close()

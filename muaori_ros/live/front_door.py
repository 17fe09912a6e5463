"""The live server's front door: one listening socket that takes both names of the protocol.

The Foxglove WebSocket protocol goes by two subprotocol names with the same messages:
`foxglove.websocket.v1` (the ws-protocol spec; Foxglove Studio up to 1.87, Lichtblick before
1.22.1, the issue's protocol tests) and `foxglove.sdk.v1` (foxglove-sdk and foxglove_bridge 3.x;
PlotJuggler's Foxglove bridge plugin offers only this one). The current Foxglove app and
Lichtblick from 1.22.1 offer both. foxglove-sdk accepts only `foxglove.sdk.v1` (its handshake
answers 400 to anything else), so the SDK's server listens on a loopback port of its own and
this door listens where the user asked: it reads each connection's HTTP upgrade request, offers
the SDK `foxglove.sdk.v1` in place of whichever accepted name the client offered (the SDK's
own name first when a client offers both), gives the client back its own name in the
server's `101 Switching Protocols`, and from then on relays the bytes unchanged both ways.
A request that offers neither name gets a 400 saying which to use, as the SDK would.

Each connection costs two relay threads that spend their time blocked in socket calls (the
GIL released); a client that stops reading blocks only its own relay, and the SDK, finding
that client's socket full, drops its messages as it does for a slow viewer; a client that
has read nothing for `STALLED_S` while data waits for it is dropped. At most
`MAX_CONNECTIONS` viewers are relayed at once; a request head larger than `MAX_HEAD_BYTES` or
slower than `HEAD_TIMEOUT_S` is refused. Connections still in their handshake are held apart,
at most `MAX_PENDING` of them, the oldest dropped when another arrives: idle sockets that
never send a request cannot fill the door and keep the operator from the pump stop. Refusals are the client's to read (the reply says why) and are
logged at info level only, so a flood of them fills no log.
"""
from __future__ import annotations

import logging
import socket
import struct
import threading
import time

log = logging.getLogger("muaori.live")

SDK_SUBPROTOCOL = "foxglove.sdk.v1"
SPEC_SUBPROTOCOL = "foxglove.websocket.v1"
ACCEPTED = (SDK_SUBPROTOCOL, SPEC_SUBPROTOCOL)   # in order of preference
BACKEND_HOST = "127.0.0.1"
MAX_HEAD_BYTES = 16 * 1024
HEAD_TIMEOUT_S = 10.0
MAX_CONNECTIONS = 32
MAX_PENDING = 8
STALLED_S = 30.0
CHUNK = 64 * 1024
HEADER = "sec-websocket-protocol"


class HandshakeError(Exception):
    """A request this door answers itself: (status line, message for the client)."""

    def __init__(self, status: str, message: str):
        super().__init__(message)
        self.status = status


def read_head(sock: socket.socket) -> tuple[bytes, bytes]:
    """An HTTP head (through the blank line) and whatever came after it in the same reads."""
    data = b""
    while b"\r\n\r\n" not in data and len(data) <= MAX_HEAD_BYTES:
        chunk = sock.recv(4096)
        if not chunk:
            raise ConnectionError("closed before the end of the HTTP head")
        data += chunk
    end = data.find(b"\r\n\r\n") + 4
    if end < 4 or end > MAX_HEAD_BYTES:
        raise HandshakeError("431 Request Header Fields Too Large",
                             f"the request head is over {MAX_HEAD_BYTES} bytes")
    return data[:end], data[end:]


def _lines(head: bytes) -> list[str]:
    return head.decode("latin-1").split("\r\n")[:-2]   # the head ends with an empty line


def offered_subprotocols(head: bytes) -> list[str]:
    """The subprotocols of every Sec-WebSocket-Protocol header, in the client's order."""
    offered = []
    for line in _lines(head)[1:]:
        name, sep, value = line.partition(":")
        if sep and name.strip().lower() == HEADER:
            offered += [v.strip() for v in value.split(",") if v.strip()]
    return offered


def choose_subprotocol(offered: list[str]) -> str:
    for name in ACCEPTED:
        if name in offered:
            return name
    got = ", ".join(offered) if offered else "none"
    raise HandshakeError("400 Bad Request",
                         f"this is a Foxglove WebSocket server: offer the subprotocol "
                         f"{SDK_SUBPROTOCOL} or {SPEC_SUBPROTOCOL} (offered: {got})")


def with_subprotocol(head: bytes, subprotocol: str) -> bytes:
    """The head with its Sec-WebSocket-Protocol header(s) replaced by one naming subprotocol."""
    lines = _lines(head)
    kept = [lines[0]] + [line for line in lines[1:] if line.partition(":")[0].strip().lower() != HEADER]
    return ("\r\n".join(kept + [f"Sec-WebSocket-Protocol: {subprotocol}", "", ""])).encode("latin-1")


def refusal(error: HandshakeError) -> bytes:
    body = (str(error) + "\n").encode()
    return (f"HTTP/1.1 {error.status}\r\nContent-Type: text/plain; charset=utf-8\r\n"
            f"Content-Length: {len(body)}\r\nConnection: close\r\n\r\n").encode() + body


class FrontDoor:
    """Listens on (host, port) and hands every accepted connection to the SDK's server."""

    def __init__(self, host: str, port: int, backend_port: int):
        self.backend_port = backend_port
        family, kind, proto, _, address = socket.getaddrinfo(
            host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)[0]
        self._listener = socket.socket(family, kind, proto)
        try:
            self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._listener.bind(address)
            self._listener.listen(64)
        except OSError:
            self._listener.close()
            raise
        self.port = self._listener.getsockname()[1]
        self._lock = threading.Lock()
        self._open: set[socket.socket] = set()   # clients and their backend connections
        self._pending: dict[socket.socket, float] = {}   # in their handshake: accepted at (monotonic)
        self._clients = 0                                 # relayed
        self._closed = False
        self.refused = 0
        self._thread = threading.Thread(target=self._accept, name="live-door", daemon=True)
        self._thread.start()

    @property
    def clients(self) -> int:
        """Connections open now (in their handshake or relayed)."""
        with self._lock:
            return self._clients + len(self._pending)

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self._listener.accept()
            except OSError:
                return   # closed
            with self._lock:
                closed = self._closed
                evicted = None
                if not closed:
                    self._pending[client] = time.monotonic()
                    self._open.add(client)
                    if len(self._pending) > MAX_PENDING:
                        evicted = min(self._pending, key=self._pending.__getitem__)
                        del self._pending[evicted]
            if closed:
                self._refuse(client, HandshakeError("503 Service Unavailable", "the run is ending"))
                continue
            if evicted is not None:
                log.info("live: the oldest connection still in its handshake dropped for a new one")
                try:
                    evicted.shutdown(socket.SHUT_RDWR)   # its thread then ends and closes it
                except OSError:
                    pass
            threading.Thread(target=self._serve, args=(client,), name="live-relay", daemon=True).start()

    def _refuse(self, client: socket.socket, error: HandshakeError) -> None:
        self.refused += 1
        log.info(f"live: a connection refused at the handshake: {error}")
        try:
            client.sendall(refusal(error))
        except OSError:
            pass
        client.close()

    def _serve(self, client: socket.socket) -> None:
        backend = None
        relayed = False
        try:
            client.settimeout(HEAD_TIMEOUT_S)
            try:
                head, rest = read_head(client)
                chosen = choose_subprotocol(offered_subprotocols(head))
                with self._lock:
                    if self._pending.pop(client, None) is None:
                        raise OSError("dropped in its handshake")
                    relayed = self._clients < MAX_CONNECTIONS
                    self._clients += relayed
                if not relayed:
                    raise HandshakeError("503 Service Unavailable",
                                         f"at most {MAX_CONNECTIONS} viewers at once")
            except HandshakeError as error:
                self._refuse(client, error)
                return
            backend = socket.create_connection((BACKEND_HOST, self.backend_port), timeout=HEAD_TIMEOUT_S)
            with self._lock:
                self._open.add(backend)
            backend.sendall(with_subprotocol(head, SDK_SUBPROTOCOL) + rest)
            answer, rest = read_head(backend)
            if chosen != SDK_SUBPROTOCOL and answer.startswith(b"HTTP/1.1 101"):
                answer = with_subprotocol(answer, chosen)
            client.sendall(answer + rest)
            client.settimeout(None)
            backend.settimeout(None)
            # a send to a client that reads nothing fails after STALLED_S (the relay then ends)
            client.setsockopt(socket.SOL_SOCKET, socket.SO_SNDTIMEO,
                              struct.pack("ll", int(STALLED_S), 0))
            relay = threading.Thread(target=self._relay, args=(backend, client), name="live-relay", daemon=True)
            relay.start()
            self._relay(client, backend)
            relay.join()
        except (OSError, ConnectionError, HandshakeError) as exc:
            log.info(f"live: a viewer connection ended: {exc}")
        finally:
            for sock in (client, backend):
                if sock is not None:
                    self._drop(sock)
            with self._lock:
                self._pending.pop(client, None)
                self._clients -= relayed

    def _relay(self, source: socket.socket, sink: socket.socket) -> None:
        """Bytes from source to sink until either side ends; then both ends are shut."""
        try:
            while True:
                data = source.recv(CHUNK)
                if not data:
                    break
                sink.sendall(data)
        except OSError:
            pass
        for sock in (source, sink):
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass

    def _drop(self, sock: socket.socket) -> None:
        with self._lock:
            self._open.discard(sock)
        sock.close()

    def close(self) -> None:
        with self._lock:
            self._closed = True
            open_sockets = list(self._open)
        try:
            self._listener.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self._listener.close()
        for sock in open_sockets:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        self._thread.join(timeout=5)

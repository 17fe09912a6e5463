"""Serial transport for the drivers: pyserial by URL, path or open object, one lock per port.

A link knows bytes and time, not meaning. `transact` flushes input (stale prompts, a leaked
`T*`), writes a command and reads until the caller's framing function says the reply is
whole, within a deadline; `read_available` serves line-streaming devices. Every pyserial or
OS failure becomes LinkError and every overrun of the deadline DeviceTimeout, so a caller
never blocks longer than its timeout and never sees a raw SerialException.
"""
from __future__ import annotations

import logging
import termios
import threading
import time
from typing import Callable

import serial

from .errors import DeviceTimeout, LinkError

log = logging.getLogger(__name__)

# One lock per port name: several pumps on one daisy chain share a port, and a command and
# its reply must not interleave with another pump's.
_PORT_LOCKS: dict[str, threading.RLock] = {}
_PORT_LOCKS_GUARD = threading.Lock()

POLL_S = 0.01  # pyserial read timeout inside our own deadline loop
MAX_REPLY_BYTES = 8192

# What a failing port can raise: pyserial's own, the OS's, and termios.error (not an
# OSError) from tcflush on a pty whose other end is gone.
PORT_ERRORS = (serial.SerialException, OSError, termios.error)

Framing = Callable[[bytes], tuple[bool, bool]]


def port_lock(name: str) -> threading.RLock:
    with _PORT_LOCKS_GUARD:
        return _PORT_LOCKS.setdefault(name, threading.RLock())


class SerialLink:
    """One serial port. `port` is a path (`/dev/ttyUSB0`), a pyserial URL (`loop://`,
    `socket://host:port`) or an already open serial object, which the link then owns unless
    `owns=False`. Framing defaults follow the Ultra pumps (8N1); all of it is configuration."""

    def __init__(self, port, *, baudrate: int = 9600, bytesize: int = 8, parity: str = "N",
                 stopbits: float = 1, timeout_s: float = 1.0, settle_s: float = 0.03,
                 write_timeout_s: float = 1.0, owns: bool = True):
        if timeout_s <= 0 or settle_s < 0:
            raise LinkError(f"timeout must be > 0 and settle time >= 0 (got {timeout_s}, {settle_s})")
        self.timeout_s, self.settle_s = float(timeout_s), float(settle_s)
        self._settings = dict(baudrate=baudrate, bytesize=bytesize, parity=parity,
                              stopbits=stopbits, timeout=POLL_S, write_timeout=write_timeout_s)
        if isinstance(port, str):
            self.name, self._url, self.owns = port, port, True
            self._serial = self._open()
        else:
            if not all(hasattr(port, a) for a in ("read", "write", "reset_input_buffer")):
                raise LinkError(f"{port!r} is neither a port name nor a serial object")
            self.name = str(getattr(port, "port", None) or id(port))
            self._url, self.owns, self._serial = None, owns, port
            port.timeout = POLL_S
        self.lock = port_lock(self.name)

    def _open(self):
        try:
            return serial.serial_for_url(self._url, **self._settings)
        except (*PORT_ERRORS, ValueError) as exc:
            raise LinkError(f"cannot open serial port {self._url}: {exc}") from exc

    @property
    def is_open(self) -> bool:
        return self._serial is not None and bool(getattr(self._serial, "is_open", True))

    def reopen(self) -> None:
        """Close and open the port again by name (after an unplug and re-plug)."""
        if self._url is None:
            raise LinkError(f"port {self.name} was handed in open; cannot reopen it")
        with self.lock:
            self._close_quietly()
            self._serial = self._open()

    def _close_quietly(self) -> None:
        if self._serial is not None:
            try:
                self._serial.close()
            except PORT_ERRORS as exc:
                log.debug("closing %s: %s", self.name, exc)
        self._serial = None

    def close(self) -> None:
        if self.owns:
            with self.lock:
                self._close_quietly()

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()

    def _require_open(self):
        if self._serial is None:
            raise LinkError(f"serial port {self.name} is closed")
        return self._serial

    def write(self, data: bytes) -> None:
        with self.lock:
            port = self._require_open()
            try:
                port.write(data)
                port.flush()
            except PORT_ERRORS as exc:
                raise LinkError(f"write to {self.name} failed: {exc}") from exc

    def transact(self, data: bytes, framing: Framing, timeout_s: float | None = None) -> bytes:
        """Flush input, write `data`, read until `framing(buffer)` says the reply is whole.

        `framing` returns (candidate, definite): definite ends at once, a candidate ends after
        `settle_s` with no further byte. Raises DeviceTimeout past the deadline, with the
        partial bytes in the message.
        """
        timeout = self.timeout_s if timeout_s is None else timeout_s
        with self.lock:
            port = self._require_open()
            try:
                port.reset_input_buffer()
                port.write(data)
                port.flush()
                return self._read_reply(port, framing, timeout)
            except PORT_ERRORS as exc:
                raise LinkError(f"serial port {self.name} failed: {exc}") from exc

    def _read_reply(self, port, framing: Framing, timeout: float) -> bytes:
        buffer = bytearray()
        deadline = time.monotonic() + timeout
        candidate_since = None
        while True:
            chunk = port.read(max(1, getattr(port, "in_waiting", 0) or 0))
            now = time.monotonic()
            if chunk:
                buffer += chunk
                if len(buffer) > MAX_REPLY_BYTES:
                    raise DeviceTimeout(f"{self.name}: {len(buffer)} bytes without a complete reply")
                candidate, definite = framing(bytes(buffer))
                if definite:
                    return bytes(buffer)
                candidate_since = now if candidate else None
            elif candidate_since is not None and now - candidate_since >= self.settle_s:
                return bytes(buffer)
            if now >= deadline:
                if candidate_since is not None:
                    return bytes(buffer)
                raise DeviceTimeout(f"{self.name}: no complete reply within {timeout:g} s "
                                    f"(got {bytes(buffer)[:80]!r})")

    def read_available(self, wait_s: float = 0.0, max_bytes: int = 65536) -> bytes:
        """Whatever bytes arrive within `wait_s` (at least what is already waiting)."""
        with self.lock:
            port = self._require_open()
            data = bytearray()
            deadline = time.monotonic() + wait_s
            try:
                while len(data) < max_bytes:
                    waiting = getattr(port, "in_waiting", 0) or 0
                    if waiting:
                        data += port.read(min(waiting, max_bytes - len(data)))
                        continue
                    if time.monotonic() >= deadline:
                        break
                    data += port.read(1)
            except PORT_ERRORS as exc:
                raise LinkError(f"serial port {self.name} failed: {exc}") from exc
            return bytes(data)

"""Serve a simulated device on a real pseudo-terminal, so pyserial clients see a serial port.

`PtyServer` opens a pty pair (`os.openpty`), puts it in raw mode, optionally links its
slave path at a stable name (`--pump-link /tmp/pump`), and runs the device in a thread:
bytes the client writes go to `device.feed`, and whatever `device.tick(now)` returns is
written back. `unplug()` closes the pty (the client's next read fails as with a pulled USB
cable) and `replug()` opens a new one at the same link path.

A link path is claimed for as long as its server lives, as a TCP port is bound: a second
server on the same path is refused (`LinkTaken`, naming the claimant's pid) instead of
re-pointing the link, and a server removes only a link that still points at its own pty. The
claim is a Linux abstract-namespace socket named after the link's absolute path, so the kernel
frees it when the process ends however it ends (a SIGKILLed server leaves a dangling link that
the next server replaces) and no lock file is left behind.

A device is any object with `feed(data: bytes, now: float) -> None` and
`tick(now: float) -> bytes`.
"""
from __future__ import annotations

import errno
import hashlib
import logging
import os
import select
import socket
import struct
import threading
import time
import tty
from pathlib import Path

log = logging.getLogger(__name__)

TICK_S = 0.005


class LinkTaken(FileExistsError):
    """Another live server holds the link path."""

    def __init__(self, link_path: Path, pid: int | None):
        holder = f"another server (pid {pid})" if pid else "another server"
        super().__init__(f"{link_path} is served by {holder}; stop it or choose another path")
        self.link_path, self.pid = link_path, pid


def claim_link(link_path: Path) -> socket.socket:
    """A socket that holds `link_path` while it stays open, or LinkTaken if another process
    holds it. The name hashes the absolute path (its folder resolved, the link itself not)."""
    absolute = Path(os.path.realpath(link_path.parent)) / link_path.name
    name = b"\0muaori-pty-link:" + hashlib.sha256(os.fsencode(absolute)).hexdigest().encode()
    claim = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        claim.bind(name)
    except OSError as exc:
        claim.close()
        if exc.errno != errno.EADDRINUSE:
            raise
        raise LinkTaken(link_path, _claimant_pid(name)) from None
    claim.listen(8)
    return claim


def _claimant_pid(name: bytes) -> int | None:
    """The pid of the process listening on `name` (SO_PEERCRED), if it still answers."""
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as probe:
        probe.settimeout(1.0)
        try:
            probe.connect(name)
            credentials = probe.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED,
                                           struct.calcsize("3i"))
        except OSError:
            return None
    return struct.unpack("3i", credentials)[0] or None


class PtyServer:
    def __init__(self, device, link_path: str | os.PathLike | None = None,
                 clock=time.monotonic):
        self.device, self.clock = device, clock
        self.link_path = Path(link_path) if link_path else None
        self._master = self._slave = -1
        self._slave_path = ""
        self._stop = threading.Event()
        self._io_lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._claim = claim_link(self.link_path) if self.link_path else None
        try:
            self._open_pty()
        except BaseException:
            self._release_claim()
            raise

    # ------------------------------------------------------------------ pty
    def _open_pty(self) -> None:
        master, slave = os.openpty()
        # Raw on both ends: no CR/LF translation, no echo, no line buffering.
        tty.setraw(master)
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self._slave_path = os.ttyname(slave)
        if self.link_path:
            if self.link_path.is_symlink() or self.link_path.exists():
                if not self.link_path.is_symlink():
                    raise FileExistsError(f"{self.link_path} exists and is not a symlink")
                self.link_path.unlink()
            self.link_path.symlink_to(self._slave_path)

    def _close_pty(self) -> None:
        for fd in (self._master, self._slave):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = -1
        if self.link_path and self._links_to_own_pty():
            self.link_path.unlink()

    def _links_to_own_pty(self) -> bool:
        """The link is still ours (nobody re-pointed or replaced it since)."""
        try:
            return self.link_path.is_symlink() and os.readlink(self.link_path) == self._slave_path
        except OSError:
            return False

    def _release_claim(self) -> None:
        if self._claim is not None:
            self._claim.close()
            self._claim = None

    @property
    def path(self) -> str:
        """What a client opens: the link path if one was given, else /dev/pts/N."""
        return str(self.link_path) if self.link_path else self._slave_path

    @property
    def plugged(self) -> bool:
        return self._master >= 0

    def unplug(self) -> None:
        with self._io_lock:
            self._close_pty()

    def replug(self) -> None:
        with self._io_lock:
            if not self.plugged:
                self._open_pty()

    # ------------------------------------------------------------------ serving
    def start(self) -> "PtyServer":
        self._thread = threading.Thread(target=self._serve, name=f"pty:{self.path}", daemon=True)
        self._thread.start()
        return self

    def _serve(self) -> None:
        while not self._stop.is_set():
            with self._io_lock:
                master = self._master
            if master < 0:
                time.sleep(TICK_S)
                continue
            try:
                ready, _, _ = select.select([master], [], [], TICK_S)
            except (OSError, ValueError):  # closed under us by unplug()
                continue
            with self._io_lock:
                if self._master != master:
                    continue
                now = self.clock()
                if ready:
                    try:
                        data = os.read(master, 4096)
                    except OSError as exc:
                        if exc.errno not in (errno.EAGAIN, errno.EIO):
                            raise
                        data = b""
                    if data:
                        self.device.feed(data, now)
                out = self.device.tick(now)
                if out:
                    self._write(out)

    def _write(self, data: bytes) -> None:
        try:
            os.write(self._master, data)
        except OSError as exc:
            # No reader and the pty buffer is full, or nobody has the port open: the bytes
            # are lost, as on a real line with nothing listening.
            if exc.errno not in (errno.EAGAIN, errno.EIO):
                raise
            log.debug("pty %s: dropped %d bytes (%s)", self.path, len(data), exc)

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._io_lock:
            self._close_pty()
        self._release_claim()

    def __enter__(self):
        return self.start() if self._thread is None else self

    def __exit__(self, *exc_info):
        self.close()

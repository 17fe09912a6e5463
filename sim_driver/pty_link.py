"""Serve a simulated device on a real pseudo-terminal, so pyserial clients see a serial port.

`PtyServer` opens a pty pair (`os.openpty`), puts it in raw mode, optionally links its
slave path at a stable name (`--pump-link /tmp/pump`), and runs the device in a thread:
bytes the client writes go to `device.feed`, and whatever `device.tick(now)` returns is
written back. `unplug()` closes the pty (the client's next read fails as with a pulled USB
cable) and `replug()` opens a new one at the same link path.

A device is any object with `feed(data: bytes, now: float) -> None` and
`tick(now: float) -> bytes`.
"""
from __future__ import annotations

import errno
import logging
import os
import select
import threading
import time
import tty
from pathlib import Path

log = logging.getLogger(__name__)

TICK_S = 0.005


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
        self._open_pty()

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
        if self.link_path and self.link_path.is_symlink():
            self.link_path.unlink()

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

    def __enter__(self):
        return self.start() if self._thread is None else self

    def __exit__(self, *exc_info):
        self.close()

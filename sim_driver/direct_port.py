"""A serial-object stand-in that wires a driver straight to a twin device, with no port.

The byte-level twin of `PtyServer`: the same device object (`feed`, `tick`) answers, and the
driver's `SerialLink` uses it exactly as a pyserial port (`write`, `read` with `timeout`,
`in_waiting`, `reset_input_buffer`, `close`). Tests run the same driver checks over this and
over a real pseudo-terminal.

`device_clock` is the time the device lives on (default: `clock`, the wall). A twin on a
graph's simulated clock gets the graph's time for its replies and samples, while the read
timeout stays on the wall: it bounds how long a silent device is waited for, and a twin
that answers does so at once, on the clock frozen for the callback.
"""
from __future__ import annotations

import time


class DirectPort:
    def __init__(self, device, clock=time.monotonic, name: str = "direct://twin", device_clock=None):
        self.device, self.clock, self.port = device, clock, name
        self.device_clock = device_clock or clock
        self.timeout = 0.01
        self.is_open = True
        self._inbox = bytearray()

    def _pump(self) -> None:
        self._inbox += self.device.tick(self.device_clock())

    @property
    def in_waiting(self) -> int:
        self._pump()
        return len(self._inbox)

    def write(self, data: bytes) -> int:
        if not self.is_open:
            raise OSError("port closed")
        self.device.feed(bytes(data), self.device_clock())
        return len(data)

    def flush(self) -> None:
        pass

    def reset_input_buffer(self) -> None:
        self._pump()
        self._inbox.clear()

    def read(self, size: int = 1) -> bytes:
        if not self.is_open:
            raise OSError("port closed")
        deadline = self.clock() + (self.timeout or 0.0)
        while True:
            self._pump()
            if self._inbox or self.clock() >= deadline:
                break
            time.sleep(0.001)
        data = bytes(self._inbox[:size])
        del self._inbox[:size]
        return data

    def close(self) -> None:
        self.is_open = False

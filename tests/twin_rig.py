"""Twins on the simulator's Plant, reached through a real PTY or directly (byte level)."""
from __future__ import annotations

import threading
from contextlib import contextmanager

import serial

from muaori_ros.model.actuator import Actuator
from muaori_ros.model.design import load_design
from muaori_ros.model.library import load_library
from muaori_ros.paths import config_dir
from sim_driver.direct_port import DirectPort
from sim_driver.plant import Plant, PlantParameters
from sim_driver.pty_link import PtyServer
from sim_driver.realtime import RealTimePlant

TRANSPORTS = ("direct", "pty")
TIMEOUT_S = 0.2    # driver reply timeout in the tests: short, so lost pumps are found fast
SETTLE_S = 0.01    # quiet time that ends a reply without XON (a PTY has no baud-rate gaps)


def make_plant(design: str = "paper_2unit", time_scale: float = 20.0, **parameters) -> RealTimePlant:
    actuator = Actuator(load_design(design, config_dir() / "designs"), load_library(None))
    return RealTimePlant(Plant(actuator, PlantParameters(**parameters), seed=1), time_scale)


@contextmanager
def port_for(device, transport: str, link_path=None):
    """(port argument for a driver, PtyServer or None); the server is closed afterwards."""
    if transport == "direct":
        yield DirectPort(device), None
        return
    server = PtyServer(device, link_path).start()
    try:
        yield server.path, server
    finally:
        server.close()


def pty_serial(path: str) -> serial.Serial:
    return serial.serial_for_url(path, baudrate=9600, timeout=0.01)


def within(seconds: float, function, *args, **kwargs):
    """Run `function` in a thread and fail if it has not returned in `seconds` (hang guard,
    not a timing assertion: the bound is many times the configured timeouts)."""
    result: dict = {}

    def target():
        try:
            result["value"] = function(*args, **kwargs)
        except BaseException as exc:  # handed back to the test thread below
            result["error"] = exc

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(seconds)
    assert not thread.is_alive(), f"{getattr(function, '__name__', function)} still blocked after {seconds} s"
    if "error" in result:
        raise result["error"]
    return result.get("value")

"""Node `pump`: the only thing that drives the syringe pump, with its hard limits built in.

Takes `/muaori/pump/command`, watches `/muaori/pressure`, publishes `/muaori/pump/status`.
The limits (muaori_ros.drivers.pump_guard) are checked on every command, every pressure
reading and every status poll; a trip stops the pump and latches until a reset command.
The pump also stops on shutdown and when the driver loses the device.

The pump itself is a backend: `HarvardBackend` (the Harvard Apparatus driver on a serial
port, real or a twin's) here, `PlantBackend` in the `sim` node. Both report the net pumped
volume the guard limits.
"""
from __future__ import annotations

import logging
import math
from typing import Any, NamedTuple, Protocol

from ..drivers.errors import DriverError, PumpStalled
from ..drivers.harvard_pump import PumpLimits, open_pump
from ..drivers.pump_guard import PumpGuard, SafetyLimits
from ..errors import MessageError, ParameterError
from ..io import messages, topics
from ..runtime.port import Runtime

NODE_NAME = "pump"
log = logging.getLogger(__name__)


class PumpReadout(NamedTuple):
    """One poll of the pump (immutable; a tuple: the sim node makes one per poll)."""

    pumped_volume_ml: float
    stalled: bool
    syringe_remaining_ml: float = math.nan


class PumpBackend(Protocol):
    def apply_flow(self, flow_ml_min: float, now_s: float) -> None: ...
    def read(self, now_s: float) -> PumpReadout: ...
    def close(self) -> None: ...


class HarvardBackend:
    """A Harvard Apparatus pump through muaori_ros.drivers (port path, URL or serial object)."""

    def __init__(self, port: Any, rt: Runtime, max_rate_ml_min: float):
        protocol = rt.parameter("protocol", "auto",
                                "pump command set: auto, ultra (alias elite) or model33")
        address = rt.parameter("address", 0, "daisy-chain address of the pump (0..99)")
        timeout_s = rt.parameter("timeout_s", 1.0, "reply timeout of the pump (s)")
        baudrate = rt.parameter("baudrate", 0, "serial baud rate (0 = the protocol's default)")
        settle_s = rt.parameter("settle_s", 0.03, "quiet time that ends a reply (s)")
        diameter_mm = rt.parameter("syringe_diameter_mm", 26.59,
                                   "syringe inner diameter (mm); 26.59 = a 60 mL syringe (estimate)")
        volume_ml = rt.parameter("syringe_volume_ml", 60.0, "syringe volume (mL)")
        self.pump = open_pump(port, protocol, address=address, timeout_s=timeout_s,
                              baudrate=baudrate or None, settle_s=settle_s,
                              limits=PumpLimits(max_rate_ml_min))
        try:
            self.pump.stop()
            self.pump.configure_syringe(diameter_mm, volume_ml)
            self.pump.clear_volumes()
        except BaseException:
            self.pump.close()
            raise
        self.flow_ml_min = 0.0

    def apply_flow(self, flow_ml_min: float, now_s: float) -> None:
        if flow_ml_min == 0.0:
            self.pump.stop()
        elif flow_ml_min > 0:
            self.pump.set_infuse_rate(flow_ml_min)
            self.pump.infuse()
        else:
            self.pump.set_withdraw_rate(-flow_ml_min)
            self.pump.withdraw()
        self.flow_ml_min = flow_ml_min

    def read(self, now_s: float) -> PumpReadout:
        state = self.pump.state()
        return PumpReadout(self.pump.volumes().net_ml, state.stalled)

    def close(self) -> None:
        self.pump.close()


class PumpNode:
    """`own_sensor`: the pressure comes from the same node (the sim), handed to
    `take_pressure` directly instead of over /muaori/pressure, so the watchdog judges the
    sensor and not the transport."""

    def __init__(self, rt: Runtime, backend: PumpBackend | None = None, port: Any = None,
                 own_sensor: bool = False):
        self.rt = rt
        self.limits = SafetyLimits(
            rt.parameter("max_pressure_kpa", 60.0, "stop when infusing at or above this gauge pressure"),
            rt.parameter("min_pressure_kpa", -60.0, "stop when withdrawing at or below this gauge pressure"),
            rt.parameter("max_volume_ml", 25.0, "stop when the net pumped volume reaches this"),
            rt.parameter("min_volume_ml", -25.0, "stop when the net withdrawn volume reaches this"),
            rt.parameter("max_rate_ml_min", 30.0, "refuse (and stop on) faster flow commands"),
            rt.parameter("stale_pressure_s", 0.5, "stop when no valid pressure came for this long"))
        status_period_s = rt.parameter("status_period_s", 0.1, "pump poll and status period (s)")
        self.guard = PumpGuard(self.limits)
        if backend is None:
            # Declared even when a port object is handed in (twins), so parameter files fit.
            port_name = rt.parameter("port", "", "serial port of the pump (path or pyserial URL)")
            port = port if port is not None else port_name
            if port == "":
                raise ParameterError("node pump: parameter 'port' must name the pump's serial port")
            backend = HarvardBackend(port, rt, self.limits.max_rate_ml_min)
        self.backend = backend
        self.flow_ml_min = 0.0
        self.readout = PumpReadout(0.0, False)
        # The net volume at a known time, carried forward at the commanded flow between polls,
        # so that every status (also one sent on a command, between polls) states the volume
        # at its own stamp: what a subscriber extrapolates from it is then right.
        self._volume_anchor = (rt.now_s(), 0.0)
        self.lost: str | None = None
        self.status_pub = rt.publisher(topics.PUMP_STATUS)
        rt.subscription(topics.PUMP_COMMAND, self.on_command)
        if not own_sensor:
            rt.subscription(topics.PRESSURE, self.on_pressure)
        rt.timer(status_period_s, self.on_poll)
        # The watchdog runs faster than the staleness it detects. At the poll's own period
        # the poll is the watchdog: it checks at the same ticks, after its reading, so a
        # second timer would only repeat that check (the defaults: both every 0.1 s).
        watchdog_period_s = min(status_period_s, self.limits.stale_pressure_s / 4)
        if watchdog_period_s < status_period_s:
            rt.timer(watchdog_period_s, self.on_watchdog)
        rt.on_shutdown(self.shutdown)

    # -- actions -----------------------------------------------------------------------------
    def _apply(self, flow_ml_min: float) -> None:
        if self.lost:
            now = self.rt.now_s()
            self._volume_anchor = (now, self.volume_at(now))
            self.flow_ml_min = 0.0
            return
        try:
            now = self.rt.now_s()
            self._volume_anchor = (now, self.volume_at(now))
            self.backend.apply_flow(flow_ml_min, now)
            self.flow_ml_min = flow_ml_min
        except PumpStalled as exc:
            self.flow_ml_min = 0.0
            self.rt.logger.error(f"pump stalled: {exc}")
        except DriverError as exc:
            self._lose(exc)

    def _lose(self, exc: Exception) -> None:
        self.lost = str(exc)
        now = self.rt.now_s()
        self._volume_anchor = (now, self.volume_at(now))
        self.flow_ml_min = 0.0
        self.guard.trip(f"pump lost: {exc}")
        self.rt.logger.error(f"pump lost: {exc}")
        try:
            self.backend.apply_flow(0.0, self.rt.now_s())
        except DriverError:
            pass  # nothing answers; the driver stops it on close as a last resort

    def trip(self, reason: str) -> None:
        """Safety stop: stop first, then latch and tell."""
        self._apply(0.0)
        if not self.guard.latched:
            self.rt.logger.error(f"safety stop: {reason}")
        self.guard.trip(reason)
        self.publish_status()

    # -- callbacks ---------------------------------------------------------------------------
    def on_command(self, message: Any) -> None:
        try:
            command = messages.read_pump_command(message)
        except MessageError as exc:
            self.trip(f"invalid command: {exc}")
            return
        decision = self.guard.command(self.rt.now_s(), command.mode, command.flow_ml_min)
        if decision.trip:
            self.trip(decision.trip)
            return
        if decision.refused:
            self.rt.logger.warning(f"flow command refused: {decision.refused}")
        self._apply(decision.flow_ml_min)
        self.publish_status()

    def on_pressure(self, message: Any) -> None:
        reading = messages.read_gauge_pressure(message)
        self.take_pressure(reading.status, reading.pressure_kpa)

    def take_pressure(self, status: str, pressure_kpa: float) -> None:
        now = self.rt.now_s()
        self.guard.on_pressure(now, status, pressure_kpa)
        self.check(now)

    def check(self, now_s: float | None = None) -> None:
        """Trip if running now breaks a limit (`now_s`: the caller's clock reading, if it
        has one: every pressure reading and poll asks)."""
        why = self.guard.violation(self.rt.now_s() if now_s is None else now_s, self.flow_ml_min)
        if why:
            self.trip(why)

    def on_watchdog(self) -> None:
        self.check()

    def on_poll(self) -> None:
        if not self.lost:
            try:
                now = self.rt.now_s()
                self.readout = self.backend.read(now)
                self._volume_anchor = (now, self.readout.pumped_volume_ml)
            except DriverError as exc:
                self._lose(exc)
        self.guard.on_volume(self.readout.pumped_volume_ml)
        if self.readout.stalled and self.flow_ml_min != 0.0:
            self.rt.logger.error("pump reports a stall; stopped")
            self._apply(0.0)
        self.check()
        self.publish_status()

    def state(self) -> str:
        if self.lost:
            return "lost"
        if self.guard.latched:
            return "safety_stop"
        if self.readout.stalled:
            return "stalled"
        return "infusing" if self.flow_ml_min > 0 else "withdrawing" if self.flow_ml_min < 0 else "idle"

    def volume_at(self, now_s: float) -> float:
        """Net pumped volume now: the last poll's, plus the flow commanded since."""
        t, volume = self._volume_anchor
        return volume + self.flow_ml_min / 60.0 * max(0.0, now_s - t)

    def publish_status(self) -> None:
        fault = self.guard.latched or ("pump stalled" if self.readout.stalled else "")
        now = self.rt.now_s()
        self.status_pub.publish(messages.pump_status(
            now, self.state(), self.flow_ml_min, self.volume_at(now),
            self.readout.syringe_remaining_ml, fault))

    def shutdown(self) -> None:
        self.rt.logger.info("shutting down: stopping the pump")
        self._apply(0.0)
        try:
            self.publish_status()   # the last word in the bag: stopped
        except Exception as exc:  # noqa: BLE001 - under ROS the context may already be gone
            self.rt.logger.warning(f"could not publish the final status: {exc}")
        self.backend.close()


def main(args: list[str] | None = None) -> int:
    from ..runtime.ros import run_node
    return run_node(PumpNode, NODE_NAME, args)


if __name__ == "__main__":
    import sys
    sys.exit(main())

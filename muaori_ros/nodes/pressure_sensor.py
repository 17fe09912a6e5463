"""Node `pressure_sensor`: the ASDX sensor's ADC bridge -> calibrated gauge pressure.

Publishes `/muaori/pressure` (muaori_msgs/GaugePressure, Pa gauge with variance and a
status) every sample period; a saturated, stale or faulty reading is published with that
status and no number, never as a pressure. With `publish_absolute` it also publishes
`sensor_msgs/FluidPressure` (absolute: gauge plus `ambient_kpa`) for valid readings.
"""
from __future__ import annotations

from typing import Any

from ..drivers.asdx_bridge import PressureSensorReader, ZeroCalibration, open_sensor
from ..drivers.errors import DriverError
from ..errors import ParameterError
from ..io import messages, topics
from ..runtime.port import Runtime

NODE_NAME = "pressure_sensor"
# The reader's statuses -> GaugePressure's (saturation split by the side it saturated on).
STATUS = {"valid": "valid", "stale": "stale", "no_data": "stale", "fault": "fault",
          "command_mode": "fault"}


class PressureSensorNode:
    def __init__(self, rt: Runtime, port: Any = None):
        self.rt = rt
        # Declared even when a port object is handed in (twins), so parameter files fit.
        port_name = rt.parameter("port", "", "serial port of the ADC bridge (path or pyserial URL)")
        if port is None:
            port = port_name
            if port == "":
                raise ParameterError("node pressure_sensor: parameter 'port' must name the bridge's port")
        baudrate = rt.parameter("baudrate", 115200, "bridge baud rate")
        calibration_file = rt.parameter("calibration_file", "", "zero calibration JSON ('' = none)")
        self.calibrate = rt.parameter("calibrate_zero", False,
                                      "calibrate the zero to atmosphere at start (line open to air!)")
        period_s = rt.parameter("sample_period_s", 0.01, "publish period (s)")
        stale_after_s = rt.parameter("stale_after_s", 0.1, "a reading older than this is stale (s)")
        window = rt.parameter("window", 16, "samples in the noise-variance window")
        self.publish_absolute = rt.parameter("publish_absolute", False,
                                             "also publish sensor_msgs/FluidPressure (absolute)")
        self.ambient_kpa = rt.parameter("ambient_kpa", 101.325, "ambient pressure for FluidPressure")
        calibration = ZeroCalibration.load(calibration_file) if calibration_file else None
        self.reader: PressureSensorReader = open_sensor(
            port, baudrate=baudrate, calibration=calibration, stale_after_s=stale_after_s, window=window)
        if self.calibrate:
            self.reader.calibrate_zero()
        self.saturated_side = "saturated_high"
        self.pub = rt.publisher(topics.PRESSURE)
        self.absolute_pub = rt.publisher(topics.PRESSURE_ABSOLUTE) if self.publish_absolute else None
        rt.timer(period_s, self.on_sample)
        rt.on_shutdown(self.reader.close)

    def on_sample(self) -> None:
        now = self.rt.now_s()
        try:
            for sample in self.reader.poll(0.0):
                if sample.status == "saturated" and self.reader.fmt is not None:
                    raw = self.reader.raw_pressure_kpa(sample.counts, self.reader.fmt)
                    self.saturated_side = "saturated_high" if raw > 0 else "saturated_low"
            reading = self.reader.reading()
        except DriverError as exc:
            self.rt.logger.error(f"pressure sensor: {exc}")
            self.pub.publish(messages.gauge_pressure(now, float("nan"), status="fault"))
            return
        status = self.saturated_side if reading.status == "saturated" else STATUS.get(reading.status, "fault")
        if status == "valid":
            self.pub.publish(messages.gauge_pressure(now, reading.pressure_kpa, reading.variance_kpa2))
            if self.absolute_pub is not None:
                self.absolute_pub.publish(messages.fluid_pressure(
                    now, reading.pressure_kpa, self.ambient_kpa, reading.variance_kpa2))
        else:
            self.pub.publish(messages.gauge_pressure(now, float("nan"), status=status))


def main(args: list[str] | None = None) -> int:
    from ..runtime.ros import run_node
    return run_node(PressureSensorNode, NODE_NAME, args)


if __name__ == "__main__":
    import sys
    sys.exit(main())

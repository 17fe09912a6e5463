"""Errors the drivers raise; all are MuaoriError so the CLI reports them in one line."""
from ..errors import MuaoriError


class DriverError(MuaoriError):
    """Something went wrong talking to a device."""


class ProtocolParseError(DriverError):
    """Bytes from a device that do not form a reply or line of its protocol."""


class DeviceTimeout(DriverError):
    """A device did not complete its reply within the configured timeout."""


class DeviceLost(DriverError):
    """A device stopped answering (timed out or failed again after one retry) or was unplugged."""


class PumpCommandError(DriverError):
    """The pump answered a command with one of its error forms (command, argument, range)."""

    def __init__(self, message: str, kind: str = "", argument: str = "", reason: str = ""):
        super().__init__(message)
        self.kind, self.argument, self.reason = kind, argument, reason


class PumpStalled(DriverError):
    """The pump reports a stall; it refuses to run until the stall is cleared."""


class PumpLimitError(DriverError):
    """A request outside the pump's own range or outside the configured safety limits."""


class SensorDataError(DriverError):
    """The pressure-sensor bridge sent no usable data (bad header, no samples, bad calibration)."""


class LinkError(DriverError):
    """The serial port itself failed: it cannot be opened, was unplugged or refused a write."""

"""Harvard Apparatus syringe pumps behind one small `Pump` interface.

`UltraPump` speaks the Ultra/Elite command set (Pump 33 DDS with axes `a`, `b`, `ab` in its
Independent condition and none in Twin; Pump 11 Elite; PHD ULTRA); `Model33Pump` the old
Model 33 three-letter protocol. `open_pump` picks one by configuration or from the version
reply. Both share the command cycle in `_HarvardPump`: frame, send with input flushed, parse,
retry once (with a bare CR first, which re-opens a pump whose screen was touched), then
report the pump lost. A stall is latched: the pump is stopped and refuses to run until
`clear_stall()`. Closing, leaving a `with` block or interpreter exit stops the pump.

The driver reads what a real pump sends, not only what the twin does (the Pump 11 Elite
User's Manual, 5420-002 Rev C, pp. 52-58): errors `Command error:` and `Argument error: ARG`
(and the 33 DDS's `Range error:`) with their reason line, a stalled pump's Command error to
`irun`, the `status` time in the model's unit (an Elite counts clock cycles of
1/56,000,000 s), rate limits in pl/min to ml/min, reply lines with or without an address
prefix, echo and poll-mode XON. It sends rate units in the manual's one-letter form (`m/m`,
`u/m`, `n/m`, `p/m`) and refuses a syringe outside the identified model's diameter range
(`pump_models`) before the pump has to.
"""
from __future__ import annotations

import atexit
import logging
import signal
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Protocol, runtime_checkable

from .. import units
from . import harvard_protocol as hp
from .errors import (DeviceLost, DeviceTimeout, DriverError, LinkError, ProtocolParseError,
                     PumpCommandError, PumpLimitError, PumpStalled)
from .pump_models import PUMP_MODELS, SIMULATED_MODEL, is_rate
from .serial_link import SerialLink

log = logging.getLogger(__name__)

PUMP33_CONDITIONS = ("twin", "independent")
AXES = ("a", "b", "ab")


@dataclass(frozen=True)
class PumpVolumes:
    """Volumes since the counters were last cleared (mL). `source` is `pump` when the pump's
    own counters said so, `estimated` when integrated from commanded rate and run time."""

    infused_ml: float
    withdrawn_ml: float
    source: str = "pump"
    per_axis: dict = field(default_factory=dict)

    @property
    def net_ml(self) -> float:
        return self.infused_ml - self.withdrawn_ml


@dataclass(frozen=True)
class PumpState:
    """What the pump said about itself: prompt, derived motion, stall and target flags."""

    prompt: hp.Prompt | None
    motion: str  # "idle", "infusing", "withdrawing"
    stalled: bool
    target_reached: bool
    status: hp.StatusReport | None = None


@dataclass(frozen=True)
class PumpLimits:
    """Safety limits enforced here, whatever the caller asks. Units at the human edge."""

    max_rate_ml_min: float = 50.0


@runtime_checkable
class Pump(Protocol):
    """The verbs the stack uses; rates in mL/min, volumes in mL, diameters in mm."""

    identity: hp.PumpIdentity | None

    def identify(self) -> hp.PumpIdentity: ...
    def configure_syringe(self, diameter_mm: float, volume_ml: float,
                          force_percent: float | None = None, fill_ml: float | None = None) -> None: ...
    def set_infuse_rate(self, rate_ml_min: float) -> float: ...
    def set_withdraw_rate(self, rate_ml_min: float) -> float: ...
    def infuse(self) -> None: ...
    def withdraw(self) -> None: ...
    def stop(self) -> None: ...
    def volumes(self) -> PumpVolumes: ...
    def clear_volumes(self) -> None: ...
    def state(self) -> PumpState: ...
    def clear_stall(self) -> None: ...
    def close(self) -> None: ...


# Strong references on purpose: a pump dropped without close() must still be stopped at exit.
_OPEN_PUMPS: "set[_HarvardPump]" = set()


@atexit.register
def _stop_open_pumps() -> None:
    """Last line of defence: a process that dies with a pump open leaves it stopped."""
    for pump in list(_OPEN_PUMPS):
        pump.close()


def stop_pumps_on_sigterm() -> None:
    """Make SIGTERM exit through Python (SystemExit), so `with` blocks, close() and the exit
    hook stop every open pump; Python's default on SIGTERM skips all of them. Call it from a
    program's main (a library must not take signals on its own); it leaves a handler that
    someone else installed alone."""
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _exit_on_sigterm)


def _exit_on_sigterm(signum, frame) -> None:
    raise SystemExit(128 + signum)


def _motion(prompt: hp.Prompt | None) -> str:
    return {hp.Prompt.INFUSING: "infusing", hp.Prompt.WITHDRAWING: "withdrawing"}.get(prompt, "idle")


class _HarvardPump:
    """The command cycle both dialects share (see the module docstring)."""

    dialect: hp.Dialect = hp.ULTRA

    def __init__(self, link: SerialLink, address: int = 0, address_style: str = "auto",
                 limits: PumpLimits = PumpLimits(), stop_on_close: bool = True):
        hp.encode_command("ver", address, address_style)  # validates address and style
        self.link, self.address, self.address_style = link, address, address_style
        self.limits, self.stop_on_close = limits, stop_on_close
        self.identity: hp.PumpIdentity | None = None
        self.last_prompt: hp.Prompt | None = None
        # Commands without an address prefix reach the pump on the port whatever its own
        # address: on USB a pump with a nonzero address answers them, with its address on
        # every line (Elite manual p. 52). Its replies are taken from any one address then,
        # and `reply_address` tells which.
        unprefixed = address_style == "none" or (address_style == "auto" and address == 0)
        self._expected_address = None if unprefixed and address == 0 else address
        self.reply_address: int | None = None
        self.lost = False
        self._stalled = False
        self._syringe_volume_ml: float | None = None
        self._fill_ml: float | None = None
        self._closed = False
        self._link_failed = False
        self._lock = threading.RLock()
        _OPEN_PUMPS.add(self)

    # ---------------------------------------------------------------- command cycle
    def command(self, text: str, min_lines: int = 0) -> hp.Reply:
        """Send one command and return its parsed reply; error replies raise PumpCommandError."""
        if self._closed:
            raise DriverError("pump driver is closed")
        frame = hp.encode_command(text, self.address, self.address_style)

        def framing(buffer: bytes) -> tuple[bool, bool]:
            return hp.reply_end(buffer, self.dialect, min_lines)

        failure: Exception | None = None
        with self._lock:
            for attempt in range(2):
                try:
                    if attempt:
                        self._wake()
                    raw = self.link.transact(frame, framing)
                    reply = hp.parse_reply(raw, self.dialect, self._expected_address)
                    break
                except (DeviceTimeout, ProtocolParseError, LinkError) as exc:
                    failure = exc
                    self._link_failed = isinstance(exc, LinkError)
                    log.warning("pump %s: %r failed (%s)%s", self.link.name, text, exc,
                                ", retrying once" if not attempt else "")
            else:
                self.lost = True
                raise DeviceLost(f"pump on {self.link.name} (address {self.address}) lost: "
                                 f"{text!r} failed twice, last: {failure}") from failure
            self.lost = self._link_failed = False
            if reply.address is not None:
                self.reply_address = reply.address
            self._note_prompt(reply)
        if reply.error is not None:
            raise PumpCommandError(f"pump rejected {text!r}: {reply.error.describe()}",
                                   reply.error.kind, reply.error.argument, reply.error.reason)
        return reply

    def _wake(self) -> None:
        """Before a retry: reopen a port that failed, then a bare CR for a pump in a menu."""
        if not self.link.is_open or self._link_failed:
            try:
                self.link.reopen()
            except LinkError as exc:
                log.warning("pump %s: reopen failed: %s", self.link.name, exc)
                return
        self._bare_cr()

    def _bare_cr(self) -> None:
        """Send a bare CR and drain what comes back. It ends whatever partial line the pump
        holds (bytes another program left on the port, such as a sensor reader's `?` LF sent
        to the wrong port: a pump buffers them until a CR and would read `?\\nver` as one
        unknown command), and it wakes a pump in a menu. The answer, a prompt or an error,
        is not ours to read."""
        try:
            self.link.transact(hp.encode_command("", self.address, self.address_style),
                               lambda b: hp.reply_end(b, self.dialect), timeout_s=self.link.timeout_s / 2)
        except (DeviceTimeout, LinkError) as exc:
            log.debug("pump %s: bare CR unanswered: %s", self.link.name, exc)
            if isinstance(exc, LinkError):
                try:
                    self.link.reopen()
                except LinkError as reopen_error:
                    log.warning("pump %s: reopen failed: %s", self.link.name, reopen_error)

    def _note_prompt(self, reply: hp.Reply) -> None:
        self.last_prompt = reply.prompt
        if reply.prompt is hp.Prompt.STALLED and not self._stalled:
            self._stalled = True
            log.error("pump %s stalled: stopping it; clear_stall() before running again",
                      self.link.name)
            self._send_stop_quietly()

    def _send_stop_quietly(self) -> None:
        try:
            self.link.transact(hp.encode_command(self._stop_text(), self.address, self.address_style),
                               lambda b: hp.reply_end(b, self.dialect))
        except (DeviceTimeout, LinkError) as exc:
            log.error("pump %s: stop after stall not confirmed: %s", self.link.name, exc)

    # ---------------------------------------------------------------- shared verbs
    def _stop_text(self) -> str:
        raise NotImplementedError

    @property
    def stalled(self) -> bool:
        return self._stalled

    def _check_can_run(self, direction: str) -> None:
        if self._stalled:
            raise PumpStalled(f"pump on {self.link.name} stalled; clear_stall() before running")
        if self._syringe_volume_ml is None or self._fill_ml is None:
            return
        remaining = self._fill_ml - self.volumes().net_ml
        if direction == "infuse" and remaining <= 0.0:
            raise PumpLimitError(f"syringe empty by the volume counters ({remaining:.3f} mL left)")
        if direction == "withdraw" and remaining >= self._syringe_volume_ml:
            raise PumpLimitError(f"syringe full by the volume counters ({remaining:.3f} mL in a "
                                 f"{self._syringe_volume_ml:g} mL syringe)")

    def _check_rate(self, rate_ml_min: float, low: float = 0.0, high: float | None = None) -> None:
        if not is_rate(rate_ml_min) or not rate_ml_min > 0:
            raise PumpLimitError(f"rate must be a positive number of mL/min, not {rate_ml_min!r}")
        if rate_ml_min > self.limits.max_rate_ml_min:
            raise PumpLimitError(f"rate {rate_ml_min:g} mL/min above the safety limit "
                                 f"{self.limits.max_rate_ml_min:g} mL/min")
        if high is not None and not low <= rate_ml_min <= high:
            raise PumpLimitError(f"rate {rate_ml_min:g} mL/min outside the pump's range "
                                 f"{low:g} to {high:g} mL/min")

    def _remember_syringe(self, volume_ml: float, fill_ml: float | None) -> None:
        if fill_ml is not None and not 0 <= fill_ml <= volume_ml:
            raise PumpLimitError(f"fill {fill_ml:g} mL must lie in 0..{volume_ml:g} mL")
        self._syringe_volume_ml, self._fill_ml = volume_ml, fill_ml

    def clear_stall(self) -> None:
        """Stop the pump and accept runs again (call after fixing what stalled it)."""
        self.command(self._stop_text())
        self._stalled = False

    def close(self) -> None:
        """Stop the pump (if configured to) and close the port; safe to call twice."""
        if self._closed:
            return
        try:
            if self.stop_on_close and self.link.is_open:
                self.stop()
        except DriverError as exc:
            log.error("pump %s: could not stop it on close: %s", self.link.name, exc)
        finally:
            self._closed = True
            _OPEN_PUMPS.discard(self)
            self.link.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()


class UltraPump(_HarvardPump):
    """Ultra/Elite command set. `condition` and `axis` only for the Pump 33 DDS: in its
    Independent condition every command carries `axis` (`a`, `b` or `ab`)."""

    dialect = hp.ULTRA

    def __init__(self, link: SerialLink, address: int = 0, *, condition: str = "twin",
                 axis: str | None = None, address_style: str = "auto",
                 limits: PumpLimits = PumpLimits(), stop_on_close: bool = True,
                 significant_digits: int = 5):
        if condition not in PUMP33_CONDITIONS:
            raise PumpLimitError(f"condition must be one of {PUMP33_CONDITIONS}, not {condition!r}")
        if condition == "independent" and axis not in AXES:
            raise PumpLimitError(f"the Independent condition needs axis a, b or ab, not {axis!r}")
        if condition == "twin" and axis is not None:
            raise PumpLimitError("the Twin condition takes no axis")
        super().__init__(link, address, address_style, limits, stop_on_close)
        self.condition, self.axis, self.significant_digits = condition, axis, significant_digits
        self.infuse_range_ml_min: tuple[float, float] | None = None
        self.withdraw_range_ml_min: tuple[float, float] | None = None

    def _words(self, verb: str, *args: str) -> str:
        return " ".join([verb] + ([self.axis] if self.axis else []) + [a for a in args if a])

    def _stop_text(self) -> str:
        return self._words("stop")

    def _query(self, verb: str, *args: str) -> str | dict[str, str]:
        lines = self.command(self._words(verb, *args), min_lines=1).lines
        if self.axis:
            return hp.parse_axis_lines(lines)
        if not lines:
            raise ProtocolParseError(f"no answer line to {verb!r}")
        return lines[0].strip()

    def _single(self, value: str | dict[str, str]) -> str:
        """One value: the axis line of a single axis, or both axes' when they must agree."""
        if isinstance(value, str):
            return value
        if self.axis in value:
            return value[self.axis]
        first = value.get("a", next(iter(value.values())))
        return first

    def identify(self) -> hp.PumpIdentity:
        self._bare_cr()   # a partial line left on the port would garble `ver`
        lines = self.command("ver", min_lines=1).lines
        self.identity = hp.parse_identity(lines, self.dialect)
        if self.axis and self.identity.model not in ("pump33dds", "unknown"):
            raise PumpLimitError(f"axes are a Pump 33 DDS feature; this pump says {self.identity.text!r}")
        return self.identity

    def configure_syringe(self, diameter_mm: float, volume_ml: float,
                          force_percent: float | None = None, fill_ml: float | None = None) -> None:
        if not 0 < diameter_mm < 200 or not 0 < volume_ml <= 1000:
            raise PumpLimitError(f"syringe diameter {diameter_mm} mm / volume {volume_ml} mL out of range")
        model = self.identity.model if self.identity is not None else None
        if model in PUMP_MODELS:   # refused here, before the pump answers `Argument error`
            PUMP_MODELS[model].check_diameter(diameter_mm)
        if force_percent is not None:   # a pump not identified: the simulated model's range
            PUMP_MODELS.get(model, PUMP_MODELS[SIMULATED_MODEL]).check_force(force_percent)
        digits = self.significant_digits
        self.command(self._words("diameter", hp.format_number(diameter_mm, digits)))
        self.command(self._words("svolume", hp.format_number(volume_ml, digits), "ml"))
        if force_percent is not None:
            self.command(self._words("force", str(int(round(force_percent)))))
        self._remember_syringe(volume_ml, fill_ml)
        self.read_rate_ranges()

    def read_rate_ranges(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The pump's own infuse and withdraw ranges for the syringe set (`irate lim`)."""
        self.infuse_range_ml_min = hp.parse_rate_limits(self._single(self._query("irate", "lim")))
        self.withdraw_range_ml_min = hp.parse_rate_limits(self._single(self._query("wrate", "lim")))
        return self.infuse_range_ml_min, self.withdraw_range_ml_min

    def _set_rate(self, verb: str, rate_ml_min: float, pump_range) -> float:
        self._check_rate(rate_ml_min)
        if pump_range is None:  # never configured here: ask the pump for its range first
            infuse, withdraw = self.read_rate_ranges()
            pump_range = infuse if verb == "irate" else withdraw
        self._check_rate(rate_ml_min, *pump_range)
        number, unit = hp.format_rate(rate_ml_min, self.significant_digits)
        self.command(self._words(verb, number, hp.COMMAND_RATE_UNITS[unit]))
        return hp.rate_to_ml_min(hp.parse_quantity(self._single(self._query(verb))))

    def set_infuse_rate(self, rate_ml_min: float) -> float:
        """Set the infuse rate; returns the rate the pump reports back (it may round)."""
        return self._set_rate("irate", rate_ml_min, self.infuse_range_ml_min)

    def set_withdraw_rate(self, rate_ml_min: float) -> float:
        return self._set_rate("wrate", rate_ml_min, self.withdraw_range_ml_min)

    def _run(self, verb: str, direction: str) -> None:
        self._check_can_run(direction)
        try:
            reply = self.command(self._words(verb))
        except PumpCommandError as exc:
            # A stalled pump refuses to run with a Command error (Elite manual p. 53); the
            # stall latched when its `*` prompt came with that reply.
            if self._stalled:
                raise PumpStalled(f"pump on {self.link.name} stalled: it refused {verb} "
                                  f"({exc.reason or exc.kind}); clear_stall() first") from exc
            raise
        if reply.prompt is hp.Prompt.STALLED:
            raise PumpStalled(f"pump on {self.link.name} stalled on {verb}")

    def infuse(self) -> None:
        self._run("irun", "infuse")

    def withdraw(self) -> None:
        self._run("wrun", "withdraw")

    def stop(self) -> None:
        self.command(self._stop_text())

    def volumes(self) -> PumpVolumes:
        infused, withdrawn = self._query("ivolume"), self._query("wvolume")
        if isinstance(infused, str):
            return PumpVolumes(hp.volume_to_ml(hp.parse_quantity(infused)),
                               hp.volume_to_ml(hp.parse_quantity(withdrawn)))
        per_axis = {axis: (hp.volume_to_ml(hp.parse_quantity(infused[axis])),
                           hp.volume_to_ml(hp.parse_quantity(withdrawn[axis])))
                    for axis in infused if axis in withdrawn}
        wanted = [a for a in (self.axis or "") if a in per_axis] or list(per_axis)
        return PumpVolumes(sum(per_axis[a][0] for a in wanted), sum(per_axis[a][1] for a in wanted),
                           "pump", per_axis)

    def clear_volumes(self) -> None:
        """Clear both volume counters and any target (a stale target stops a run early)."""
        self.command(self._words("cvolume"))
        self.command(self._words("ctvolume"))

    def state(self) -> PumpState:
        reply = self.command("status", min_lines=1)
        lines = reply.lines
        if self.axis:
            text = self._single(hp.parse_axis_lines(lines))
        elif lines:
            text = lines[0].strip()
        else:
            raise ProtocolParseError("no answer line to 'status'")
        status = hp.parse_status(text)
        # The time field's unit is the model's (an Elite counts 1/56,000,000 s cycles).
        model = self.identity.model if self.identity is not None else None
        status = replace(status, clock_s=hp.status_clock_s(model, len(status.flags)))
        stalled = self._stalled or status.stalled or reply.prompt is hp.Prompt.STALLED
        # The five-flag (PHD ULTRA) form has no target flag; the prompt tells it either way.
        target = bool(status.target_reached) or reply.prompt is hp.Prompt.TARGET_REACHED \
            or hp.Prompt.TARGET_REACHED in reply.leaked_prompts
        return PumpState(reply.prompt, _motion(reply.prompt), stalled, target, status)


class Model33Pump(_HarvardPump):
    """The old Model 33 Twin: three-letter commands, one rate per syringe, direction by `DIR`.
    It has no volume counters on the wire, so volumes are integrated from commanded rate and
    run time and marked `estimated`. `syringe` `a`/`b` addresses one syringe (else both, in
    parallel mode)."""

    dialect = hp.MODEL33

    def __init__(self, link: SerialLink, address: int = 0, *, syringe: str | None = None,
                 address_style: str = "auto", limits: PumpLimits = PumpLimits(),
                 stop_on_close: bool = True, significant_digits: int = 4):
        if syringe not in (None, "a", "b"):
            raise PumpLimitError(f"Model 33 syringe must be a, b or none, not {syringe!r}")
        super().__init__(link, address, address_style, limits, stop_on_close)
        self.syringe, self.significant_digits = syringe, significant_digits
        self._rates = {"infuse": None, "withdraw": None}
        self._running: str | None = None
        self._run_started = 0.0
        self._infused_ml = self._withdrawn_ml = 0.0

    def _stop_text(self) -> str:
        return "STP"

    def _target(self) -> list[str]:
        return [self.syringe.upper()] if self.syringe else []

    def identify(self) -> hp.PumpIdentity:
        self._bare_cr()   # a partial line left on the port would garble `VER`
        self.identity = hp.parse_identity(self.command("VER", min_lines=1).lines, self.dialect)
        return self.identity

    def configure_syringe(self, diameter_mm: float, volume_ml: float,
                          force_percent: float | None = None, fill_ml: float | None = None) -> None:
        if force_percent is not None:
            raise PumpLimitError("the Model 33 has no force setting")
        if not 0 < diameter_mm < 200 or not 0 < volume_ml <= 1000:
            raise PumpLimitError(f"syringe diameter {diameter_mm} mm / volume {volume_ml} mL out of range")
        if self.syringe is None:
            self.command("PAR ON")
        self.command(" ".join(["DIA", *self._target(), hp.format_number(diameter_mm, self.significant_digits)]))
        self._remember_syringe(volume_ml, fill_ml)

    def _set(self, direction: str, rate_ml_min: float) -> float:
        self._check_rate(rate_ml_min)
        self._rates[direction] = rate_ml_min
        if self._running == direction:  # change the running rate now
            self._account()
            self._send_rate(rate_ml_min)
        return rate_ml_min

    def _send_rate(self, rate_ml_min: float) -> None:
        if rate_ml_min < 0.1:
            number, unit = hp.format_number(rate_ml_min * 1e3, self.significant_digits), "UM"
        else:
            number, unit = hp.format_number(rate_ml_min, self.significant_digits), "MM"
        self.command(" ".join(["RAT", *self._target(), number, unit]))

    def set_infuse_rate(self, rate_ml_min: float) -> float:
        return self._set("infuse", rate_ml_min)

    def set_withdraw_rate(self, rate_ml_min: float) -> float:
        return self._set("withdraw", rate_ml_min)

    def _account(self) -> None:
        """Add the volume moved since the run (or last rate change) started."""
        now = time.monotonic()
        if self._running:
            moved = units.ml_min_to_ml_s(self._rates[self._running]) * (now - self._run_started)
            if self._running == "infuse":
                self._infused_ml += moved
            else:
                self._withdrawn_ml += moved
        self._run_started = now

    def _run(self, direction: str) -> None:
        if self._rates[direction] is None:
            raise PumpLimitError(f"set the {direction} rate before running")
        self._check_can_run(direction)
        if self._running:
            self.stop()
        self._send_rate(self._rates[direction])
        self.command("DIR " + ("INF" if direction == "infuse" else "REF"))
        reply = self.command("RUN")
        if reply.prompt is hp.Prompt.STALLED:
            raise PumpStalled(f"pump on {self.link.name} stalled on RUN")
        self._account()
        self._running = direction

    def infuse(self) -> None:
        self._run("infuse")

    def withdraw(self) -> None:
        self._run("withdraw")

    def stop(self) -> None:
        self.command("STP")
        self._account()
        self._running = None

    def _note_prompt(self, reply: hp.Reply) -> None:
        super()._note_prompt(reply)
        if reply.prompt in (hp.Prompt.IDLE, hp.Prompt.STALLED) and self._running:
            self._account()  # the pump stopped by itself (stall, end of travel)
            self._running = None

    def volumes(self) -> PumpVolumes:
        self._account()
        return PumpVolumes(self._infused_ml, self._withdrawn_ml, "estimated")

    def clear_volumes(self) -> None:
        self._account()
        self._infused_ml = self._withdrawn_ml = 0.0

    def state(self) -> PumpState:
        reply = self.command("")
        return PumpState(reply.prompt, _motion(reply.prompt),
                         self._stalled or reply.prompt is hp.Prompt.STALLED, False)

    def save_settings(self) -> None:
        """`SAV`: settings sent over serial are otherwise lost at power-off."""
        self.command("SAV")


PROTOCOL_SERIAL_DEFAULTS = {"ultra": dict(baudrate=9600, stopbits=1),
                            "model33": dict(baudrate=9600, stopbits=2)}


def open_pump(port, protocol: str = "auto", *, address: int = 0, timeout_s: float = 1.0,
              baudrate: int | None = None, stopbits: float | None = None, bytesize: int = 8,
              parity: str = "N", settle_s: float = 0.03, **pump_options) -> UltraPump | Model33Pump:
    """Open `port` (path, URL or serial object) and return an identified pump.

    `protocol`: `ultra` (alias `elite`), `model33`, or `auto`: ask `ver` and fall back to
    `VER` when the pump does not understand it. The port is closed again on any error.
    """
    protocol = hp.protocol_name(protocol)
    if protocol not in ("auto", *hp.DIALECTS):
        raise DriverError(f"pump protocol must be auto, ultra (alias elite) or model33, "
                          f"not {protocol!r}")
    serial_defaults = PROTOCOL_SERIAL_DEFAULTS["model33" if protocol == "model33" else "ultra"]
    link = SerialLink(port, baudrate=baudrate or serial_defaults["baudrate"],
                      stopbits=stopbits or serial_defaults["stopbits"], bytesize=bytesize,
                      parity=parity, timeout_s=timeout_s, settle_s=settle_s)
    pump: _HarvardPump | None = None
    try:
        kinds = {"ultra": [UltraPump], "model33": [Model33Pump], "auto": [UltraPump, Model33Pump]}
        errors = []
        for kind in kinds[protocol]:
            options = {k: v for k, v in pump_options.items()
                       if k in _OPTIONS[kind]}
            pump = kind(link, address, **options)
            try:
                identity = pump.identify()
            except (PumpCommandError, DeviceLost, ProtocolParseError) as exc:
                errors.append(f"{kind.__name__}: {exc}")
                _OPEN_PUMPS.discard(pump)
                pump = None
                continue
            if protocol == "auto" and kind is UltraPump and identity.model == "unknown" \
                    and identity.text.strip() in ("?", "NA", "OOR"):
                errors.append(f"UltraPump: answered {identity.text!r}")
                _OPEN_PUMPS.discard(pump)
                pump = None
                continue
            return pump
        raise DeviceLost(f"no Harvard pump answered on {link.name}: " + "; ".join(errors))
    except BaseException:
        if pump is not None:
            _OPEN_PUMPS.discard(pump)
        link.close()
        raise


_OPTIONS = {UltraPump: {"condition", "axis", "address_style", "limits", "stop_on_close",
                        "significant_digits"},
            Model33Pump: {"syringe", "address_style", "limits", "stop_on_close",
                          "significant_digits"}}

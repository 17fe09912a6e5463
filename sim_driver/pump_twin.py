"""Serial twins of the Harvard Apparatus pumps: the same bytes as the hardware, driven by the Plant.

`UltraPumpTwin` answers the Ultra/Elite command set (Pump 33 DDS in its Twin or Independent
condition, Pump 11 Elite, PHD ULTRA); `Model33Twin` the old three-letter protocol. Both keep
their drives' state (rates, direction, counters, targets, stall latch) and move the shared
plant: a running drive connected to the plant sets its flow, and the volume counters come
from the plant's `pumped_volume_ml`, so a stall or an empty syringe in the plant is what the
counters and the prompt tell. Serve one with `sim_driver.pty_link.PtyServer`.

Faults on the wire (`WireFaults`, changeable while serving): silence, late replies, garbled
bytes, a `T*` leaking into the first reply line, command echo, a keypad menu that ignores
commands until a bare CR. Unplugging is the PtyServer's.

The Pump 11 Elite (`model="elite"`) answers as its User's Manual (publication 5420-002 Rev C)
says, page by page; the page is named where each form is made (docs/pump.md has the table).
Where the manual and the replies flowchem's Elite11 driver records from a real pump differ
(`ver`, `svolume`), `reply_forms` chooses: `manual` (the default) or `recorded`. Its limits
(diameters, pusher speeds) are the manual's (`muaori_ros.drivers.pump_models`). The Pump 33
DDS and PHD ULTRA share the command set; where no page of theirs was at hand they answer in
the Elite's forms, except for what HARDWARE notes of them (`Range error:` on the 33 DDS, the
PHD ULTRA's five status flags). Their limits and version strings are estimates. Where
pumps differ by model or the manuals are silent, the form is a setting: `status_flags`,
`version_text`, `address0_replies` (a pump at address 0 prefixes nothing, as the manuals say,
or `00:` as some clients expect) and `answers_unaddressed` (a pump on USB answers commands
without its address; the Elite does, manual p. 52). `metrics` says that the pump is
simulated (serial number `SIMULATED`).
"""
from __future__ import annotations

import logging
import random
import re
from dataclasses import dataclass, field

from muaori_ros.drivers import harvard_protocol as hp
from muaori_ros.drivers.pump_models import SIMULATED_MODEL, PumpModelLimits, model_limits

log = logging.getLogger(__name__)

# `ver` answers. The Elite's: the manual's form (p. 55, ` 11 Elite #.#.#`, with its leading
# space) or what a real pump answered flowchem (its driver quotes `11 ELITE I/W Single
# 3.0.4`); same firmware number in both. The other two follow the recorded form with
# estimated words and numbers.
ELITE_FIRMWARE = "3.0.4"
ELITE_VERSIONS = {"manual": f" 11 Elite {ELITE_FIRMWARE}",
                  "recorded": f"11 ELITE I/W Single {ELITE_FIRMWARE}"}
REPLY_FORMS = tuple(ELITE_VERSIONS)
VERSIONS = {"pump33dds": "33 DDS I/W Dual 1.0.5",      # estimate (form of the Elite's record)
            "elite": ELITE_VERSIONS["manual"],
            "phd_ultra": "PHD ULTRA I/W 3.0.4"}       # estimate (form of the Elite's record)
# The manual gives `version`'s form (p. 55), not the RTOS's version: a placeholder.
RTOS_VERSION = "0.0.0"
FAMILIES = {"pump33dds": "Pump 33 DDS", "elite": "Pump 11", "phd_ultra": "PHD ULTRA"}
# Flag count of the `status` answer by model: the PHD ULTRA manual documents five, the Elite
# manual six (p. 58); the 33 DDS is given the Legato manuals' six (estimate, no page found).
STATUS_FLAGS = {"pump33dds": 6, "elite": 6, "phd_ultra": 5}
ADDRESS0_REPLIES = ("bare", "prefixed")
BAUD_RATES = (9600, 19200, 38400, 57600, 115200, 128000, 230400, 256000, 460800, 921600)  # p. 53


@dataclass
class WireFaults:
    """What goes wrong between the pump and the PC; every field may change while serving."""

    silent: bool = False          # no reply at all (wrong address, baud, cable)
    reply_delay_s: float = 0.0    # late reply
    garble_replies: int = 0       # the next N replies carry a corrupted byte
    leak_target_prompt: int = 0   # the next N replies start with a leaked `T*`
    truncate_replies: int = 0     # the next N replies stop before their prompt
    echo: bool = False            # echo each command line before the reply
    in_menu: bool = False         # keypad menu open: ignore commands until a bare CR
    seed: int = 0
    rng: random.Random = field(default_factory=random.Random, repr=False)

    def __post_init__(self):
        self.rng.seed(self.seed)


@dataclass
class Drive:
    """One syringe drive: settings, motion and counters (mL, mL/min, mm, s)."""

    limits: PumpModelLimits = field(default_factory=lambda: model_limits(SIMULATED_MODEL))
    diameter_mm: float = 14.57
    syringe_ml: float = 10.0
    force_percent: int = 50
    infuse_ml_min: float = 1.0
    withdraw_ml_min: float = 1.0
    running: str | None = None    # "infuse" | "withdraw"
    last_direction: str = "infuse"
    infused_ml: float = 0.0
    withdrawn_ml: float = 0.0
    infused_s: float = 0.0        # time run in each direction (itime, wtime)
    withdrawn_s: float = 0.0
    target_ml: float | None = None
    target_s: float | None = None
    target_reached: bool = False
    stalled: bool = False

    def rate_range_ml_min(self) -> tuple[float, float]:
        return self.limits.rate_range_ml_min(self.diameter_mm)

    def flow_ml_min(self) -> float:
        if self.running == "infuse":
            return self.infuse_ml_min
        if self.running == "withdraw":
            return -self.withdraw_ml_min
        return 0.0

    def counters(self, direction: str) -> tuple[float, float]:
        """(volume mL, time s) in a direction."""
        if direction == "infuse":
            return self.infused_ml, self.infused_s
        return self.withdrawn_ml, self.withdrawn_s


class _Reject(Exception):
    """A command the pump answers with one of its error forms."""

    def __init__(self, kind: str, argument: str = "", reason: str = ""):
        super().__init__(kind)
        self.kind, self.argument, self.reason = kind, argument, reason


class _PumpTwinBase:
    """Line assembly, faults, plant coupling; subclasses answer commands."""

    # Ultra pumps: a bare CR re-opens the link after the screen was touched. The Model 33
    # ignores the port until someone leaves its keypad menu.
    cr_leaves_menu = True

    def __init__(self, backend, address: int = 0, faults: WireFaults | None = None,
                 drives=("a",), plant_drives=("a",), limits: PumpModelLimits | None = None):
        self.backend, self.address = backend, address
        self.faults = faults or WireFaults()
        limits = limits or model_limits(SIMULATED_MODEL)
        self.drives = {name: Drive(limits) for name in drives}
        self.plant_drives = tuple(plant_drives)
        self.echo = False             # the pump's own echo setting (Ultra `echo on`)
        self.poll_mode = False        # an XON follows every prompt; no unprompted prompts
        self._line = bytearray()
        self._outbox: list[tuple[float, bytes]] = []
        self._last_volume = None
        self._last_sync = None
        self.commands_seen: list[str] = []
        self.rejected: list[tuple[str, str, str]] = []  # (command, error kind, reason)

    # ------------------------------------------------------------- PtyServer device
    def feed(self, data: bytes, now: float) -> None:
        for byte in data:
            if byte == 0x0D:  # CR ends a command
                # Line noise becomes '?' so that an error reply quoting it stays printable ASCII.
                line = "".join(chr(b) if 0x20 <= b <= 0x7E else "?" for b in self._line)
                self._line.clear()
                self._receive(line, now)
            elif byte != 0x0A and len(self._line) < 256:
                self._line.append(byte)

    def tick(self, now: float) -> bytes:
        self._sync(now)
        due = [item for item in self._outbox if item[0] <= now]
        self._outbox = [item for item in self._outbox if item[0] > now]
        return b"".join(data for _, data in due)

    def _send(self, data: bytes, now: float) -> None:
        self._outbox.append((now + max(0.0, self.faults.reply_delay_s), data))

    # ------------------------------------------------------------- plant coupling
    def _sync(self, now: float) -> None:
        with self.backend.lock:
            plant = self.backend.sync(now)
            volume, plant_t = plant.pumped_volume_ml, plant.t_s
            if self._last_volume is None:
                self._last_volume, self._last_sync = volume, plant_t
                return
            moved, self._last_volume = volume - self._last_volume, volume
            elapsed, self._last_sync = plant_t - self._last_sync, plant_t  # plant seconds
            for name, drive in self.drives.items():
                if not drive.running:
                    continue
                if name in self.plant_drives:
                    step = abs(moved)
                else:  # a drive whose syringe is not plumbed in moves freely
                    step = abs(drive.flow_ml_min()) * elapsed / 60.0
                if drive.running == "infuse":
                    drive.infused_ml += step
                    drive.infused_s += elapsed
                else:
                    drive.withdrawn_ml += step
                    drive.withdrawn_s += elapsed
                volume_done, time_done = drive.counters(drive.running)
                if name in self.plant_drives and plant.stalled:
                    drive.stalled = True
                    self._halt(drive, now)
                    log.info("twin pump: drive %s stalled", name)
                elif (drive.target_ml is not None and volume_done >= drive.target_ml) or \
                        (drive.target_s is not None and time_done >= drive.target_s):
                    drive.target_reached = True
                    self._halt(drive, now)
                    self._announce_target(now)

    def _halt(self, drive: Drive, now: float) -> None:
        drive.running = None
        self._apply_flow(now)

    def _apply_flow(self, now: float) -> None:
        flow = sum(d.flow_ml_min() for n, d in self.drives.items() if n in self.plant_drives)
        self.backend.set_flow(flow, now)

    def _announce_target(self, now: float) -> None:
        """The Ultra pumps announce a reached target unprompted (the source of `T*` leaks)."""

    # ------------------------------------------------------------- command lines
    def _receive(self, line: str, now: float) -> None:
        faults = self.faults
        body = self._addressed(line)
        if body is None:
            return
        self.commands_seen.append(body)
        if faults.in_menu:
            if body.strip() or not self.cr_leaves_menu:
                return
            faults.in_menu = False
        if faults.silent:
            return
        self._sync(now)
        echo = faults.echo or self.echo   # the echo state before this command changes it
        try:
            lines = self.answer(body.strip(), now)
            error = None
        except _Reject as reject:
            lines, error = [], reject
            self.rejected.append((body, reject.kind, reject.reason))
        reply = self.frame(lines, error)
        if faults.leak_target_prompt > 0:
            faults.leak_target_prompt -= 1
            reply = self.leak(reply)
        if echo:
            reply = line.encode("ascii", "replace") + b"\r" + reply
        if faults.truncate_replies > 0:
            faults.truncate_replies -= 1
            reply = reply[: max(1, len(reply) - 3)].rstrip(b":<>*T") or b"\n"
        if faults.garble_replies > 0:
            faults.garble_replies -= 1
            reply = self._garble(reply)
        self._send(reply, now)

    def _garble(self, reply: bytes) -> bytes:
        data = bytearray(reply)
        position = self.faults.rng.randrange(len(data))
        data[position] = 0x80 | self.faults.rng.randrange(0x80)  # a high bit set on the wire
        return bytes(data)

    def _addressed(self, line: str) -> str | None:
        match = re.fullmatch(r"(\d{1,2}):?(.*)", line, re.S)
        if match and not (match.group(2)[:1].isdigit()):
            if int(match.group(1)) != self.address:
                return None  # another pump on the daisy chain
            return match.group(2)
        return line if self.address == 0 or self.answers_unaddressed else None

    # Whether a pump at address 0 prefixes its replies (`00:`); bare by default, as the
    # manuals say only nonzero addresses prefix reply lines.
    address0_prefixed = False
    # Whether a pump at a nonzero address also answers commands without an address (on its
    # USB port the address need not be given: Elite manual p. 52, Legato 200 manual).
    answers_unaddressed = False

    def _prefix(self) -> str:
        return f"{self.address:02d}" if self.address or self.address0_prefixed else ""

    def prompt(self) -> str:
        drives = list(self.drives.values())
        if any(d.stalled for d in drives):
            return "*"
        if any(d.running == "infuse" for d in drives):
            return ">"
        if any(d.running == "withdraw" for d in drives):
            return "<"
        return ":"

    # subclasses
    def answer(self, body: str, now: float) -> list[str]:
        raise NotImplementedError

    def frame(self, lines: list[str], error: _Reject | None) -> bytes:
        raise NotImplementedError

    def leak(self, reply: bytes) -> bytes:
        return reply


def _quantity(text: str) -> hp.Quantity:
    try:
        return hp.parse_quantity(text)
    except hp.ProtocolParseError:
        raise _Reject("argument", text, "Invalid number") from None


def _show_volume(ml: float) -> str:
    if ml < 1.0:
        return f"{hp.format_number(ml * 1e3)} ul"
    return f"{hp.format_number(ml)} ml"


def _show_rate(ml_min: float, rounding: str = "nearest") -> str:
    number, unit = hp.format_rate(ml_min, rounding=rounding)
    return f"{number} {unit}"


def _show_seconds(seconds: float) -> str:
    return f"{hp.format_number(seconds, 7)} seconds"


def _seconds_arg(text: str) -> float:
    """A time argument: seconds, or hh:mm:ss."""
    parts = text.split(":")
    try:
        if len(parts) == 3:
            hours, minutes, seconds = (float(p) for p in parts)
            return hours * 3600.0 + minutes * 60.0 + seconds
        return float(_quantity(text.rstrip("s")).value)
    except ValueError:
        raise _Reject("argument", text, "Invalid time") from None


class UltraPumpTwin(_PumpTwinBase):
    """Ultra/Elite command set. `model`: pump33dds, elite or phd_ultra. Only the Pump 33 DDS
    has two drives and the `independent` condition; in it every command takes `a`, `b` or
    `ab`, and queries answer one `A: value` line per axis. Pages cited are the Pump 11 Elite
    User's Manual's (5420-002 Rev C)."""

    # The command set of pp. 53-58 that the twin simulates (no Methods, ramps, date, syringe
    # table, footswitch or backlight: those answer `Command error`, see docs/pump.md).
    COMMANDS = ("ver", "version", "metrics", "address", "baud", "echo", "poll", "force",
                "nvram", "status", "input", "output",
                "irun", "wrun", "rrun", "run", "stop", "stp",
                "diameter", "svolume", "irate", "wrate", "crate", "iramp", "wramp",
                "ivolume", "wvolume", "tvolume", "cvolume", "civolume", "cwvolume", "ctvolume",
                "itime", "wtime", "ttime", "ctime", "citime", "cwtime", "cttime")

    # What each clear command sets back (pp. 56-57); a cleared target is no longer reached.
    CLEARS = {"cvolume": {"infused_ml": 0.0, "withdrawn_ml": 0.0}, "civolume": {"infused_ml": 0.0},
              "cwvolume": {"withdrawn_ml": 0.0},
              "ctvolume": {"target_ml": None, "target_reached": False},
              "ctime": {"infused_s": 0.0, "withdrawn_s": 0.0}, "citime": {"infused_s": 0.0},
              "cwtime": {"withdrawn_s": 0.0},
              "cttime": {"target_s": None, "target_reached": False}}

    def __init__(self, backend, *, model: str = SIMULATED_MODEL, condition: str = "twin",
                 address: int = 0, faults: WireFaults | None = None, plant_drives=("a",),
                 quick_start: bool = True, poll_mode: bool = False,
                 status_flags: int | None = None, version_text: str | None = None,
                 address0_replies: str = "bare", answers_unaddressed: bool | None = None,
                 reply_forms: str = "manual"):
        if model not in VERSIONS:
            raise ValueError(f"model must be one of {sorted(VERSIONS)}")
        if status_flags not in (None, *hp.STATUS_TIME_S):
            raise ValueError(f"status_flags must be 5 (PHD ULTRA form) or 6 (Legato and Elite "
                             f"form), not {status_flags!r}")
        if address0_replies not in ADDRESS0_REPLIES:
            raise ValueError(f"address0_replies must be one of {ADDRESS0_REPLIES}")
        if reply_forms not in REPLY_FORMS:
            raise ValueError(f"reply_forms must be one of {REPLY_FORMS}, not {reply_forms!r}")
        if version_text is not None and (not version_text.strip() or any(
                not 0x20 <= ord(c) <= 0x7E for c in version_text)):
            raise ValueError(f"version_text must be printable ASCII, not {version_text!r}")
        if condition not in ("twin", "independent") or (condition == "independent"
                                                         and model != "pump33dds"):
            raise ValueError(f"condition {condition!r} not available on {model}")
        drives = ("a", "b") if model == "pump33dds" else ("a",)
        super().__init__(backend, address, faults, drives, plant_drives, model_limits(model))
        self.model, self.condition, self.quick_start = model, condition, quick_start
        self.limits = model_limits(model)
        self.elite = model == "elite"
        self.poll_mode = poll_mode
        self.status_flags = status_flags or STATUS_FLAGS[model]
        self.status_clock_s = hp.status_clock_s(model, self.status_flags)
        self.reply_forms = reply_forms
        self.version_text = version_text or (ELITE_VERSIONS[reply_forms] if self.elite
                                             else VERSIONS[model])
        self.address0_prefixed = address0_replies == "prefixed"
        # The Elite on USB answers unaddressed commands (p. 52); the others by setting.
        self.answers_unaddressed = self.elite if answers_unaddressed is None else answers_unaddressed
        # An argument out of range: `Argument error` on the Elite (p. 53), `Range error` on
        # the 33 DDS (HARDWARE notes); the PHD ULTRA is given the Elite's form.
        self.range_error = "range" if model == "pump33dds" else "argument"
        self.baud = 115200
        self.output_high = False

    def _resolve(self, word: str) -> str:
        """A command word, whole or cut to four letters or more (p. 52)."""
        word = word.lower()
        if word in self.COMMANDS:
            return word
        matches = {c for c in self.COMMANDS if len(word) >= 4 and c.startswith(word)}
        if len(matches) == 1:
            return matches.pop()
        raise _Reject("command", "", "Unknown command")

    def _selected(self, args: list[str]) -> tuple[list[str], list[str]]:
        """(drive names, remaining args) by the condition's axis rules."""
        if self.condition == "independent":
            if not args or args[0].lower() not in ("a", "b", "ab"):
                raise _Reject("argument", args[0] if args else "", "Axis a, b or ab required")
            return list(args[0].lower()), args[1:]
        if args and args[0].lower() in ("a", "b", "ab"):
            raise _Reject("argument", args[0], "No axis in this condition")
        return list(self.drives), args

    def _per_drive(self, names: list[str], show) -> list[str]:
        if self.condition == "independent":
            return [f"{n.upper()}: {show(self.drives[n])}" for n in names]
        return [show(self.drives[names[0]])]

    def _out_of_range(self, argument: str) -> _Reject:
        return _Reject(self.range_error, argument, "Out of range")

    def answer(self, body: str, now: float) -> list[str]:
        if body.startswith("@"):  # fast-rate prefix (p. 52): accepted, no screen update
            body = body[1:]
        if not body:
            return []
        words = body.split()
        verb, args = self._resolve(words[0]), words[1:]
        system = getattr(self, f"_system_{verb}", None)
        if system is not None:
            return system(args, now)
        names, args = self._selected(args)
        drives = [self.drives[n] for n in names]
        if verb in self.CLEARS:
            for d in drives:
                for attribute, value in self.CLEARS[verb].items():
                    setattr(d, attribute, value)
            return []
        handler = getattr(self, f"_do_{verb}")
        return handler(names, drives, args, now)

    # ------------------------------------------------------------- system commands (pp. 53-55, 58)
    def _system_ver(self, args, now):
        return [self.version_text]

    def _system_version(self, args, now):
        firmware = hp.parse_identity([self.version_text]).firmware or ELITE_FIRMWARE
        return [f"Firmware:     v{firmware}",
                f"RTOS:       FreeRTOS v{RTOS_VERSION} (http://www.freertos.org)",
                f"Pump address: {self.address}"]

    def _system_metrics(self, args, now):
        return self._metrics()

    def _system_nvram(self, args, now):    # `nvram off` (p. 52): no rate writes to memory
        return []

    def _system_address(self, args, now):
        if not args:
            return [f"Pump address is {self.address}"]
        value = self._integer(args[0], 0, 99)
        self.address = value   # the reply already comes from the new address
        return []

    def _system_baud(self, args, now):
        if not args:
            return [f"{self.baud} baud"]
        if not args[0].isdigit() or int(args[0]) not in BAUD_RATES:
            raise _Reject("argument", args[0], "Invalid baud rate")
        self.baud = int(args[0])   # a pseudo-terminal has no baud rate to change
        return []

    def _system_echo(self, args, now):
        return self._on_off("echo", "Echo is", args)

    def _system_poll(self, args, now):
        return self._on_off("poll_mode", "Polling mode is", args)

    def _on_off(self, attribute: str, words: str, args) -> list[str]:
        if not args:
            return [f"{words} {'ON' if getattr(self, attribute) else 'OFF'}"]
        if args[0].lower() not in ("on", "off"):
            raise _Reject("argument", args[0], "Expected on or off")
        setattr(self, attribute, args[0].lower() == "on")
        return []

    def _system_status(self, args, now):
        return self._per_drive(list(self.drives)[:1] if self.condition == "twin"
                               else list(self.drives), self._status)

    def _system_input(self, args, now):     # p. 58: no trigger is wired to the twin
        return ["The trigger input is low."]

    def _system_output(self, args, now):    # p. 58: `output 1 high|low`
        if len(args) != 2 or args[0] != "1" or args[1].lower() not in ("high", "low"):
            raise _Reject("argument", " ".join(args[:2]), "Expected output 1 high|low")
        self.output_high = args[1].lower() == "high"
        return []

    def _integer(self, text: str, low: int, high: int) -> int:
        value = _quantity(text).value
        if value != int(value) or not low <= value <= high:
            raise self._out_of_range(text)
        return int(value)

    def _status(self, drive: Drive) -> str:
        """p. 58: rate (fL/s), time (clock cycles), volume (fL), flags, all for the current
        direction."""
        direction = drive.running or drive.last_direction
        volume, elapsed = drive.counters(direction)
        return hp.encode_status(abs(drive.flow_ml_min()), elapsed, volume, direction,
                                drive.running is not None, drive.stalled, drive.target_reached,
                                self.status_flags, self.status_clock_s)

    def _metrics(self) -> list[str]:
        """`metrics`: one `label value` line each. The Elite manual defers the answer to
        another document (p. 54); the layout and the Elite's rows are a real pump's answer as
        flowchem's driver quotes it, its mechanics those of pump_models."""
        words = self.version_text.split()
        type_string = " ".join(words[:-1]) if len(words) > 1 else self.version_text
        withdraws = "I/W" in self.version_text.upper().split()
        limits = self.limits
        if self.elite:
            type_string = ELITE_VERSIONS["recorded"].rsplit(" ", 1)[0]
            rows = [("Pump type", FAMILIES[self.model]), ("Pump type string", type_string),
                    ("Serial number", "SIMULATED"), ("Steps per rev", "400"),
                    ("Gear ratio", "1:1"), ("Pulley ratio", "2.4:1"),
                    ("Lead screw", "24 threads per inch"),
                    ("Microstepping", "16 microsteps per step"),
                    ("Low speed limit", "27 seconds"), ("High speed limit", "26 microseconds"),
                    ("Min syringe size", f"{hp.format_number(limits.diameter_mm[0])} mm"),
                    ("Max syringe size", f"{hp.format_number(limits.diameter_mm[1])} mm"),
                    ("Direction", "Infuse/withdraw"), ("Programmable", "Yes"),
                    ("Limit switches", "No"), ("Command set", "None")]
        else:
            rows = [("Pump type", FAMILIES[self.model]), ("Pump type string", type_string),
                    ("Serial number", "SIMULATED"),
                    ("Min syringe size", f"{hp.format_number(limits.diameter_mm[0])} mm"),
                    ("Max syringe size", f"{hp.format_number(limits.diameter_mm[1])} mm"),
                    ("Direction", "Infuse/withdraw" if withdraws else "Infuse only"),
                    ("Limit switches", "No"), ("Command set", "Ultra")]
        return [f"{label:<19}{value}" for label, value in rows]

    def _need_quick_start(self) -> None:
        if not self.quick_start:
            raise _Reject("command", "", "Not on Quick Start screen")

    def _running_check(self, drives) -> None:
        if any(d.running for d in drives):
            raise _Reject("command", "", "Pump running")

    # ------------------------------------------------------------- syringe (pp. 54-56)
    def _show_diameter(self, drive: Drive) -> str:
        if self.elite:      # p. 55: `#.#### mm`
            return f"{drive.diameter_mm:.4f} mm"
        return f"{hp.format_number(drive.diameter_mm)} mm"

    def _show_syringe(self, drive: Drive) -> str:
        if self.elite and self.reply_forms == "manual":     # p. 56: `#.#### ul` or `#.#### ml`
            ml = drive.syringe_ml
            return f"{ml * 1e3:.4f} ul" if ml < 1.0 else f"{ml:.4f} ml"
        return _show_volume(drive.syringe_ml)    # as recorded: `10 ml`

    def _do_diameter(self, names, drives, args, now):
        if not args:
            return self._per_drive(names, self._show_diameter)
        self._need_quick_start()
        self._running_check(drives)
        value = _quantity(args[0]).value
        low, high = self.limits.diameter_mm
        if not low <= value <= high:
            raise self._out_of_range(args[0])
        for d in drives:
            d.diameter_mm = value
        return []

    def _do_svolume(self, names, drives, args, now):
        if not args:
            return self._per_drive(names, self._show_syringe)
        self._need_quick_start()
        value_ml = self._volume_arg(args)
        if not 0 < value_ml <= 1000:
            raise self._out_of_range(args[0])
        for d in drives:
            d.syringe_ml = value_ml
        return []

    def _volume_arg(self, args) -> float:
        try:
            return hp.volume_to_ml(_quantity(" ".join(args)))
        except hp.ProtocolParseError:
            raise _Reject("argument", args[-1], "Invalid units") from None

    def _do_force(self, names, drives, args, now):
        if not args:
            return self._per_drive(names, lambda d: f"{d.force_percent}%")
        self._need_quick_start()
        value = _quantity(args[0].rstrip("%")).value
        low, high = self.limits.force_percent
        if not low <= value <= high:
            raise self._out_of_range(args[0])
        for d in drives:
            d.force_percent = int(value)
        return []

    # ------------------------------------------------------------- rates (pp. 55-56)
    def _rate(self, names, drives, args, now, attribute):
        if not args:
            return self._per_drive(names, lambda d: _show_rate(getattr(d, attribute)))
        word = args[0].lower()
        if word == "lim":
            # Shown inward (lower limit up, upper down): a shown limit can be set back.
            return self._per_drive(names, lambda d: "{} to {}".format(
                _show_rate(d.rate_range_ml_min()[0], "up"),
                _show_rate(d.rate_range_ml_min()[1], "down")))
        self._need_quick_start()
        if word in ("max", "min") and len(args) == 1:   # p. 56
            for d in drives:
                setattr(d, attribute, d.rate_range_ml_min()[word == "max"])
            self._apply_flow(now)
            return []
        if len(args) != 2:   # a missing argument is not named (p. 53)
            raise _Reject("argument", "" if len(args) < 2 else " ".join(args),
                          "Rate and units required")
        try:
            value = hp.rate_to_ml_min(_quantity(" ".join(args)))
        except hp.ProtocolParseError:
            raise _Reject("argument", args[1], "Invalid units") from None
        for d in drives:
            low, high = d.rate_range_ml_min()
            if not low <= value <= high:
                raise self._out_of_range(args[0])
        for d in drives:
            setattr(d, attribute, value)
        self._apply_flow(now)  # a rate change while running takes effect at once
        return []

    def _do_irate(self, names, drives, args, now):
        return self._rate(names, drives, args, now, "infuse_ml_min")

    def _do_wrate(self, names, drives, args, now):
        return self._rate(names, drives, args, now, "withdraw_ml_min")

    def _do_crate(self, names, drives, args, now):
        """The rate the motor runs at now, with its direction (meaningful while running)."""
        def show(d: Drive) -> str:
            if d.running == "infuse":
                return f"Infusing at {_show_rate(d.infuse_ml_min)}"
            if d.running == "withdraw":
                return f"Withdrawing at {_show_rate(d.withdraw_ml_min)}"
            return "0 ml/min"
        return self._per_drive(names, show)

    def _ramp(self, names, drives, args, now):
        if not args:
            return self._per_drive(names, lambda d: "Ramp not set up.")
        raise _Reject("command", "", "Ramps are not simulated")

    _do_iramp = _do_wramp = _ramp

    # ------------------------------------------------------------- running (p. 55)
    def _run(self, drives, direction, now):
        if any(d.stalled for d in drives):
            # The pump's state keeps the command from executing (p. 53): a Command error.
            raise _Reject("command", "", "Pump stalled")
        for d in drives:
            d.running, d.last_direction, d.target_reached = direction, direction, False
        self._apply_flow(now)
        return []

    def _do_irun(self, names, drives, args, now):
        return self._run(drives, "infuse", now)

    def _do_wrun(self, names, drives, args, now):
        return self._run(drives, "withdraw", now)

    def _do_rrun(self, names, drives, args, now):       # the opposite of the last direction
        last = drives[0].running or drives[0].last_direction
        return self._run(drives, "withdraw" if last == "infuse" else "infuse", now)

    def _do_run(self, names, drives, args, now):        # the run key: the last direction
        if any(d.running for d in drives):
            return []
        return self._run(drives, drives[0].last_direction, now)

    def _do_stop(self, names, drives, args, now):
        for d in drives:
            d.running, d.stalled = None, False
        self._apply_flow(now)
        return []

    _do_stp = _do_stop

    # ------------------------------------------------------------- volumes (pp. 56-57)
    def _do_ivolume(self, names, drives, args, now):
        return self._per_drive(names, lambda d: _show_volume(d.infused_ml))

    def _do_wvolume(self, names, drives, args, now):
        return self._per_drive(names, lambda d: _show_volume(d.withdrawn_ml))

    def _do_tvolume(self, names, drives, args, now):
        if not args:   # p. 57 puts a space before the volume
            return self._per_drive(names, lambda d: "Target volume not set" if d.target_ml is None
                                   else (" " if self.elite else "") + _show_volume(d.target_ml))
        value_ml = self._volume_arg(args)
        if not 0 < value_ml <= 1000:
            raise self._out_of_range(args[0])
        for d in drives:
            d.target_ml = value_ml
        return []

    # ------------------------------------------------------------- times (p. 57)
    def _do_itime(self, names, drives, args, now):
        return self._per_drive(names, lambda d: _show_seconds(d.infused_s))

    def _do_wtime(self, names, drives, args, now):
        return self._per_drive(names, lambda d: _show_seconds(d.withdrawn_s))

    def _do_ttime(self, names, drives, args, now):
        if not args:
            return self._per_drive(names, lambda d: "Target time not set" if d.target_s is None
                                   else _show_seconds(d.target_s))
        value_s = _seconds_arg(args[0])
        if not value_s > 0:
            raise self._out_of_range(args[0])
        for d in drives:
            d.target_s = value_s
        return []

    # ------------------------------------------------------------- framing (pp. 52-53)
    def prompt(self) -> str:
        base = super().prompt()
        if base == ":" and any(d.target_reached for d in self.drives.values()):
            return "T*"
        return base

    def frame(self, lines: list[str], error: _Reject | None) -> bytes:
        prefix = self._prefix()
        line_prefix = f"{prefix}:" if prefix else ""
        if error is not None:
            argument = f" {error.argument}" if error.argument else ""
            head = {"command": "Command error:", "argument": f"Argument error:{argument}",
                    "range": f"Range error:{argument}"}[error.kind]
            lines = [head, f"   {error.reason}"]
        body = "".join(f"\n{line_prefix}{line}\r" for line in lines)
        xon = "\x11" if self.poll_mode else ""
        return f"{body}\n{prefix}{self.prompt()}{xon}".encode("ascii")

    def leak(self, reply: bytes) -> bytes:
        # A T* glued to the first reply line, as public drivers report; a reply without
        # text lines gets it as a line of its own.
        if reply.count(b"\n") > 1:
            return b"\nT*" + reply[1:]
        return b"\nT*" + reply

    def _announce_target(self, now: float) -> None:
        # In poll mode prompts not asked for by a command are held back (p. 54).
        if not self.poll_mode:
            self._send(f"\n{self._prefix()}T*".encode("ascii"), now)


class Model33Twin(_PumpTwinBase):
    """The old Model 33 Twin: upper-case three-letter commands, `?` `NA` `OOR` errors, one
    rate per syringe (A, B; both in parallel mode), direction by `DIR`. Syringe A is plumbed
    into the plant."""

    cr_leaves_menu = False

    def __init__(self, backend, *, address: int = 0, faults: WireFaults | None = None,
                 plant_drives=("a",)):
        super().__init__(backend, address, faults, ("a", "b"), plant_drives,
                         model_limits("model33"))
        self.direction = "INF"
        self.mode = "CON"
        self.parallel = True
        self.saved = False

    def _targets(self, args: list[str]) -> tuple[list[str], list[str]]:
        if args and args[0] in ("A", "B"):
            return [args[0].lower()], args[1:]
        return (["a", "b"] if self.parallel else ["a"]), args

    def answer(self, body: str, now: float) -> list[str]:
        if not body:
            return []
        words = body.split()
        verb, args = words[0], words[1:]
        running = any(d.running for d in self.drives.values())
        if verb == "VER" and not args:
            return ["33V2.0"]
        if verb == "RUN" and not args:
            if any(d.stalled for d in self.drives.values()):
                return []
            names = ["a", "b"] if self.parallel else ["a"]
            run = "infuse" if self.direction == "INF" else "withdraw"
            for n in names:
                self.drives[n].running = run
            self._apply_flow(now)
            return []
        if verb == "STP" and not args:
            for d in self.drives.values():
                d.running, d.stalled = None, False
            self._apply_flow(now)
            return []
        if verb == "RAT":
            names, rest = self._targets(args)
            if not rest:
                d = self.drives[names[0]]
                return [f"{hp.format_number(d.infuse_ml_min * 1e3, 4)} UM"]
            if len(rest) != 2 or rest[1] not in hp.MODEL33_RATE_UNITS:
                raise _Reject("syntax")
            try:
                value = float(rest[0]) * hp.MODEL33_RATE_UNITS[rest[1]]
            except ValueError:
                raise _Reject("syntax") from None
            for n in names:
                low, high = self.drives[n].rate_range_ml_min()
                if not low <= value <= high:
                    raise _Reject("out_of_range")
            for n in names:
                self.drives[n].infuse_ml_min = self.drives[n].withdraw_ml_min = value
            self._apply_flow(now)
            return []
        if verb == "DIA":
            names, rest = self._targets(args)
            if not rest:
                return [hp.format_number(self.drives[names[0]].diameter_mm, 4)]
            if running:
                raise _Reject("not_now")
            try:
                value = float(rest[0])
            except ValueError:
                raise _Reject("syntax") from None
            low, high = model_limits("model33").diameter_mm
            if not low <= value <= high:
                raise _Reject("out_of_range")
            for n in names:
                self.drives[n].diameter_mm = value
            return []
        if verb == "DIR":
            if not args:
                return [self.direction]
            if args[0] not in ("INF", "REF", "REV") or len(args) != 1:
                raise _Reject("syntax")
            if running:
                raise _Reject("not_now")
            if args[0] == "REV":
                self.direction = "REF" if self.direction == "INF" else "INF"
            else:
                self.direction = args[0]
            return []
        if verb == "MOD":
            if not args:
                return [self.mode]
            if args[0] not in ("AUT", "PRO", "CON"):
                raise _Reject("syntax")
            self.mode = args[0]
            return []
        if verb == "PAR":
            if not args:
                return ["ON" if self.parallel else "OFF"]
            if args[0] not in ("ON", "OFF"):
                raise _Reject("syntax")
            self.parallel = args[0] == "ON"
            return []
        if verb == "SAV" and not args:
            self.saved = True
            return []
        raise _Reject("syntax")

    def frame(self, lines: list[str], error: _Reject | None) -> bytes:
        if error is not None:
            lines = [{"syntax": "?", "not_now": "NA", "out_of_range": "OOR"}[error.kind]]
        body = "".join(f"\r\n{line}" for line in lines)
        return f"{body}\r\n{self._prefix()}{self.prompt()}".encode("ascii")

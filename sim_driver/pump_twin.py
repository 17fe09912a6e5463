"""Serial twins of the Harvard Apparatus pumps: the same bytes as the hardware, driven by the Plant.

`UltraPumpTwin` answers the Ultra/Elite command set (Pump 33 DDS in its Twin or Independent
condition, Pump 11 Elite, PHD ULTRA); `Model33Twin` the old three-letter protocol. Both keep
their drives' state (rates, direction, counters, target, stall latch) and move the shared
plant: a running drive connected to the plant sets its flow, and the volume counters come
from the plant's `pumped_volume_ml`, so a stall or an empty syringe in the plant is what the
counters and the prompt tell. Serve one with `sim_driver.pty_link.PtyServer`.

Faults on the wire (`WireFaults`, changeable while serving): silence, late replies, garbled
bytes, a `T*` leaking into the first reply line, command echo, a keypad menu that ignores
commands until a bare CR. Unplugging is the PtyServer's.

Reply forms follow the manuals where they were found (see HARDWARE.md): `ver` in the fixed
form real pumps print (`11 ELITE I/W Single 3.0.4`), `status` with the five flags of the PHD
ULTRA manual or the six of the Legato manuals, `irate lim` with its upper limit rounded down
and its lower limit rounded up (a client that sets a shown limit stays in range), `metrics`
and `crate` as public drivers read them. Where pumps differ by model or the manuals are
silent, the form is a setting: `status_flags`, `version_text`, `address0_replies` (a pump at
address 0 prefixes nothing, as the Legato manuals say, or `00:` as some clients expect) and
`answers_unaddressed` (a pump on USB answers commands without its address). Numbers the
manuals do not give here (linear speed limits, the 33 DDS and PHD ULTRA version strings) are
estimates and say so; `metrics` says that the pump is simulated (serial number `SIMULATED`).
"""
from __future__ import annotations

import logging
import math
import random
import re
from dataclasses import dataclass, field

from muaori_ros.drivers import harvard_protocol as hp

log = logging.getLogger(__name__)

# Estimates (no manual page at hand): plunger linear speed limits of a Pump 33 DDS class drive.
MAX_SPEED_MM_MIN = 160.0
MIN_SPEED_MM_MIN = 1.0e-4

# `ver` answers: family, `I/W` (infuse/withdraw), drive count, firmware. The Elite's is the form
# real Pump 11 Elites print; the other two follow that form with estimated words and numbers.
VERSIONS = {"pump33dds": "33 DDS I/W Dual 1.0.5",      # estimate (form of the Elite's)
            "elite": "11 ELITE I/W Single 3.0.4",     # as real pumps answer
            "phd_ultra": "PHD ULTRA I/W 3.0.4"}       # estimate (form of the Elite's)
FAMILIES = {"pump33dds": "Pump 33 DDS", "elite": "Pump 11", "phd_ultra": "PHD ULTRA"}
# Flag count of the `status` answer by model: the PHD ULTRA manual documents five; the Elite
# and the 33 DDS are given the Legato manuals' six (same command set; estimate, no page found).
STATUS_FLAGS = {"pump33dds": 6, "elite": 6, "phd_ultra": 5}
ADDRESS0_REPLIES = ("bare", "prefixed")
DIAMETER_RANGE_MM = (0.1, 50.0)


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
    """One syringe drive: settings, motion and counters (mL, mL/min, mm)."""

    diameter_mm: float = 14.57
    syringe_ml: float = 10.0
    force_percent: int = 50
    infuse_ml_min: float = 1.0
    withdraw_ml_min: float = 1.0
    running: str | None = None    # "infuse" | "withdraw"
    infused_ml: float = 0.0
    withdrawn_ml: float = 0.0
    target_ml: float | None = None
    target_reached: bool = False
    stalled: bool = False
    run_time_s: float = 0.0

    def rate_range_ml_min(self) -> tuple[float, float]:
        area_mm2 = math.pi * self.diameter_mm ** 2 / 4.0
        return area_mm2 * MIN_SPEED_MM_MIN * 1e-3, area_mm2 * MAX_SPEED_MM_MIN * 1e-3

    def flow_ml_min(self) -> float:
        if self.running == "infuse":
            return self.infuse_ml_min
        if self.running == "withdraw":
            return -self.withdraw_ml_min
        return 0.0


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
                 drives=("a",), plant_drives=("a",)):
        self.backend, self.address = backend, address
        self.faults = faults or WireFaults()
        self.drives = {name: Drive() for name in drives}
        self.plant_drives = tuple(plant_drives)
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
                drive.run_time_s += elapsed
                if name in self.plant_drives:
                    step = abs(moved)
                else:  # a drive whose syringe is not plumbed in moves freely
                    step = abs(drive.flow_ml_min()) * elapsed / 60.0
                if drive.running == "infuse":
                    drive.infused_ml += step
                else:
                    drive.withdrawn_ml += step
                if name in self.plant_drives and plant.stalled:
                    drive.stalled = True
                    self._halt(drive, now)
                    log.info("twin pump: drive %s stalled", name)
                elif drive.target_ml is not None and self._counter(drive) >= drive.target_ml:
                    drive.target_reached = True
                    self._halt(drive, now)
                    self._announce_target(now)

    @staticmethod
    def _counter(drive: Drive) -> float:
        return drive.infused_ml if drive.running == "infuse" else drive.withdrawn_ml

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
        if faults.echo:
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
    # Legato manuals say only nonzero addresses prefix reply lines.
    address0_prefixed = False
    # Whether a pump at a nonzero address also answers commands without an address (the
    # Legato 200 manual: on its USB port the address need not be given).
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


class UltraPumpTwin(_PumpTwinBase):
    """Ultra/Elite command set. `model`: pump33dds, elite or phd_ultra. Only the Pump 33 DDS
    has two drives and the `independent` condition; in it every command takes `a`, `b` or
    `ab`, and queries answer one `A: value` line per axis."""

    COMMANDS = ("ver", "version", "metrics", "diameter", "svolume", "force", "irate", "wrate",
                "crate", "irun", "wrun", "stop", "stp", "ivolume", "wvolume", "cvolume",
                "civolume", "cwvolume", "tvolume", "ctvolume", "status", "nvram", "address")

    def __init__(self, backend, *, model: str = "pump33dds", condition: str = "twin",
                 address: int = 0, faults: WireFaults | None = None, plant_drives=("a",),
                 quick_start: bool = True, poll_mode: bool = False,
                 status_flags: int | None = None, version_text: str | None = None,
                 address0_replies: str = "bare", answers_unaddressed: bool = False):
        if model not in VERSIONS:
            raise ValueError(f"model must be one of {sorted(VERSIONS)}")
        if status_flags not in (None, *hp.STATUS_TIME_S):
            raise ValueError(f"status_flags must be 5 (PHD ULTRA form) or 6 (Legato form), "
                             f"not {status_flags!r}")
        if address0_replies not in ADDRESS0_REPLIES:
            raise ValueError(f"address0_replies must be one of {ADDRESS0_REPLIES}")
        if version_text is not None and (not version_text.strip() or any(
                not 0x20 <= ord(c) <= 0x7E for c in version_text)):
            raise ValueError(f"version_text must be printable ASCII, not {version_text!r}")
        if condition not in ("twin", "independent") or (condition == "independent"
                                                         and model != "pump33dds"):
            raise ValueError(f"condition {condition!r} not available on {model}")
        drives = ("a", "b") if model == "pump33dds" else ("a",)
        super().__init__(backend, address, faults, drives, plant_drives)
        self.model, self.condition, self.quick_start = model, condition, quick_start
        self.poll_mode = poll_mode  # an XON follows every prompt
        self.status_flags = status_flags or STATUS_FLAGS[model]
        self.version_text = version_text or VERSIONS[model]
        self.address0_prefixed = address0_replies == "prefixed"
        self.answers_unaddressed = answers_unaddressed

    def _resolve(self, word: str) -> str:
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

    def answer(self, body: str, now: float) -> list[str]:
        if body.startswith("@"):  # fast-rate prefix: accepted, no NVRAM write
            body = body[1:]
        if not body:
            return []
        words = body.split()
        verb, args = self._resolve(words[0]), words[1:]
        if verb in ("ver", "version"):
            return [self.version_text]
        if verb == "metrics":
            return self._metrics()
        if verb == "nvram":
            return []
        if verb == "address":
            return [str(self.address)]
        if verb == "status":
            return self._per_drive(list(self.drives)[:1] if self.condition == "twin"
                                   else list(self.drives), self._status)
        names, args = self._selected(args)
        drives = [self.drives[n] for n in names]
        handler = getattr(self, f"_do_{verb}")
        return handler(names, drives, args, now)

    def _status(self, drive: Drive) -> str:
        direction = drive.running or ("withdraw" if drive.withdrawn_ml > drive.infused_ml else "infuse")
        rate = abs(drive.flow_ml_min())
        volume = drive.withdrawn_ml if direction == "withdraw" else drive.infused_ml
        return hp.encode_status(rate, drive.run_time_s, volume, direction,
                                drive.running is not None, drive.stalled, drive.target_reached,
                                self.status_flags)

    def _metrics(self) -> list[str]:
        """`metrics`: one `label value` line each, in the layout public drivers parse."""
        words = self.version_text.split()
        type_string = " ".join(words[:-1]) if len(words) > 1 else self.version_text
        withdraws = "I/W" in self.version_text.upper().split()
        rows = [("Pump type", FAMILIES[self.model]), ("Pump type string", type_string),
                ("Serial number", "SIMULATED"),
                ("Min syringe size", f"{hp.format_number(DIAMETER_RANGE_MM[0])} mm"),
                ("Max syringe size", f"{hp.format_number(DIAMETER_RANGE_MM[1])} mm"),
                ("Direction", "Infuse/withdraw" if withdraws else "Infuse only"),
                ("Limit switches", "No"), ("Command set", "Ultra")]
        return [f"{label:<19}{value}" for label, value in rows]

    def _need_quick_start(self) -> None:
        if not self.quick_start:
            raise _Reject("command", "", "Not on Quick Start screen")

    def _running_check(self, drives) -> None:
        if any(d.running for d in drives):
            raise _Reject("command", "", "Pump running")

    def _do_diameter(self, names, drives, args, now):
        if not args:
            return self._per_drive(names, lambda d: f"{hp.format_number(d.diameter_mm)} mm")
        self._need_quick_start()
        self._running_check(drives)
        value = _quantity(args[0]).value
        if not DIAMETER_RANGE_MM[0] <= value <= DIAMETER_RANGE_MM[1]:
            raise _Reject("range", args[0], "Out of range")
        for d in drives:
            d.diameter_mm = value
        return []

    def _do_svolume(self, names, drives, args, now):
        if not args:
            return self._per_drive(names, lambda d: _show_volume(d.syringe_ml))
        self._need_quick_start()
        value_ml = self._volume_arg(args)
        if not 0 < value_ml <= 1000:
            raise _Reject("range", args[0], "Out of range")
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
        if not 1 <= value <= 100:
            raise _Reject("range", args[0], "Out of range")
        for d in drives:
            d.force_percent = int(value)
        return []

    def _rate(self, names, drives, args, now, attribute):
        if not args:
            return self._per_drive(names, lambda d: _show_rate(getattr(d, attribute)))
        if args[0].lower() == "lim":
            # Shown inward (lower limit up, upper down): a shown limit can be set back.
            return self._per_drive(names, lambda d: "{} to {}".format(
                _show_rate(d.rate_range_ml_min()[0], "up"),
                _show_rate(d.rate_range_ml_min()[1], "down")))
        self._need_quick_start()
        if len(args) != 2:
            raise _Reject("argument", " ".join(args), "Rate and units required")
        try:
            value = hp.rate_to_ml_min(_quantity(" ".join(args)))
        except hp.ProtocolParseError:
            raise _Reject("argument", args[1], "Invalid units") from None
        for d in drives:
            low, high = d.rate_range_ml_min()
            if not low <= value <= high:
                raise _Reject("range", args[0], "Out of range")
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

    def _run(self, drives, direction, now):
        for d in drives:
            if d.stalled:
                return []  # the stall alarm must be cleared first; the prompt says `*`
        for d in drives:
            d.running, d.target_reached = direction, False
        self._apply_flow(now)
        return []

    def _do_irun(self, names, drives, args, now):
        return self._run(drives, "infuse", now)

    def _do_wrun(self, names, drives, args, now):
        return self._run(drives, "withdraw", now)

    def _do_stop(self, names, drives, args, now):
        for d in drives:
            d.running, d.stalled = None, False
        self._apply_flow(now)
        return []

    _do_stp = _do_stop

    def _do_ivolume(self, names, drives, args, now):
        return self._per_drive(names, lambda d: _show_volume(d.infused_ml))

    def _do_wvolume(self, names, drives, args, now):
        return self._per_drive(names, lambda d: _show_volume(d.withdrawn_ml))

    def _do_cvolume(self, names, drives, args, now):
        for d in drives:
            d.infused_ml = d.withdrawn_ml = 0.0
        return []

    def _do_civolume(self, names, drives, args, now):
        for d in drives:
            d.infused_ml = 0.0
        return []

    def _do_cwvolume(self, names, drives, args, now):
        for d in drives:
            d.withdrawn_ml = 0.0
        return []

    def _do_tvolume(self, names, drives, args, now):
        if not args:
            return self._per_drive(names, lambda d: "Target volume not set" if d.target_ml is None
                                   else _show_volume(d.target_ml))
        value_ml = self._volume_arg(args)
        if not 0 < value_ml <= 1000:
            raise _Reject("range", args[0], "Out of range")
        for d in drives:
            d.target_ml = value_ml
        return []

    def _do_ctvolume(self, names, drives, args, now):
        for d in drives:
            d.target_ml, d.target_reached = None, False
        return []

    def prompt(self) -> str:
        base = super().prompt()
        if base == ":" and any(d.target_reached for d in self.drives.values()):
            return "T*"
        return base

    def frame(self, lines: list[str], error: _Reject | None) -> bytes:
        prefix = self._prefix()
        line_prefix = f"{prefix}:" if prefix else ""
        if error is not None:
            head = {"command": "Command error:", "argument": f"Argument error: {error.argument}",
                    "range": f"Range error: {error.argument}"}[error.kind]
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
        self._send(f"\n{self._prefix()}T*".encode("ascii"), now)


class Model33Twin(_PumpTwinBase):
    """The old Model 33 Twin: upper-case three-letter commands, `?` `NA` `OOR` errors, one
    rate per syringe (A, B; both in parallel mode), direction by `DIR`. Syringe A is plumbed
    into the plant."""

    cr_leaves_menu = False

    def __init__(self, backend, *, address: int = 0, faults: WireFaults | None = None,
                 plant_drives=("a",)):
        super().__init__(backend, address, faults, ("a", "b"), plant_drives)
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
            if not 0.1 <= value <= 50.0:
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

"""Harvard Apparatus pump protocols as pure functions over bytes: framing, replies, values.

Two dialects share one framing. A command is ASCII ending in CR, optionally prefixed with a
daisy-chain address. A reply is lines separated by LF (CR around each line is tolerated, so
both the Ultra form `\\ntext\\r` and the old `\\r\\ntext` form parse), ending with a prompt
segment `[NN]P` that has no line end; in poll mode an XON follows it.

- `ultra`: Pump 33 DDS, Pump 11 Elite, PHD ULTRA. Prompts `:` `>` `<` `*` `T*`. Errors are a
  line `Command error:` or `Argument error: ARG` (Elite manual 5420-002 p. 53; an argument
  out of range is an Argument error there) or `Range error: ARG` (Pump 33 DDS), then the
  reason on a line indented by three spaces. A `T*` may leak into the first reply line.
- `model33`: the old Model 33 Twin. Prompts `:` `>` `<` `*`. Errors `?`, `NA`, `OOR`, either
  on a line before the prompt or in place of it.

Nothing here touches a port: the transport (`serial_link`) asks `reply_end` whether the bytes
so far hold a whole reply and hands them to `parse_reply`. Every parser raises
ProtocolParseError on bytes it cannot read and never anything else.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from decimal import Decimal
from enum import Enum

from .. import units
from .errors import ProtocolParseError

XON, XOFF = 0x11, 0x13
CR, LF = b"\r", b"\n"


class Prompt(str, Enum):
    """The pump's state as its reply prompt tells it."""

    IDLE = ":"
    INFUSING = ">"
    WITHDRAWING = "<"
    STALLED = "*"
    TARGET_REACHED = "T*"


@dataclass(frozen=True)
class Dialect:
    """What distinguishes the two command sets on the wire."""

    name: str
    prompt_pattern: re.Pattern
    # Model 33 errors may stand in place of the prompt, so they can end a reply.
    terminal_error_pattern: re.Pattern | None


ULTRA = Dialect("ultra", re.compile(r"(\d{1,2})?(T\*|[:<>*])"), None)
MODEL33 = Dialect("model33", re.compile(r"(\d{1,2})?([:<>*])"), re.compile(r"(\d{1,2})?(\?|NA|OOR)"))
DIALECTS = {d.name: d for d in (ULTRA, MODEL33)}

# The names a user gives a command set. `elite` is an alias of `ultra` (the Pump 11 Elite
# speaks it), kept because earlier scenes and scripts say `protocol: elite`; output always
# names the command set by its dialect name. Pump *models* (pump33dds, elite, phd_ultra,
# model33) are another thing: `PumpIdentity.model`.
PROTOCOL_ALIASES = {"elite": "ultra"}
PROTOCOL_CHOICES = ("auto", *DIALECTS, *PROTOCOL_ALIASES)
PROTOCOL_HELP = ("pump command set: ultra (Pump 33 DDS, Pump 11 Elite, PHD ULTRA; 'elite' is "
                 "accepted as an alias of ultra) or model33 (the old Model 33)")


def protocol_name(name: str) -> str:
    """The command set's own name for a user's choice (`elite` -> `ultra`); `auto` stays."""
    return PROTOCOL_ALIASES.get(name, name)

ADDRESS_STYLES = ("auto", "none", "digits", "colon")

_ULTRA_ERROR = re.compile(r"(Command|Argument|Range) error:?\s*(.*)")
_MODEL33_ERRORS = {"?": "syntax", "NA": "not_now", "OOR": "out_of_range"}
_ADDRESS_PREFIX = re.compile(r"(\d{2}):(.*)")


@dataclass(frozen=True)
class ErrorReply:
    """One of the pump's error answers: kind (command, argument, range; syntax, not_now,
    out_of_range for Model 33), the argument it names and the reason line."""

    kind: str
    argument: str = ""
    reason: str = ""

    def describe(self) -> str:
        text = f"{self.kind.replace('_', ' ')} error"
        if self.argument:
            text += f" for '{self.argument}'"
        return text + (f": {self.reason}" if self.reason else "")


@dataclass(frozen=True)
class Reply:
    """A parsed reply: the prompt (None if a Model 33 error took its place), the text lines,
    an error if the pump reported one, prompts that leaked into the text, and whatever came
    before the first line feed (an echo of the command, usually)."""

    prompt: Prompt | None
    lines: tuple[str, ...] = ()
    error: ErrorReply | None = None
    address: int | None = None
    leaked_prompts: tuple[Prompt, ...] = ()
    preamble: str = ""


# --------------------------------------------------------------------------- commands

def encode_command(command: str, address: int = 0, address_style: str = "auto") -> bytes:
    """The bytes of one command: address prefix, command text, CR (an empty command is the
    bare CR that asks for a prompt and re-opens a pump whose screen was touched).

    `address_style`: `auto` (no prefix for address 0, `12irat` otherwise), `none`, `digits`
    (`12irat`) or `colon` (`12:irat`); manuals disagree, so it is configuration.
    """
    if not isinstance(address, int) or not 0 <= address <= 99:
        raise ProtocolParseError(f"pump address must be an integer 0..99, not {address!r}")
    if address_style not in ADDRESS_STYLES:
        raise ProtocolParseError(f"address style must be one of {', '.join(ADDRESS_STYLES)}, "
                                 f"not {address_style!r}")
    if not isinstance(command, str) or any(not 0x20 <= ord(c) <= 0x7E for c in command):
        raise ProtocolParseError(f"a pump command must be printable ASCII, not {command!r}")
    if address_style == "none" or (address_style == "auto" and address == 0):
        prefix = ""
    elif address_style == "colon":
        prefix = f"{address}:"
    else:
        prefix = str(address)
    return f"{prefix}{command}\r".encode("ascii")


# --------------------------------------------------------------------------- framing

def _clean(buffer: bytes) -> bytes:
    return bytes(b for b in buffer if b not in (XON, XOFF))


def _segments(text: str) -> list[str]:
    return [segment.strip("\r") for segment in text.split("\n")]


def reply_end(buffer: bytes, dialect: Dialect = ULTRA, min_lines: int = 0) -> tuple[bool, bool]:
    """Whether `buffer` may hold a whole reply: (candidate, definite).

    A candidate ends in a prompt segment after at least one line feed and carries at least
    `min_lines` text lines; it is definite when an XON follows the prompt. A candidate that is
    not definite can still be a line cut short (`\\n00:` is both a prompt and the start of
    `\\n00:10 ml/min\\r`), so the transport waits a short settle time for more bytes.
    """
    stripped = buffer.rstrip(bytes((XON,)))
    definite = len(stripped) < len(buffer)
    # Garbled bytes do not hide the end: the reply is framed, then parse_reply refuses it.
    text = _clean(stripped).decode("ascii", "replace")
    if "\n" not in text:
        return False, False
    segments = _segments(text)
    last = segments[-1]
    terminal = bool(dialect.prompt_pattern.fullmatch(last)) or bool(
        dialect.terminal_error_pattern and dialect.terminal_error_pattern.fullmatch(last))
    if not terminal or text.endswith(("\r", "\n")):
        return False, False
    text_lines = [s for s in segments[1:-1] if s and not dialect.prompt_pattern.fullmatch(s)]
    if len(text_lines) < min_lines:
        return False, False
    return True, definite


def _check_address(digits: str | None, address: int | None) -> int | None:
    if digits is None:
        return None
    found = int(digits)
    if address is not None and found != address:
        raise ProtocolParseError(f"reply from pump address {found}, expected {address}")
    return found


def parse_reply(buffer: bytes, dialect: Dialect = ULTRA, address: int | None = None) -> Reply:
    """Parse the bytes of one whole reply (see the module docstring for the forms)."""
    if not isinstance(buffer, (bytes, bytearray)):
        raise ProtocolParseError(f"a reply must be bytes, not {type(buffer).__name__}")
    cleaned = _clean(bytes(buffer))
    bad = [b for b in cleaned if not (0x20 <= b <= 0x7E or b in b"\r\n\t")]
    if bad:
        raise ProtocolParseError(f"garbled reply: byte 0x{bad[0]:02x} in {bytes(buffer)[:60]!r}")
    text = cleaned.decode("ascii")
    if "\n" not in text:
        raise ProtocolParseError(f"no reply line in {bytes(buffer)[:60]!r}")
    segments = _segments(text)
    preamble, middle, last = segments[0].strip(), segments[1:-1], segments[-1]
    leaked: list[Prompt] = []
    error: ErrorReply | None = None
    found_address = None

    prompt_match = dialect.prompt_pattern.fullmatch(last)
    if prompt_match:
        found_address = _check_address(prompt_match.group(1), address)
        prompt: Prompt | None = Prompt(prompt_match.group(2))
    elif dialect.terminal_error_pattern and dialect.terminal_error_pattern.fullmatch(last):
        match = dialect.terminal_error_pattern.fullmatch(last)
        found_address = _check_address(match.group(1), address)
        prompt, error = None, ErrorReply(_MODEL33_ERRORS[match.group(2)])
    else:
        raise ProtocolParseError(f"reply does not end in a prompt: {last[:40]!r}")

    if preamble and dialect.prompt_pattern.fullmatch(preamble):
        leaked.append(Prompt(dialect.prompt_pattern.fullmatch(preamble).group(2)))
        preamble = ""

    lines: list[str] = []
    for segment in middle:
        if not segment.strip():
            continue
        match = dialect.prompt_pattern.fullmatch(segment)
        if match:  # a prompt in the middle: an earlier event (T*) announced late
            leaked.append(Prompt(match.group(2)))
            continue
        if dialect is ULTRA and segment.startswith("T*"):
            leaked.append(Prompt.TARGET_REACHED)
            segment = segment[2:]
        prefixed = _ADDRESS_PREFIX.fullmatch(segment)
        if prefixed and (address is None or int(prefixed.group(1)) == address):
            segment = prefixed.group(2)
        lines.append(segment)

    if error is None:
        error, lines = _find_error(lines, dialect)
    return Reply(prompt, tuple(lines), error, found_address, tuple(leaked), preamble)


def _find_error(lines: list[str], dialect: Dialect) -> tuple[ErrorReply | None, list[str]]:
    for i, line in enumerate(lines):
        stripped = line.strip()
        if dialect is ULTRA:
            match = _ULTRA_ERROR.fullmatch(stripped)
            if match:
                reason = lines[i + 1].strip() if i + 1 < len(lines) else ""
                return ErrorReply(match.group(1).lower(), match.group(2).strip(), reason), lines[:i]
        elif stripped in _MODEL33_ERRORS:
            return ErrorReply(_MODEL33_ERRORS[stripped]), lines[:i]
    return None, lines


# --------------------------------------------------------------------------- values

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_QUANTITY = re.compile(rf"\s*({_NUMBER})\s*([A-Za-z/%]*)\s*")

# Volume prefixes to mL; the pump writes `ml`, `ul`, `nl`, `pl` and abbreviates to one letter
# in rate units (`u/m`).
_VOLUME_ML = {"l": 1e3, "ml": 1.0, "m": 1.0, "ul": 1e-3, "u": 1e-3, "nl": 1e-6, "n": 1e-6,
              "pl": 1e-9, "p": 1e-9, "fl": 1e-12, "f": 1e-12}
_TIME_MIN = {"min": 1.0, "m": 1.0, "hr": 60.0, "h": 60.0, "s": 1 / 60, "sec": 1 / 60}
# Model 33: UM = uL/min, UH = uL/h, MM = mL/min, MH = mL/h.
MODEL33_RATE_UNITS = {"UM": 1e-3, "UH": 1e-3 / 60, "MM": 1.0, "MH": 1 / 60}


@dataclass(frozen=True)
class Quantity:
    value: float
    unit: str


def parse_quantity(text: str) -> Quantity:
    """`"10.5 ml/min"` -> Quantity(10.5, "ml/min"); unit may be empty."""
    match = _QUANTITY.fullmatch(text) if isinstance(text, str) else None
    if not match:
        raise ProtocolParseError(f"not a number with a unit: {text!r}")
    return Quantity(float(match.group(1)), match.group(2))


def volume_to_ml(quantity: Quantity) -> float:
    factor = _VOLUME_ML.get(quantity.unit.lower())
    if factor is None:
        raise ProtocolParseError(f"unknown volume unit {quantity.unit!r}")
    return quantity.value * factor


def rate_to_ml_min(quantity: Quantity) -> float:
    unit = quantity.unit
    if unit.upper() in MODEL33_RATE_UNITS and "/" not in unit:
        return quantity.value * MODEL33_RATE_UNITS[unit.upper()]
    volume, _, per = unit.lower().partition("/")
    if volume not in _VOLUME_ML or per not in _TIME_MIN:
        raise ProtocolParseError(f"unknown rate unit {quantity.unit!r}")
    return quantity.value * _VOLUME_ML[volume] / _TIME_MIN[per]


def format_number(value: float, significant: int = 5, rounding: str = "nearest") -> str:
    """A plain decimal the pump accepts (no exponent), to `significant` digits, rounded to the
    nearest, `down` or `up` (a range's upper limit is shown rounded down and its lower limit
    up, so that a client setting a rate to a shown limit stays inside the range)."""
    if rounding != "nearest" and value > 0 and math.isfinite(value):
        exponent = math.floor(math.log10(value)) - significant + 1
        scaled = value / 10.0 ** exponent
        whole = round(scaled)
        if not math.isclose(scaled, whole, rel_tol=1e-12, abs_tol=1e-9):
            whole = math.floor(scaled) if rounding == "down" else math.ceil(scaled)
        value = float(Decimal(int(whole)).scaleb(exponent))
    text = f"{value:.{significant}g}"
    if "e" in text:
        text = f"{value:.{max(significant, 10)}f}".rstrip("0").rstrip(".")
    return text


# Rate units from the largest down, each used from its lower bound (mL/min): a rate is written
# in the largest unit that keeps it at 0.1 or more, so that its digits stay.
_RATE_UNITS = (("ml/min", 1.0, 0.1), ("ul/min", 1e-3, 1e-4), ("nl/min", 1e-6, 1e-7),
               ("pl/min", 1e-9, 0.0))
# The Elite manual (5420-002 p. 56) asks for rate units in one-letter form: volume m, u, n,
# p; time h, m, s (`m/m` is mL/min). Replies spell them out (`ml/min`).
COMMAND_RATE_UNITS = {"ml/min": "m/m", "ul/min": "u/m", "nl/min": "n/m", "pl/min": "p/m"}


def format_rate(rate_ml_min: float, significant: int = 5, rounding: str = "nearest") -> tuple[str, str]:
    """A rate as (number, unit) in `ml/min`, `ul/min`, `nl/min` or `pl/min`, the largest unit
    that keeps the number at 0.1 or more (10 mL/min, 16.673 ul/min, 1.2758 pl/min)."""
    for unit, factor, lowest in _RATE_UNITS:
        if rate_ml_min >= lowest:
            return format_number(rate_ml_min / factor, significant, rounding), unit
    return format_number(rate_ml_min / 1e-9, significant, rounding), "pl/min"


def parse_rate_limits(text: str) -> tuple[float, float]:
    """`irate lim` answer `"1.5 nl/min to 52.2 ml/min"` -> (low, high) in mL/min."""
    low, sep, high = text.partition(" to ") if isinstance(text, str) else ("", "", "")
    if not sep:
        raise ProtocolParseError(f"not a rate range 'x to y': {text!r}")
    low_ml, high_ml = rate_to_ml_min(parse_quantity(low)), rate_to_ml_min(parse_quantity(high))
    if not 0 <= low_ml <= high_ml:
        raise ProtocolParseError(f"rate range is not increasing: {text!r}")
    return low_ml, high_ml


_AXIS_LINE = re.compile(r"\s*([ABab])\s*:\s*(.*)")


def parse_axis_lines(lines: tuple[str, ...] | list[str]) -> dict[str, str]:
    """Pump 33 DDS Independent answers one line per axis (`A: 10 ml/min`) -> {"a": "10 ml/min"}."""
    values = {}
    for line in lines:
        match = _AXIS_LINE.fullmatch(line)
        if not match:
            raise ProtocolParseError(f"not an axis line 'A: value': {line!r}")
        values[match.group(1).lower()] = match.group(2).strip()
    if not values:
        raise ProtocolParseError("no axis lines in the reply")
    return values


# The `status` answer differs by manual. PHD ULTRA (User's Manual 5419-002 Rev A, p. 88): five
# flags -- motor direction `i`/`w`, limit switch `.`/`I`/`W`, stall `S`, trigger input `T`,
# direction port `I`/`W` -- and the time field in seconds. KD Scientific Legato 100/130/200
# (5617-006 Rev D, 5617-008 Rev D p. 57, 5617-002 Rev E p. 65), the same command set: six flags,
# the first in upper case while the motor runs, the sixth `T` once the target time or volume
# was reached, and the time field in milliseconds. Pump 11 Elite (User's Manual 5420-002 Rev
# C, p. 58): the Legato's six flags, but the time field counts clock cycles of 1/56,000,000 s
# (with a granularity of 1 ms), and rate, time and volume are for the current direction.
# The flags alone cannot tell a Legato-form time from an Elite's: the reader is told the
# clock (`status_clock_s` by model), else it takes the flag count's.
STATUS_FLAG_COUNTS = {"phd_ultra": 5, "legato": 6, "elite": 6}
STATUS_TIME_S = {5: 1.0, 6: 1e-3}  # seconds per unit of the time field, by flag count
ELITE_CLOCK_S = 1.0 / 56e6
_STATUS_CLOCK_BY_MODEL = {"elite": ELITE_CLOCK_S, "phd_ultra": 1.0}


def status_clock_s(model: str | None, n_flags: int) -> float:
    """Seconds per unit of the `status` time field for a pump model (`PumpIdentity.model`),
    else by the answer's flag count."""
    return _STATUS_CLOCK_BY_MODEL.get(model, STATUS_TIME_S[min(max(n_flags, 5), 6)])


@dataclass(frozen=True)
class StatusReport:
    """The `status` answer: rate, elapsed time (raw pump units and seconds), volume, flags.

    `running` and `target_reached` are None where the form does not tell (the five-flag PHD
    ULTRA form documents neither a case rule nor a target flag); the prompt tells both."""

    rate_ml_min: float
    time_raw: int
    volume_ml: float
    direction: str  # "infuse" or "withdraw"
    running: bool | None
    stalled: bool
    target_reached: bool | None
    flags: str
    limit_switch: str | None = None     # "infuse", "withdraw" or None
    trigger_high: bool = False
    direction_port: str | None = None   # "infuse" or "withdraw"
    clock_s: float = math.nan           # seconds per unit of time_raw

    @property
    def time_s(self) -> float:
        return self.time_raw * self.clock_s


_DIRECTION_LETTER = {"i": "infuse", "w": "withdraw"}


def parse_status(text: str, clock_s: float | None = None) -> StatusReport:
    """`"rate_fL/s time volume_fL flags"` in the five- or six-flag form (see STATUS_FLAG_COUNTS);
    `clock_s` is the time field's unit (`status_clock_s`), by default the flag count's."""
    parts = text.split() if isinstance(text, str) else []
    if len(parts) != 4 or not all(re.fullmatch(r"\d+", p) for p in parts[:3]):
        raise ProtocolParseError(f"not a status answer 'rate time volume flags': {text!r}")
    flags = parts[3]
    if len(flags) not in STATUS_FLAG_COUNTS.values() or flags[0] not in "IiWw" \
            or flags[1] not in ".IiWw" or flags[2] not in ".S" or flags[3] not in ".T" \
            or flags[4] not in ".IiWw" or (len(flags) == 6 and flags[5] not in ".T"):
        raise ProtocolParseError(f"bad status flags {flags!r}: expected five (PHD ULTRA) or six "
                                 f"(Legato, Elite) flags such as 'i...I' or 'I...I.'")
    six = len(flags) == 6
    femto_ml = 1e-12   # the status answer counts fL/s and fL
    return StatusReport(rate_ml_min=units.ml_s_to_ml_min(int(parts[0]) * femto_ml), time_raw=int(parts[1]),
                        volume_ml=int(parts[2]) * femto_ml,
                        direction=_DIRECTION_LETTER[flags[0].lower()],
                        running=flags[0].isupper() if six else (True if flags[0].isupper() else None),
                        stalled=flags[2] == "S",
                        target_reached=(flags[5] == "T") if six else None, flags=flags,
                        limit_switch=_DIRECTION_LETTER.get(flags[1].lower()),
                        trigger_high=flags[3] == "T",
                        direction_port=_DIRECTION_LETTER.get(flags[4].lower()),
                        clock_s=STATUS_TIME_S[len(flags)] if clock_s is None else clock_s)


def encode_status(rate_ml_min: float, time_s: float, volume_ml: float, direction: str,
                  running: bool, stalled: bool, target_reached: bool, n_flags: int = 6,
                  clock_s: float | None = None) -> str:
    """The inverse of parse_status (for the twin), in the five- or six-flag form, the time in
    units of `clock_s` (default the flag count's) counted in whole milliseconds at most
    (the Elite's granularity). The direction port flag follows the drive's direction (no
    direction input is wired)."""
    if n_flags not in STATUS_TIME_S:
        raise ValueError(f"a status answer has 5 or 6 flags, not {n_flags}")
    clock = STATUS_TIME_S[n_flags] if clock_s is None else clock_s
    letter = "i" if direction == "infuse" else "w"
    first = letter.upper() if running and n_flags == 6 else letter
    flags = first + "." + ("S" if stalled else ".") + "." + letter.upper()
    if n_flags == 6:
        flags += "T" if target_reached else "."
    if clock < 1e-3:    # finer than the granularity: whole milliseconds in clock units
        time_raw = int(time_s * 1e3) * round(1e-3 / clock)
    else:
        time_raw = int(time_s / clock)
    return (f"{round(units.ml_min_to_ml_s(abs(rate_ml_min)) * 1e12)} {time_raw} "
            f"{round(abs(volume_ml) * 1e12)} {flags}")


@dataclass(frozen=True)
class PumpIdentity:
    """What `ver` / `VER` told: protocol, model family, the raw text, and where the text says
    so, whether the pump withdraws (`I/W`) and its firmware version."""

    protocol: str  # "ultra" or "model33"
    model: str     # "pump33dds", "elite", "phd_ultra", "model33" or "unknown"
    text: str
    withdraws: bool | None = None
    firmware: str | None = None


# `ver` on a Pump 11 Elite: ` 11 Elite #.#.#` by its manual (5420-002 p. 55), and
# `11 ELITE I/W Single 3.0.4` from a real pump as public drivers quote it (`11 PICO PLUS ELITE
# 3.0.7` for the Pico Plus): family, `I/W` for an infuse/withdraw pump where the pump says
# so, the firmware version last. Every form is read; `withdraws` is None where it is not said.
_FIRMWARE = re.compile(r"(\d+(?:\.\d+)+)")


def parse_identity(lines: tuple[str, ...] | list[str], dialect: Dialect = ULTRA) -> PumpIdentity:
    """Tell the model from the version answer (`33V2.0` is the old Model 33)."""
    text = " ".join(line.strip() for line in lines if line.strip())
    if not text:
        raise ProtocolParseError("empty version answer")
    upper = text.upper()
    if re.fullmatch(r"33V\d+(\.\d+)*", upper):
        return PumpIdentity("model33", "model33", text, firmware=upper[3:])
    if dialect is MODEL33:
        return PumpIdentity("model33", "unknown", text)
    if "DDS" in upper or re.search(r"\bPUMP ?33\b", upper):
        model = "pump33dds"
    elif "ELITE" in upper or re.search(r"\b11\b", upper):
        model = "elite"
    elif "ULTRA" in upper or "PHD" in upper:
        model = "phd_ultra"
    else:
        model = "unknown"
    words = upper.split()
    withdraws = True if "I/W" in words else None
    versions = [w for w in text.split() if _FIRMWARE.fullmatch(w)]
    return PumpIdentity("ultra", model, text, withdraws, versions[-1] if versions else None)

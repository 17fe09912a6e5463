"""`muaori hw check --pump PORT --sensor PORT`: find the pump and the pressure sensor.

The first thing to run on new hardware: identifies the pump (protocol, model), reads its
prompt, volume counters and rate range, and reads the sensor bridge's header and a second of
samples (pressure, variance, saturation, staleness). It changes no setting and starts
nothing. Exit status 0 when every device asked for answered, 1 otherwise.

`muaori hw zero --sensor PORT --out FILE` calibrates the sensor's zero to atmosphere (before
each run, as the paper does) and stores it; `hw check --zero FILE` applies it.
"""
from __future__ import annotations

import argparse
import logging
import re
import sys
import time
from contextlib import contextmanager

from ..drivers.errors import DeviceLost, DriverError
from ..drivers.harvard_protocol import PROTOCOL_CHOICES, PROTOCOL_HELP, protocol_name
from ..errors import MuaoriError
from .common import print_json
from .help import add_verb
from .output import DONE, FAILED, add_force_argument, check_output_file, files_read


def register(subparsers) -> None:
    parser = add_verb(subparsers, "hw", help="check the lab hardware", doc=__doc__,
                      examples=["muaori hw check --pump /dev/ttyUSB0 --sensor /dev/ttyACM0",
                                "muaori hw zero --sensor /dev/ttyACM0 --out zero.json"])
    actions = parser.add_subparsers(dest="hw_command", metavar="ACTION", required=True)
    check = add_verb(actions, "check", help="identify the pump and read the sensor", doc=__doc__,
                     notes="Exit status 1 when a device asked for did not answer.",
                     examples=["muaori hw check --pump /dev/ttyUSB0 --sensor /dev/ttyACM0 "
                               "--zero zero.json"])
    check.add_argument("--pump", metavar="PORT", help="pump port: path or pyserial URL")
    check.add_argument("--sensor", metavar="PORT", help="sensor bridge port: path or URL")
    check.add_argument("--protocol", choices=PROTOCOL_CHOICES, default="auto",
                       help=PROTOCOL_HELP + "; default auto: detect from the version reply")
    check.add_argument("--baud", type=int, help="pump baud rate (default 9600)")
    check.add_argument("--sensor-baud", type=int, default=115200, metavar="BAUD",
                       help="bridge baud rate")
    check.add_argument("--address", type=int, default=0, metavar="N",
                       help="pump daisy-chain address")
    check.add_argument("--address-style", choices=("auto", "none", "digits", "colon"),
                       default="auto", help="address prefix form (manuals disagree)")
    check.add_argument("--condition", choices=("twin", "independent"), default="twin",
                       help="Pump 33 DDS condition")
    check.add_argument("--axis", choices=("a", "b", "ab"), help="axis in the Independent condition")
    check.add_argument("--timeout", type=float, default=1.0, metavar="S",
                       help="pump reply timeout in seconds")
    check.add_argument("--seconds", type=float, default=1.0, metavar="S",
                       help="how long to read the sensor, in seconds")
    check.add_argument("--json", action="store_true", help="one JSON object on stdout")
    check.add_argument("--zero", metavar="FILE",
                       help="apply a stored zero calibration (from `muaori hw zero`)")
    check.set_defaults(func=run)

    zero = add_verb(actions, "zero", help="calibrate the sensor's zero to atmosphere and store it",
                    doc="Open the sensor line to atmosphere first. Averages valid samples into "
                        "the zero offset and writes it as JSON for `hw check --zero` and the "
                        "sensor node.",
                    examples=["muaori hw zero --sensor /dev/ttyACM0 --out zero.json"])
    zero.add_argument("--sensor", metavar="PORT", required=True, help="sensor bridge port")
    zero.add_argument("--sensor-baud", type=int, default=115200, metavar="BAUD",
                      help="bridge baud rate")
    zero.add_argument("--out", metavar="FILE", required=True, help="where to store the calibration")
    add_force_argument(zero)
    zero.add_argument("--samples", type=int, default=200, metavar="N",
                      help="samples to average (default 200)")
    zero.add_argument("--timeout", type=float, default=10.0, metavar="S",
                      help="give up after this many seconds")
    zero.add_argument("--max-offset-kpa", type=float, default=5.0, metavar="KPA",
                      help="refuse an offset larger than this (line not at atmosphere?)")
    zero.add_argument("--json", action="store_true", help="one JSON object on stdout")
    zero.set_defaults(func=run_zero)


def check_pump(args) -> dict:
    from ..drivers.harvard_pump import UltraPump, open_pump

    options = {"address_style": args.address_style, "stop_on_close": False}
    if args.condition == "independent":
        options.update(condition="independent", axis=args.axis)
    try:
        with quiet_driver_retries(args):
            pump = open_pump(args.pump, args.protocol, address=args.address,
                             timeout_s=args.timeout, baudrate=args.baud, **options)
    except DeviceLost as exc:   # it opened, but nothing answered as a pump
        return {"port": args.pump, "ok": False, "error": pump_diagnosis(args, str(exc)),
                "detail": str(exc)}
    except DriverError as exc:
        return {"port": args.pump, "ok": False, "error": str(exc)}
    report = {"port": args.pump, "ok": True, "protocol": pump.identity.protocol,
              "model": pump.identity.model, "version": pump.identity.text}
    try:
        with pump:
            state = pump.state()
            volumes = pump.volumes()
            report.update(prompt=state.prompt.value if state.prompt else None, motion=state.motion,
                          stalled=state.stalled, target_reached=state.target_reached,
                          infused_ml=volumes.infused_ml, withdrawn_ml=volumes.withdrawn_ml,
                          volume_source=volumes.source)
            if isinstance(pump, UltraPump):
                infuse, withdraw = pump.read_rate_ranges()
                report.update(infuse_range_ml_min=list(infuse), withdraw_range_ml_min=list(withdraw))
    except DriverError as exc:
        report.update(ok=False, error=str(exc))
    return report


@contextmanager
def quiet_driver_retries(args):
    """The pump driver logs each retried command as a warning, which a check that reports
    its own outcome repeats for nothing; shown again with -v."""
    driver_log = logging.getLogger("muaori_ros.drivers")
    level = driver_log.level
    if not getattr(args, "verbose", 0):
        driver_log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        driver_log.setLevel(level)


def pump_diagnosis(args, detail: str) -> str:
    """Why no pump answered, in one line: what came back (the driver's `detail`) and what the
    port sends unasked tell a sensor bridge (its header answers the pump's `?`-less probes
    only by chance, its sample lines always come) or another talker from a silent line."""
    from ..drivers.asdx_bridge import HEADER_TAG
    from ..drivers.harvard_pump import PROTOCOL_SERIAL_DEFAULTS

    asked = {"model33": "VER", "ultra": "ver"}.get(protocol_name(args.protocol), "ver or VER")
    baud = args.baud or PROTOCOL_SERIAL_DEFAULTS["model33" if protocol_name(args.protocol)
                                                 == "model33" else "ultra"]["baudrate"]
    unasked = listen(args.pump, baud, LISTEN_S)
    said = f"no pump answered {asked} within {args.timeout:g} s"
    if HEADER_TAG in detail or HEADER_TAG.encode() in unasked or BRIDGE_SAMPLE.search(unasked):
        return f"{said}: this port sends the sensor bridge's lines (swap --pump and --sensor?)"
    if unasked:
        return (f"{said}; the port sends {len(unasked)} bytes unasked "
                f"({unasked[:24]!r}): another device, or not {baud} baud?")
    return f"{said}: is it on, on this port, at {baud} baud and address {args.address}?"


LISTEN_S = 0.3   # how long a failed pump check listens to what the port sends unasked
BRIDGE_SAMPLE = re.compile(rb"^\d+,\d+(\*[0-9A-Fa-f]{2})?\r?$", re.M)   # `T,V` or `T,V*CC`


def listen(port: str, baud: int, seconds: float) -> bytes:
    """What `port` sends in `seconds` without being asked (b"" if it cannot be opened)."""
    import serial

    try:
        with serial.serial_for_url(port, baudrate=baud, timeout=0.05) as line:
            received, deadline = bytearray(), time.monotonic() + seconds
            while time.monotonic() < deadline:
                received += line.read(4096)
            return bytes(received)
    except (OSError, ValueError, serial.SerialException):
        return b""


def check_sensor(args) -> dict:
    from ..drivers.asdx_bridge import open_sensor

    try:
        reader = open_sensor(args.sensor, baudrate=args.sensor_baud, stale_after_s=0.2,
                             calibration=args.zero)
    except DriverError as exc:
        return {"port": args.sensor, "ok": False, "error": str(exc)}
    with reader:
        statuses: dict[str, int] = {}
        try:
            deadline = time.monotonic() + args.seconds
            while time.monotonic() < deadline:
                for sample in reader.poll(wait_s=0.05):
                    statuses[sample.status] = statuses.get(sample.status, 0) + 1
            reading = reader.reading()
        except DriverError as exc:
            return {"port": args.sensor, "ok": False, "error": str(exc)}
    fmt = reader.fmt
    counts = reader.counts
    report = {"port": args.sensor, "ok": reading.valid,
              "bridge": None if fmt is None else {"format": fmt.format, "bits": _resolution_bits(fmt),
                                                  "vref_v": fmt.vref_v, "rate_hz": fmt.rate_hz,
                                                  "ratiometric": fmt.ratiometric},
              "samples": statuses, "bytes": counts["bytes"], "lines": counts["lines"],
              "dropped_lines": counts["dropped"], "no_header": counts["no_header"],
              "parse_errors": counts["parse_errors"], "status": reading.status,
              "zeroed": reader.calibration is not None, "pressure_kpa": reading.pressure_kpa,
              "variance_kpa2": reading.variance_kpa2}
    if not reading.valid:
        report["error"] = sensor_diagnosis(report, args.sensor_baud, args.seconds)
    return report


def _resolution_bits(fmt) -> int:
    """Bits of pressure per sample: the ADC's (analog), 14 for a digital ASDX's word (the
    header's `bits` describes an ADC and means nothing there)."""
    return fmt.full_scale.bit_length() - 1 if fmt.format == "digital14" else fmt.bits


def _bridge_text(bridge: dict) -> str:
    kind = (f"digital ASDX, {bridge['bits']}-bit words" if bridge["format"] == "digital14"
            else f"analog, {bridge['bits']}-bit ADC")
    return f"{kind} at {bridge['rate_hz']:g} Hz"


def sensor_diagnosis(report: dict, baud: int, seconds: float) -> str:
    """Why a sensor check found no valid pressure, from what the line carried, in one line
    (the counts of each kind of bad line are in the JSON report)."""
    if report["bytes"] == 0:
        return f"nothing arrived in {seconds:g} s: is the bridge powered and on this port?"
    seen = f"{report['bytes']} bytes in {report['lines']} lines"
    if not report["samples"]:
        return f"{seen}, no sample: wrong baud rate (--sensor-baud {baud}) or not the ADC bridge"
    return f"{seen}, samples but no valid pressure ({report['status']})"


def run(args: argparse.Namespace) -> int:
    if not args.pump and not args.sensor:
        raise MuaoriError("give --pump PORT, --sensor PORT or both")
    if args.condition == "independent" and not args.axis:
        raise MuaoriError("--condition independent needs --axis a, b or ab")
    report = {}
    if args.pump:
        print(f"hw check: pump on {args.pump} ...", file=sys.stderr)
        report["pump"] = check_pump(args)
    if args.sensor:
        print(f"hw check: sensor on {args.sensor} ...", file=sys.stderr)
        report["sensor"] = check_sensor(args)
    ok = all(part["ok"] for part in report.values())
    report["ok"] = ok
    if args.json:
        print_json(report)
    else:
        rows = []
        for name in ("pump", "sensor"):
            part = report.get(name)
            if part is None:
                continue
            if not part["ok"]:
                rows.append((name, part["port"], "NOT OK", part.get("error", "")))
            elif name == "pump":
                rows.append((name, part["port"], "ok",
                             f"{part['model']} ({part['protocol']}) '{part['version']}', prompt "
                             f"{part['prompt']!r}, infused {part['infused_ml']:.4g} mL, withdrawn "
                             f"{part['withdrawn_ml']:.4g} mL ({part['volume_source']})"))
            else:
                bridge = part["bridge"]
                rows.append((name, part["port"], "ok",
                             f"{_bridge_text(bridge)}, {part['pressure_kpa']:.2f} kPa "
                             f"({'zeroed' if part['zeroed'] else 'not zeroed'}), "
                             f"sd {part['variance_kpa2'] ** 0.5:.3f} kPa, "
                             f"{part['parse_errors']} bad lines"))
        print(device_lines(rows))
    return DONE if ok else FAILED


def device_lines(rows) -> str:
    """One line per device: name, port and status aligned, then what was found, read from
    the left (a right-aligned sentence under a long one is hard to read)."""
    width = max(len(str(port)) for _, port, _, _ in rows)
    return "\n".join(f"{name:<6}  {str(port):<{width}}  {status:<6}  {found}"
                     for name, port, status, found in rows)


def run_zero(args: argparse.Namespace) -> int:
    from ..drivers.asdx_bridge import open_sensor

    if args.samples < 3:
        raise MuaoriError("--samples must be at least 3")
    check_output_file(args.out, "--out", force=args.force, reads=files_read(args, args.sensor))
    print(f"hw zero: averaging {args.samples} samples on {args.sensor} ...", file=sys.stderr)
    with open_sensor(args.sensor, baudrate=args.sensor_baud) as reader:
        calibration = reader.calibrate_zero(args.samples, args.timeout, args.max_offset_kpa)
    path = calibration.save(args.out)
    if args.json:
        print_json({"path": str(path), "offset_kpa": calibration.offset_kpa,
                    "offset_variance_kpa2": calibration.offset_variance_kpa2,
                    "n_samples": calibration.n_samples, "created_utc": calibration.created_utc})
    else:
        print(f"zero offset {calibration.offset_kpa:+.3f} kPa "
              f"(sd of the mean {calibration.offset_variance_kpa2 ** 0.5:.4f} kPa, "
              f"{calibration.n_samples} samples) written to {path}")
    return 0

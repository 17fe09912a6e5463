"""`muaori serve-sim DESIGN`: a simulated pump and pressure sensor on pseudo-terminals.

Both twins run on one simulated plant (what the pump pumps is what the sensor sees) and
speak the hardware's protocols, so the real drivers, `muaori hw check` or any serial client
talk to them as to the lab's devices. Runs until interrupted (or for --duration seconds).
With --scene, the plant is the one a run scene's sim node would simulate (built by the
sim node's own code), so a scene's faults can be served to the real drivers.
"""
from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
import time

from ..drivers import harvard_protocol as hp
from ..errors import MuaoriError, SceneError
from .common import actuator_from_args, add_design_arguments, check_option, print_json
from .help import add_verb
from .output import check_link_path, files_read

log = logging.getLogger(__name__)

# The command sets by their names; `elite` is taken as the alias of `ultra` the help names
# (tests/test_cli_words.py), though the metavar shows the two names used everywhere.
PROTOCOLS = tuple(name for name in hp.PROTOCOL_CHOICES if name != "auto")


def register(subparsers) -> None:
    parser = add_verb(subparsers, "serve-sim", help="simulated pump and sensor on serial ports",
                      doc=__doc__,
                      examples=["muaori serve-sim paper_2unit --pump-link /tmp/pump "
                                "--sensor-link /tmp/sensor",
                                "muaori serve-sim --scene fault_leak --pump-link /tmp/pump "
                                "--sensor-link /tmp/sensor"])
    add_design_arguments(parser, optional_because="with --scene (the scene's design)")
    parser.add_argument("--pump-link", metavar="PATH", required=True,
                        help="symlink to create for the pump's port (e.g. /tmp/muaori-pump)")
    parser.add_argument("--sensor-link", metavar="PATH", required=True,
                        help="symlink to create for the sensor bridge's port")
    parser.add_argument("--protocol", type=str.lower, choices=PROTOCOLS, default="ultra",
                        metavar="{ultra,model33}",
                        help=hp.PROTOCOL_HELP + "; default ultra")
    parser.add_argument("--model", choices=("pump33dds", "elite", "phd_ultra"), default="pump33dds",
                        help="pump model speaking ultra (default pump33dds)")
    parser.add_argument("--status-flags", type=int, choices=(5, 6), default=None,
                        help="flags in the `status` answer: 5 as the PHD ULTRA manual documents, 6 "
                             "as the Legato manuals do (default: 5 for phd_ultra, else 6)")
    parser.add_argument("--address0-replies", choices=("bare", "prefixed"), default="bare",
                        help="reply lines of a pump at address 0: bare (the Legato manuals: only a "
                             "nonzero address prefixes replies) or prefixed with 00 (as clients "
                             "such as flowchem expect)")
    parser.add_argument("--answer-unaddressed", action=argparse.BooleanOptionalAction,
                        default=None,
                        help="a pump at a nonzero address also answers commands without an "
                             "address, as on its USB port (default: yes for elite, as its "
                             "manual says, p. 52; no for the others)")
    parser.add_argument("--reply-forms", choices=("manual", "recorded"), default="manual",
                        help="elite: where its manual and the replies flowchem recorded from a "
                             "real pump differ (`ver`, `svolume`), answer as the manual says "
                             "(default) or as recorded")
    parser.add_argument("--version-text", metavar="TEXT",
                        help="the `ver` answer (default the model's, e.g. ' 11 Elite 3.0.4')")
    parser.add_argument("--condition", choices=("twin", "independent"), default="twin",
                        help="Pump 33 DDS condition: independent takes axes a/b/ab "
                             "(default twin)")
    parser.add_argument("--address", type=int, default=0, metavar="N",
                        help="daisy-chain address (default 0)")
    parser.add_argument("--sensor-output", choices=("analog", "digital"), default="analog",
                        help="bridge in front of an analog part (10-bit ADC) or a digital one")
    parser.add_argument("--adc-bits", type=int, default=10, metavar="BITS",
                        help="bridge ADC resolution (analog; default 10)")
    parser.add_argument("--noise-kpa", type=float, default=0.05, metavar="KPA",
                        help="sensor noise, 1 sigma (default 0.05)")
    parser.add_argument("--zero-offset-kpa", type=float, default=0.0, metavar="KPA",
                        help="sensor zero drift (default 0)")
    parser.add_argument("--rate-hz", type=float, default=100.0, metavar="HZ",
                        help="bridge sample rate (default 100)")
    parser.add_argument("--syringe-ml", type=float, default=60.0, metavar="ML",
                        help="syringe capacity (default 60)")
    parser.add_argument("--fill-ml", type=float, metavar="ML",
                        help="water in the syringe at start (default half)")
    parser.add_argument("--stall-at", metavar="ML", type=float,
                        help="fault: the pump stalls (occlusion) at this net pumped volume "
                             "(default: no stall)")
    parser.add_argument("--scene", metavar="SCENE",
                        help="a run scene, by name or YAML file as for `muaori run` (e.g. "
                             "fault_leak): its sim node's plant, fault and sensor parameters and "
                             "its seed replace --syringe-ml, --fill-ml, --stall-at, --sensor-output, "
                             "--adc-bits, --noise-kpa, --zero-offset-kpa and --seed; DESIGN, if "
                             "given, must be the scene's design")
    parser.add_argument("--time-scale", type=float, default=1.0, metavar="X",
                        help="plant seconds per wall second (default 1: real time)")
    parser.add_argument("--seed", type=int, default=0, metavar="S",
                        help="seed of thresholds and noise (default 0)")
    parser.add_argument("--duration", metavar="S", type=float,
                        help="stop after this many seconds (default: until interrupted)")
    parser.add_argument("--json", action="store_true",
                        help="a JSON line with the ports when ready, a JSON summary at the end")
    parser.set_defaults(func=run)


def build_twins(args: argparse.Namespace):
    """(plant, pump twin, bridge twin) for the arguments."""
    from sim_driver.parameters import Faults, PlantParameters
    from sim_driver.plant import Plant
    from sim_driver.pump_twin import Model33Twin, UltraPumpTwin
    from sim_driver.realtime import RealTimePlant
    from sim_driver.sensor import SensorModel
    from sim_driver.sensor_twin import AdcBridgeTwin

    if not 0 <= args.address <= 99:
        raise MuaoriError(f"--address must be 0..99, got {args.address}")
    if not args.time_scale > 0 or not args.rate_hz > 0:
        raise MuaoriError("--time-scale and --rate-hz must be > 0")
    check_option("--duration", args.duration, above=0.0)
    seed = args.seed
    if args.scene:
        scene = scene_plant(args.scene)
        wanted = None if args.design is None else actuator_from_args(args).design
        if wanted is not None and str(wanted) != str(scene.actuator.design):
            raise MuaoriError(f"scene {args.scene} is for design {scene.actuator.design}, "
                              f"not {wanted}")
        plant = RealTimePlant(scene.plant(), args.time_scale)
        model, seed = scene.sensor, scene.seed
    elif args.design is None:
        raise MuaoriError("give a DESIGN, or a --scene to take it from")
    else:
        actuator = actuator_from_args(args)
        parameters = PlantParameters(syringe_capacity_ml=args.syringe_ml,
                                     syringe_fill_ml=args.fill_ml,
                                     output_period_s=1.0 / args.rate_hz,
                                     faults=Faults(stall_at_pumped_ml=args.stall_at))
        plant = RealTimePlant(Plant(actuator, parameters, seed=args.seed), args.time_scale)
        model = SensorModel(output=args.sensor_output, adc_bits=args.adc_bits,
                            noise_kpa=args.noise_kpa, zero_offset_kpa=args.zero_offset_kpa,
                            seed=args.seed)
    if hp.protocol_name(args.protocol) == "model33":
        pump = Model33Twin(plant, address=args.address)
    else:
        try:
            pump = UltraPumpTwin(plant, model=args.model, condition=args.condition,
                                 address=args.address, status_flags=args.status_flags,
                                 version_text=args.version_text,
                                 address0_replies=args.address0_replies,
                                 answers_unaddressed=args.answer_unaddressed,
                                 reply_forms=args.reply_forms)
        except ValueError as exc:
            raise MuaoriError(str(exc)) from None
    sensor = AdcBridgeTwin(plant, model, rate_hz=args.rate_hz, seed=seed)
    return plant, pump, sensor


def scene_plant(spec: str):
    """The simulator scene of a run scene's sim node: its parameters, read as the node reads
    them (same defaults, same type checks, same builder)."""
    from ..nodes.sim import plant_scene
    from ..runtime.params import checked_value
    from ..scene import load_scene

    run_scene = load_scene(spec)
    sims = [node for node in run_scene.nodes if node.kind.name == "sim"]
    if not sims:
        raise SceneError(f"scene {run_scene.name} has no sim node to take the plant from "
                         f"(its hardware is {run_scene.hardware})")
    values = sims[0].parameters
    origin = f"scene {run_scene.name}, node {sims[0].name}"

    def parameter(name, default, description):
        return checked_value(origin, name, default, values[name]) if name in values else default

    return plant_scene(parameter, origin)


def run(args: argparse.Namespace) -> int:
    from sim_driver.pty_link import LinkTaken, PtyServer

    if args.pump_link == args.sensor_link:
        raise MuaoriError("--pump-link and --sensor-link name the same path")
    for option, link in (("--pump-link", args.pump_link), ("--sensor-link", args.sensor_link)):
        check_link_path(link, option, reads=files_read(args))
    plant, pump, sensor = build_twins(args)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    servers = []
    try:
        for option, device, link in (("--pump-link", pump, args.pump_link),
                                     ("--sensor-link", sensor, args.sensor_link)):
            try:
                servers.append(PtyServer(device, link).start())
            except LinkTaken as exc:
                raise MuaoriError(f"{option} {exc}") from None
            except OSError as exc:
                raise MuaoriError(f"cannot create the serial link {option} {link}: {exc}") from None
        protocol = hp.protocol_name(args.protocol)
        model = getattr(pump, "model", protocol)   # a Model 33 twin has one model
        ready = {"pump": servers[0].path, "sensor": servers[1].path, "protocol": protocol,
                 "model": model, "design": str(plant.plant.actuator.design)}
        if args.json:
            sys.stdout.write(json.dumps(ready) + "\n")
            sys.stdout.flush()
        named = model if model == protocol else f"{model} ({protocol})"
        print(f"serve-sim: pump {named} on {ready['pump']}, sensor on "
              f"{ready['sensor']}; Ctrl-C to stop", file=sys.stderr, flush=True)
        deadline = None if args.duration is None else time.monotonic() + args.duration
        while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
            stop.wait(0.2)
    finally:
        for server in servers:
            server.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    with plant.lock:
        summary = {"plant_time_s": plant.plant.t_s, "pumped_volume_ml": plant.plant.pumped_volume_ml,
                   "unit_states": list(plant.plant.unit_states), "snaps": len(plant.events),
                   "pump_commands": len(pump.commands_seen)}
    if args.json:
        print_json(summary)
    else:
        print(f"serve-sim: stopped after {summary['plant_time_s']:.1f} plant s, "
              f"{summary['pumped_volume_ml']:.3f} mL pumped, {summary['snaps']} snaps",
              file=sys.stderr)
    return 0

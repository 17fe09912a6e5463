"""Node `sim`: the simulated pump and pressure sensor in one node, on the simulator's Plant.

Publishes what `pump` and `pressure_sensor` publish (`/muaori/pump/status`,
`/muaori/pressure`) and takes the same `/muaori/pump/command`, so the rest of the stack
cannot tell it from hardware; it also publishes the plant's true snaps on
`/muaori/sim/snap_events` (ground truth for the estimator's tests). The pump side is the
`pump` node's own logic and hard limits (PumpNode) with the plant as its backend; the
sensor side is the simulator's ASDX model (noise, quantisation, saturation, dropouts).
The plant (time 0 = node start) is advanced only to the sample times the node publishes at; its integration mode
(quasi-static when the tubing is fast against the sample period) is the Plant's choice.
"""
from __future__ import annotations

import math

from ..errors import ParameterError
from ..io import messages, topics
from ..runtime.port import Runtime
from .pump import PumpNode, PumpReadout
from .sim_clock import SimClockRuntime
from sim_driver.parameters import PlantParameters
from sim_driver.plant import Plant
from sim_driver.scene import scene_from_mapping

NODE_NAME = "sim"


def parse_windows(text: str, name: str) -> tuple[tuple[float, float], ...]:
    """Time windows written "START-END,START-END" in seconds ("" = none)."""
    windows = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        try:
            start, end = (float(v) for v in part.split("-"))
        except ValueError:
            raise ParameterError(f"node sim: {name} {part!r}: expected START-END in seconds") from None
        if not 0 <= start <= end:
            raise ParameterError(f"node sim: {name} {part!r}: need 0 <= START <= END")
        windows.append((start, end))
    return tuple(windows)


class PlantBackend:
    """The Plant as a pump: flow commands set its flow, readouts come from its state.

    The plant's time starts at 0 when the node starts (`start_s` on the node's clock, which
    under ROS is the epoch): plant time = now - start_s."""

    def __init__(self, plant: Plant, start_s: float):
        self.plant, self.start_s = plant, start_s

    def plant_time(self, now_s: float) -> float:
        return now_s - self.start_s

    def sync(self, now_s: float) -> None:
        t = self.plant_time(now_s)
        if t > self.plant.t_s:
            self.plant.advance(t)

    def apply_flow(self, flow_ml_min: float, now_s: float) -> None:
        self.sync(now_s)
        self.plant.set_flow(flow_ml_min)

    def read(self, now_s: float) -> PumpReadout:
        self.sync(now_s)
        return PumpReadout(self.plant.pumped_volume_ml, self.plant.stalled,
                           self.plant.syringe_remaining_ml)

    def close(self) -> None:
        """Nothing to release; stopping is apply_flow(0)."""


def plant_scene(parameter, origin: str):
    """The simulator scene (actuator, plant, sensor) that the sim node's parameters describe.

    `parameter(name, default, description)` reads one parameter: the Runtime's
    declare-and-read in the node, a lookup in a run scene's sim node for `muaori serve-sim`.
    Both build their plant here, so a scene means the same plant either way."""
    design = parameter("design", "paper_2unit", "design text, YAML file or shipped name")
    library = parameter("library", "", "module library YAML ('' = the shipped one)")
    seed = parameter("seed", 0, "seed of unit thresholds and sensor noise")
    period_s = parameter("sample_period_s", 0.01, "sensor sample period (s)")
    defaults = PlantParameters()
    fill = parameter("syringe_fill_ml", -1.0, "water in the syringe at start (< 0: half)")
    stall_at = parameter("fault_stall_at_ml", math.nan, "occlusion: stall at this net volume (NaN = none)")
    break_unit = parameter("fault_break_unit", -1, "unit that breaks at fault_break_pressure_kpa (-1 = none)")
    plant = {"tube_resistance_kpa_s_per_ml": parameter(
                 "tube_resistance_kpa_s_per_ml", defaults.tube_resistance_kpa_s_per_ml,
                 "tubing resistance (kPa s/mL)"),
             "node_compliance_ml_per_kpa": parameter(
                 "node_compliance_ml_per_kpa", defaults.node_compliance_ml_per_kpa,
                 "compliance of syringe, tube and fittings (mL/kPa)"),
             "syringe_capacity_ml": parameter("syringe_capacity_ml", defaults.syringe_capacity_ml,
                                              "syringe volume (mL)"),
             "mode": parameter("mode", defaults.mode, "auto, quasi-static or dynamic"),
             "dry_start": parameter("dry_start", False, "the cavity starts empty and vented "
                                                        "(a specimen mounted dry, primed by the pump)"),
             "output_period_s": period_s}
    if fill >= 0:
        plant["syringe_fill_ml"] = fill
    faults = {"leak_ml_min": parameter("fault_leak_ml_min", 0.0, "cavity leak rate (mL/min)"),
              "break_pressure_kpa": parameter("fault_break_pressure_kpa", math.inf,
                                              "pressure at which that unit breaks")}
    if not math.isnan(stall_at):
        faults["stall_at_pumped_ml"] = stall_at
    if break_unit >= 0:
        faults["break_unit"] = break_unit
    sensor = {"output": parameter("sensor_output", "digital", "digital (14-bit) or analog (ADC)"),
              "adc_bits": parameter("adc_bits", 10, "ADC resolution for an analog sensor"),
              "noise_kpa": parameter("noise_kpa", 0.05, "sensor noise, one sigma (kPa)"),
              "zero_offset_kpa": parameter("zero_offset_kpa", 0.0, "sensor zero offset (kPa)"),
              "seed": seed,
              "faults": {"dropouts_s": parse_windows(parameter(
                  "sensor_dropouts", "", "sensor dropout windows in s since the node started, e.g. '10-12,30-31'"),
                  "sensor_dropouts")}}
    # The simulator's own scene builder validates all of it (one place for those rules).
    return scene_from_mapping({"design": design, "library": library or None, "seed": seed,
                               "plant": plant, "faults": faults, "sensor": sensor}, origin)


class SimNode:
    def __init__(self, rt: Runtime):
        publish_clock = rt.parameter(
            "publish_clock", False, "own the graph's time: publish /clock (other nodes: use_sim_time)")
        time_scale = rt.parameter("time_scale", 1.0, "with publish_clock: simulated seconds per wall second")
        scene = plant_scene(rt.parameter, f"node {rt.node_name}")
        if publish_clock:
            if rt.parameter("use_sim_time", False, "follow /clock (not for the node that publishes it)"):
                raise ParameterError(f"node {rt.node_name}: publish_clock makes this node the clock; "
                                     "it cannot also follow /clock (use_sim_time)")
            rt = SimClockRuntime(rt, scene.plant_parameters.output_period_s, time_scale)
        self.rt = rt
        self.period_s = scene.plant_parameters.output_period_s
        self.actuator = scene.actuator
        self.plant = scene.plant()
        self.sensor = scene.sensor
        self.groups = {g.delta_mm: i for i, g in enumerate(self.actuator.diagram.groups)}
        self.backend = PlantBackend(self.plant, rt.now_s())
        self.pressure_pub = rt.publisher(topics.PRESSURE)
        self.snap_pub = rt.publisher(topics.SIM_SNAP_EVENTS)
        self.pump = PumpNode(rt, backend=self.backend, own_sensor=True)
        self.samples = 0
        self.variance_kpa2 = self.sensor.noise_kpa ** 2
        self.snaps_published = 0
        self.faults_reported = 0
        rt.timer(self.period_s, self.on_sample)
        rt.logger.info(f"simulating {self.actuator.design} ({self.plant.describe()['mode']})")

    def on_sample(self) -> None:
        now = self.rt.now_s()
        plant = self.plant
        self.backend.sync(now)
        if len(plant.snaps) > self.snaps_published:
            self._publish_snaps()
        if len(plant.faults) > self.faults_reported:
            self._report_faults()
        true_kpa = plant.sensor_pressure_kpa
        pressure, saturated, dropped = self.sensor.read_one(self.samples, plant.t_s, true_kpa)
        self.samples += 1
        if not (saturated or dropped):
            status, kpa = "valid", pressure
        elif saturated:
            status = "saturated_high" if true_kpa > 0 else "saturated_low"
            kpa = math.nan
        else:
            return  # a dropout: nothing arrives, as from a silent sensor
        self.pressure_pub.publish(messages.gauge_pressure(now, kpa, self.variance_kpa2, status))
        self.pump.take_pressure(status, kpa)

    def _publish_snaps(self) -> None:
        for snap in self.plant.snaps[self.snaps_published:]:
            self.snap_pub.publish(messages.snap_event_from_plant(
                snap, group=self.groups.get(snap.delta_mm, -1), t_offset_s=self.backend.start_s))
        self.snaps_published = len(self.plant.snaps)

    def _report_faults(self) -> None:
        for fault in self.plant.faults[self.faults_reported:]:
            report = self.rt.logger.error if fault.kind == "structural" else self.rt.logger.warning
            report(f"plant fault at t = {fault.t_s:.2f} s: {fault.kind} ({fault.detail})")
        self.faults_reported = len(self.plant.faults)


def main(args: list[str] | None = None) -> int:
    from ..runtime.ros import run_node
    return run_node(SimNode, NODE_NAME, args)


if __name__ == "__main__":
    import sys
    sys.exit(main())

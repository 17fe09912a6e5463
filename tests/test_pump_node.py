"""The pump node stops the pump by itself: stale pressure, crossed limits, invalid commands,
shutdown -- through the local runtime, the real drivers and the serial twins on the plant.

Everything here runs on the graph's simulated clock: the plant (20 plant seconds per graph
second, as the twins' demo speed), the twins' replies and samples, the sensor's staleness and
the pump node's timers all read it, so a run is the same on an idle and on a loaded machine.
Only the drivers' reply timeouts stay on the wall; they bound how long a silent pump is
waited for, and a twin that answers does so at once, on the frozen clock of the callback.
"""
import math
from functools import partial

import pytest

from muaori_ros.io import messages as m, topics
from muaori_ros.nodes.pressure_sensor import PressureSensorNode
from muaori_ros.nodes.pump import PumpNode
from muaori_ros.runtime.local import LocalGraph
from sim_driver.direct_port import DirectPort
from sim_driver.pump_twin import UltraPumpTwin
from sim_driver.realtime import RealTimePlant
from sim_driver.sensor_twin import AdcBridgeTwin
from twin_rig import make_plant

PLANT_SECONDS_PER_GRAPH_SECOND = 20.0

LIMITS = {"max_pressure_kpa": 8.0, "min_pressure_kpa": -8.0, "max_volume_ml": 20.0,
          "min_volume_ml": -20.0, "max_rate_ml_min": 30.0, "stale_pressure_s": 1.0,
          "status_period_s": 0.1, "settle_s": 0.005}


class Operator:
    """Sends pump commands and keeps what the pump says about itself."""

    def __init__(self, rt):
        self.rt = rt
        self.pub = rt.publisher(topics.PUMP_COMMAND)
        self.status, self.pressure, self.absolute = [], [], []
        rt.subscription(topics.PUMP_STATUS, lambda msg: self.status.append(m.read_pump_status(msg)))
        rt.subscription(topics.PRESSURE, lambda msg: self.pressure.append(m.read_gauge_pressure(msg)))
        rt.subscription(topics.PRESSURE_ABSOLUTE, self.absolute.append)

    def send(self, mode, flow=0.0):
        self.pub.publish(m.pump_command(self.rt.now_s(), mode, flow))

    def send_raw(self, mode, flow):
        message = m.pump_command(self.rt.now_s(), "flow", 1.0)
        message.mode, message.flow_rate = mode, flow
        self.pub.publish(message)

    @property
    def last(self):
        return self.status[-1]


class Rig:
    """Pump node, pressure sensor node and an operator on one simulated clock, with the
    Elite pump twin and the ADC bridge twin on one plant."""

    def __init__(self, sensor=None, stream_stopped=False, **overrides):
        self.graph = LocalGraph(parameters={
            "pump": {**LIMITS, "protocol": "elite", "timeout_s": 0.25, **overrides},
            "pressure_sensor": sensor or {}})
        now_s = self.graph.now_s
        self.plant = RealTimePlant(make_plant().plant, PLANT_SECONDS_PER_GRAPH_SECOND, clock=now_s)
        self.sensor_twin = AdcBridgeTwin(self.plant, seed=1)
        self.sensor_twin.faults.stream_stopped = stream_stopped
        self.pump_twin = UltraPumpTwin(self.plant)
        self.pump = self.graph.add_node(
            partial(PumpNode, port=DirectPort(self.pump_twin, device_clock=now_s)), "pump")
        self.sensor = self.graph.add_node(
            partial(PressureSensorNode, port=DirectPort(self.sensor_twin, device_clock=now_s)),
            "pressure_sensor")
        self.sensor.reader.clock = now_s    # a sample's age, in the same time as its arrival
        self.operator = self.graph.add_node(Operator, "operator")

    def start(self):
        self.graph.run_for(0.3)   # fresh pressure reaches the pump's guard
        return self

    @property
    def plant_flow(self):
        with self.plant.lock:
            return self.plant.sync().commanded_flow_ml_min

    def run_until(self, condition, timeout_s=8.0):
        """Run the graph in steps of 0.05 s until `condition` holds (graph seconds)."""
        end = self.graph.now_s() + timeout_s
        while not condition() and self.graph.now_s() < end:
            self.graph.run_for(0.05)
        return condition()


@pytest.fixture
def rig():
    rigs = []

    def make(sensor=None, **overrides):
        rigs.append(Rig(sensor, **overrides))
        return rigs[-1].start()
    yield make
    for r in rigs:
        r.graph.shutdown()


def infusing(r, flow=20.0):
    r.operator.send("flow", flow)
    assert r.run_until(lambda: r.plant_flow == pytest.approx(flow) and r.operator.last.state == "infusing")


def test_the_pump_stops_when_pressure_crosses_the_limit(rig):
    r = rig()
    infusing(r)
    assert r.run_until(lambda: r.operator.last.state == "safety_stop")
    assert r.plant_flow == 0.0
    assert "pressure" in r.operator.last.fault and "limit 8" in r.operator.last.fault
    tripped_at = float(r.operator.last.fault.split()[1])
    assert 8.0 <= tripped_at < 9.5   # within one sensor sample of the limit at this rate


def test_the_pump_stops_when_pressure_goes_stale(rig):
    r = rig(max_pressure_kpa=60.0)
    infusing(r)
    r.sensor_twin.faults.stream_stopped = True
    assert r.run_until(lambda: r.operator.last.state == "safety_stop", timeout_s=4.0)
    assert r.plant_flow == 0.0 and "stale" in r.operator.last.fault


def test_the_pump_stops_when_the_volume_limit_is_reached(rig):
    r = rig(max_pressure_kpa=60.0, max_volume_ml=0.5)
    infusing(r, 2.0)
    assert r.run_until(lambda: r.operator.last.state == "safety_stop")
    assert r.plant_flow == 0.0 and "volume" in r.operator.last.fault
    # Volumes come from the pump's counters, polled: the overshoot is at most one poll of flow
    # (2 mL/min for 0.1 s of graph time = 2 s of plant time on this twin: 0.067 mL).
    one_poll_ml = 2.0 / 60.0 * LIMITS["status_period_s"] * PLANT_SECONDS_PER_GRAPH_SECOND
    assert 0.5 <= r.operator.last.pumped_volume_ml <= 0.5 + one_poll_ml


@pytest.mark.parametrize("mode, flow, why", [
    (1, math.nan, "non-finite"), (9, 0.0, "unknown mode"),
    (1, 45.0 * 1e-6 / 60, "exceeds the limit")])
def test_the_pump_stops_on_an_invalid_command(rig, mode, flow, why):
    r = rig(max_pressure_kpa=60.0)
    infusing(r)
    r.operator.send_raw(mode, flow)
    assert r.run_until(lambda: r.operator.last.state == "safety_stop", timeout_s=2.0)
    assert r.plant_flow == 0.0 and why in r.operator.last.fault


def test_the_pump_stops_on_shutdown(rig):
    r = rig(max_pressure_kpa=60.0)
    infusing(r)
    r.graph.shutdown()
    assert r.plant_flow == 0.0


def test_a_trip_latches_until_reset_and_then_only_moving_away_is_allowed(rig):
    r = rig(max_pressure_kpa=60.0, max_volume_ml=0.5)
    infusing(r, 5.0)
    assert r.run_until(lambda: r.operator.last.state == "safety_stop")
    r.operator.send("flow", -10.0)
    r.graph.run_for(0.3)
    assert r.plant_flow == 0.0 and r.operator.last.state == "safety_stop"
    r.operator.send("reset")
    r.operator.send("flow", 10.0)       # towards the crossed limit: trips again at once
    r.graph.run_for(0.3)
    assert r.plant_flow == 0.0 and r.operator.last.state == "safety_stop"
    r.operator.send("reset")
    r.operator.send("flow", -10.0)      # away from it: allowed
    assert r.run_until(lambda: r.plant_flow == pytest.approx(-10.0)
                       and r.operator.last.state == "withdrawing", timeout_s=3.0)


def test_no_flow_before_a_fresh_pressure_has_been_seen():
    r = Rig(stream_stopped=True)
    try:
        r.graph.run_for(0.2)
        r.operator.send("flow", 10.0)
        r.graph.run_for(0.3)
        assert r.plant_flow == 0.0
        assert r.operator.last.state == "idle"
    finally:
        r.graph.shutdown()


def test_a_saturated_sensor_never_reads_as_a_pressure_and_stops_the_infusion(rig):
    r = rig(max_pressure_kpa=60.0)
    infusing(r)
    r.sensor_twin.faults.force_pressure_kpa = 150.0      # past the +-103 kPa range
    assert r.run_until(lambda: r.operator.last.state == "safety_stop", timeout_s=3.0)
    assert r.plant_flow == 0.0 and "saturated high" in r.operator.last.fault
    saturated = [p for p in r.operator.pressure if p.status == "saturated_high"]
    assert saturated and all(math.isnan(p.pressure_kpa) for p in saturated)
    assert all(p.pressure_kpa < 103.5 for p in r.operator.pressure if p.valid)


def test_the_sensor_can_also_publish_absolute_fluid_pressure(rig):
    r = rig(sensor={"publish_absolute": True, "ambient_kpa": 100.0})
    r.graph.run_for(0.3)
    assert r.operator.absolute
    gauge = [p.pressure_kpa for p in r.operator.pressure if p.valid]
    assert r.operator.absolute[-1].fluid_pressure / 1000.0 == pytest.approx(100.0 + gauge[-1], abs=0.5)


def test_a_pump_that_stops_answering_is_reported_lost_and_flow_commands_are_refused(rig):
    r = rig(max_pressure_kpa=60.0)
    infusing(r, 5.0)
    r.pump_twin.faults.silent = True
    assert r.run_until(lambda: r.operator.last.state == "lost", timeout_s=5.0)
    assert "lost" in r.operator.last.fault and r.pump.flow_ml_min == 0.0
    r.pump_twin.faults.silent = False
    r.operator.send("flow", 5.0)
    r.graph.run_for(0.3)
    assert r.operator.last.state == "lost"     # a lost pump is not driven again by this node

"""The estimator node in the local runtime, fed the simulator's readings over real messages."""
import math

import numpy as np
import pytest

from muaori_ros.errors import ParameterError
from muaori_ros.io import messages as m, topics
from muaori_ros.nodes.estimator import EstimatorNode
from muaori_ros.runtime.local import LocalGraph
from tests.sim_traces import THREE_GROUPS, simulate


@pytest.fixture(scope="module")
def trace():
    return simulate(THREE_GROUPS, seed=3, rate=20.0, rate_changes=False)


class Feeder:
    """Publishes a slice of a trace as the pressure and pump nodes would: a reading per sample,
    a pump status (with its flow) every 20 samples and at every rate change."""

    def __init__(self, rt, trace, first, last):
        pressure, status = rt.publisher(topics.PRESSURE), rt.publisher(topics.PUMP_STATUS)
        flow = np.diff(trace.volume_ml, append=trace.volume_ml[-1]) / np.diff(trace.t_s, append=1) * 60
        self.k = first

        def tick():
            k = self.k
            if k >= last:
                return
            t = float(trace.t_s[k])
            if (k - first) % 20 == 0 or abs(flow[k] - flow[k - 1]) > 0.01:
                state = "infusing" if flow[k] > 0 else "withdrawing" if flow[k] < 0 else "idle"
                status.publish(m.pump_status(t, state, float(flow[k]), float(trace.volume_ml[k])))
            if k == first + 50:  # one saturated reading: counted, not used
                pressure.publish(m.gauge_pressure(t, math.nan, status="saturated_high"))
            else:
                pressure.publish(m.gauge_pressure(t, float(trace.pressure_kpa[k])))
            self.k += 1
        rt.timer(0.01, tick)


class Listener:
    def __init__(self, rt):
        self.snaps, self.states = [], []
        rt.subscription(topics.SNAP_EVENTS, lambda msg: self.snaps.append(m.read_snap_event(msg)))
        rt.subscription(topics.STATE, lambda msg: self.states.append(msg))


def run(trace, parameters, first, last):
    graph = LocalGraph(parameters={"estimator": parameters})
    listener = graph.add_node(Listener, "listener")
    node = graph.add_node(EstimatorNode, "estimator")
    graph.add_node(lambda rt: Feeder(rt, trace, first, last), "feeder")
    graph.run_until((last - first) * 0.01 + 1.0)
    return node, listener


def test_the_node_publishes_the_first_snap_and_the_state_it_leads_to(trace):
    snap = trace.snaps[0]
    k = int(np.searchsorted(trace.t_s, snap.t_s))
    parameters = {"design": THREE_GROUPS, "tube_resistance_kpa_per_ml_min": trace.resistance_kpa_per_ml_min,
                  "tube_tau_s": trace.tau_s, "guard_samples": 8}
    node, listener = run(trace, parameters, k - 800, k + 300)
    assert node.invalid_readings == 1
    assert len(listener.snaps) == 1
    record = listener.snaps[0]
    assert record.direction == "+" and record.delta_mm == pytest.approx(2.0) and record.group == 0
    assert abs(record.t_s - snap.t_s) < 0.04 and record.confidence > 0.9
    assert record.pressure_kpa == pytest.approx(snap.pressure_kpa, abs=0.3)
    last = listener.states[-1]
    assert last.label == "s^{100}" and last.bits == 1 and not last.fault
    assert last.belief[1] > 0.99 and len(last.belief) == 8
    expected = node.actuator.pose(1, node.estimator.pressure_kpa).tip_mm
    assert m.point_mm(last.predicted_tip) == pytest.approx(expected, abs=1e-6)
    assert len(listener.states) >= 100      # the periodic state, not only at the snap


def test_a_node_without_a_design_refuses_to_start(trace):
    with pytest.raises(ParameterError, match="design"):
        run(trace, {}, 0, 10)


def test_a_bad_design_is_a_parameter_error(trace):
    with pytest.raises(ParameterError, match="Delta must be K, 2, 3 or 4"):
        run(trace, {"design": "[5//1]"}, 0, 10)


SCENE = """
name: estimator_check
design: '[2//3;2//5]'
seed: 2
hardware: sim
duration_s: 400
until: sweep
nodes:
  sim:
    parameter_files: [{params}]
    parameters:
      mode: quasi-static
      sample_period_s: 0.05
      syringe_capacity_ml: 100.0
      syringe_fill_ml: 55.0
      max_volume_ml: 50.0
      min_volume_ml: -50.0
  sweep:
    parameters: {{max_kpa: 24.0, min_kpa: -20.0, rate_ml_min: 25.0, cycles: 1}}
  estimator:
    parameters: {{tube_resistance_kpa_per_ml_min: 0.1069}}
"""


def test_in_a_simulated_scene_the_estimator_reports_what_the_plant_did(tmp_path):
    from muaori_ros.io.bag import read_bag
    from tests.cli import muaori
    from tests.conftest import ROOT

    scene = tmp_path / "scene.yaml"
    scene.write_text(SCENE.format(params=ROOT / "config" / "params" / "sim.yaml"))
    report = muaori("run", scene, "--out", tmp_path / "out", "--json", timeout=300, check_json=True)
    assert report["stopped"] == "sweep finished"
    truth, found, states = [], [], []
    for message in read_bag(report["bag"]):
        if message.topic == topics.SIM_SNAP_EVENTS.name:
            truth.append(m.read_snap_event(message.decode()))
        elif message.topic == topics.SNAP_EVENTS.name:
            found.append(m.read_snap_event(message.decode()))
        elif message.topic == topics.STATE.name:
            states.append(message.decode())
    assert len(truth) == 4 and [s.direction for s in truth] == ["+", "+", "-", "-"]
    assert [(s.direction, s.delta_mm) for s in found] == [(s.direction, s.delta_mm) for s in truth]
    for real, seen in zip(truth, found):
        assert 0 <= seen.t_s - real.t_s <= 0.15          # within 3 samples at 20 Hz
        assert seen.pressure_kpa == pytest.approx(real.pressure_kpa, abs=0.3)
    labels = [s.label for s in states]
    assert "s^{1}" in labels and labels[-1] == "s^{0}" and not any(s.fault for s in states)
    # Offline, the same bag gives the same snaps, with R estimated from the pump statuses
    # (not given) within 20 % of the simulated tube's 0.1069 kPa per mL/min.
    replayed = muaori("replay", report["bag"], "--design", "[2//3;2//5]", "--json", check_json=True)
    assert replayed["tube"]["resistance_source"] == "estimated"
    assert replayed["tube"]["flow_source"] == "pump status"
    assert replayed["tube"]["resistance_kpa_per_ml_min"] == pytest.approx(0.1069, rel=0.2)
    assert [(e["direction"], e["group_delta_mm"]) for e in replayed["events"]] == \
        [(s.direction, s.delta_mm) for s in found]
    assert np.allclose([e["t_s"] for e in replayed["events"]], [s.t_s for s in found], atol=0.051)

"""The sim node: the pump's and the sensor's topics from the plant, with the pump's limits."""
import pytest

from muaori_ros.io import messages as m, topics
from muaori_ros.nodes.sim import SimNode, parse_windows
from muaori_ros.errors import ParameterError
from muaori_ros.runtime.local import LocalGraph


class Operator:
    def __init__(self, rt):
        self.rt = rt
        self.pub = rt.publisher(topics.PUMP_COMMAND)
        self.status, self.snaps, self.pressure = [], [], []
        rt.subscription(topics.PUMP_STATUS, lambda x: self.status.append(m.read_pump_status(x)))
        rt.subscription(topics.SIM_SNAP_EVENTS, lambda x: self.snaps.append(m.read_snap_event(x)))
        rt.subscription(topics.PRESSURE, lambda x: self.pressure.append(m.read_gauge_pressure(x)))

    def send(self, mode, flow=0.0):
        self.pub.publish(m.pump_command(self.rt.now_s(), mode, flow))


def graph_with(**sim_parameters):
    graph = LocalGraph(parameters={"sim": {"mode": "quasi-static", "sample_period_s": 0.05,
                                           "syringe_capacity_ml": 100.0, "max_volume_ml": 50.0,
                                           **sim_parameters}})
    sim = graph.add_node(SimNode, "sim")
    return graph, sim, graph.add_node(Operator, "operator")


def test_inflating_past_both_thresholds_snaps_each_group_out_and_reports_it():
    graph, sim, operator = graph_with(max_pressure_kpa=45.0)
    graph.run_until(0.5)
    operator.send("flow", 25.0)
    graph.run_until(150.0)
    assert [(s.direction, s.group) for s in operator.snaps] == [("+", 0), ("+", 1)]
    assert operator.status[-1].state == "safety_stop"       # the 45 kPa limit, as configured
    assert max(p.pressure_kpa for p in operator.pressure if p.valid) < 47.0
    assert sim.plant.unit_states == (1, 1)


def test_the_sensor_rate_is_the_sample_period_and_the_plant_goes_no_further_than_asked():
    graph, sim, operator = graph_with(sample_period_s=0.05)
    graph.run_until(10.0)
    assert len(operator.pressure) == 200
    assert sim.plant.t_s == pytest.approx(10.0)


def test_a_sensor_dropout_makes_the_pump_stop_on_stale_pressure():
    graph, sim, operator = graph_with(sensor_dropouts="2-5", stale_pressure_s=0.5)
    graph.run_until(1.0)
    operator.send("flow", 5.0)
    graph.run_until(4.0)
    assert operator.status[-1].state == "safety_stop" and "stale" in operator.status[-1].fault
    assert sim.plant.commanded_flow_ml_min == 0.0
    stop = next(s.t_s for s in operator.status if s.state == "safety_stop")
    assert 2.5 <= stop <= 2.7   # last sample before 2 s, plus the 0.5 s watchdog, plus its tick


def test_two_runs_of_the_sim_give_the_same_bytes():
    def run():
        graph, _, operator = graph_with(seed=3)
        graph.run_until(0.5)
        operator.send("flow", 20.0)
        graph.run_until(8.0)
        return [m.serialize(m.gauge_pressure(p.t_s, p.pressure_kpa)) for p in operator.pressure]
    assert run() == run()


@pytest.mark.parametrize("text", ["1", "3-2", "a-b", "-1-2"])
def test_bad_dropout_windows_are_refused(text):
    with pytest.raises(ParameterError):
        parse_windows(text, "sensor_dropouts")


def test_the_plant_clock_starts_when_the_node_starts_whatever_the_clock_reads():
    # Under ROS the node clock is the epoch: the plant must not simulate since 1970.
    graph = LocalGraph(start_s=1.7e9, parameters={"sim": {"mode": "quasi-static", "sample_period_s": 0.05}})
    sim = graph.add_node(SimNode, "sim")
    operator = graph.add_node(Operator, "operator")
    graph.run_for(2.0)
    assert sim.plant.t_s == pytest.approx(2.0)
    assert operator.pressure[-1].t_s == pytest.approx(1.7e9 + 2.0)


def test_a_sweep_ends_when_the_syringe_runs_dry_and_the_pump_stalls():
    from muaori_ros.nodes.sweep import SweepNode
    graph = LocalGraph(parameters={
        "sim": {"mode": "quasi-static", "sample_period_s": 0.05, "syringe_capacity_ml": 10.0},
        "sweep": {"rate_ml_min": 25.0}})
    graph.add_node(SimNode, "sim")
    sweep = graph.add_node(SweepNode, "sweep")
    graph.run_until(60.0)
    assert sweep.phase == "aborted" and sweep.log[-1][0] < 20.0


def test_a_leak_to_the_structural_limit_is_a_latched_fault_the_node_reports(caplog):
    graph, sim, operator = graph_with(fault_leak_ml_min=30.0)
    with caplog.at_level("WARNING", logger="muaori.node.sim"):
        graph.run_until(150.0)                  # the pump idle, the cavity draining
    fault = sim.plant.structural_fault
    assert fault is not None and "structural minimum -60 kPa" in fault.detail
    assert sim.plant.cavity_pressure_kpa == pytest.approx(-60.0, abs=0.5)
    assert operator.status[-1].state == "stalled"
    reports = [r for r in caplog.records if "structural" in r.getMessage()]
    assert len(reports) == 1 and reports[0].levelname == "ERROR"


def test_a_watchdog_faster_than_the_poll_keeps_its_own_timer():
    # stale after 0.2 s: the watchdog checks every 0.05 s, not only at the 0.5 s polls
    graph, sim, operator = graph_with(sensor_dropouts="2-5", stale_pressure_s=0.2, status_period_s=0.5)
    graph.run_until(1.0)
    operator.send("flow", 5.0)
    graph.run_until(4.0)
    stop = next(s.t_s for s in operator.status if s.state == "safety_stop")
    assert 2.15 <= stop <= 2.3   # last sample before 2 s, plus 0.2 s, plus one watchdog tick

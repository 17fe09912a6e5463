"""A service nobody serves, and a node stopped mid-goal: reach goals end, nothing waits forever."""
import pytest
import yaml

from muaori_ros.errors import MessageError
from muaori_ros.io import messages, topics
from muaori_ros.runner import build_graph
from muaori_ros.runtime.local import LocalGraph
from muaori_ros.scene import load_scene


def test_a_call_nobody_serves_goes_to_on_failure_as_the_next_event():
    graph = LocalGraph()
    client = graph.add_node(lambda rt: rt, "client")
    answers, failures = [], []
    client.call_service(topics.PLAN_SERVICE, messages.plan_request(target_state="01"),
                        answers.append, failures.append)
    assert failures == []
    graph.run_for(0.0)
    assert failures == [f"service {topics.PLAN_SERVICE.name} has no server"] and answers == []


def test_a_call_nobody_serves_without_on_failure_raises():
    graph = LocalGraph()
    client = graph.add_node(lambda rt: rt, "client")
    client.call_service(topics.PLAN_SERVICE, messages.plan_request(target_state="01"), list().append)
    with pytest.raises(MessageError, match="has no server"):
        graph.run_for(0.0)


@pytest.fixture
def no_planner(tmp_path):
    """The closed loop without a planner: the sequencer's reach goals have nobody to ask."""
    scene = {"name": "no_planner", "design": "paper_2unit", "seed": 1, "hardware": "sim",
             "duration_s": 60,
             "nodes": {"sim": {"parameter_files": ["params/sim.yaml"],
                               "parameters": {"mode": "quasi-static", "sample_period_s": 0.05}},
                       "estimator": {}, "sequencer": {}}}
    path = tmp_path / "no_planner.yaml"
    path.write_text(yaml.safe_dump(scene))
    graph = build_graph(load_scene(path))
    graph.run_until(1.0)
    yield graph
    graph.shutdown()


def test_a_reach_goal_without_a_planner_is_aborted_and_the_sequencer_stays_ready(no_planner):
    results = []
    for _ in range(2):      # the second goal is not refused as "busy"
        no_planner.send_goal(topics.REACH_ACTION, messages.reach_goal(target_state="01"),
                             lambda status, result: results.append((status, result.message)))
        no_planner.run_for(1.0)
    reason = f"service {topics.PLAN_SERVICE.name} has no server"
    assert results == [("aborted", reason), ("aborted", reason)]
    assert no_planner.nodes["sequencer"][0].goal is None


def test_shutdown_aborts_the_open_reach_goal_and_stops_the_pump(tmp_path):
    from tests.test_planner_nodes import scene_file
    graph = build_graph(load_scene(scene_file(tmp_path)))
    graph.run_until(1.0)
    results = []
    handle = graph.send_goal(topics.REACH_ACTION, messages.reach_goal(target_state="11"),
                             lambda status, result: results.append(status))
    graph.run_until(20.0)
    assert handle.active and graph.nodes["sim"][0].plant.commanded_flow_ml_min > 0
    commands_before = graph.counts[topics.PUMP_COMMAND.name]
    graph.shutdown()
    assert graph.counts[topics.PUMP_COMMAND.name] > commands_before   # the sequencer's stop
    assert not handle.active and handle.status == "aborted"
    assert graph.nodes["sequencer"][0].goal is None

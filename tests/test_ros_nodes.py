"""Each node as its own process under real rclpy: how it stops, and how it takes parameters."""
import signal
import subprocess
import time

import pytest

from tests.ros_support import Observer, isolate_domain, require_ros, wait_for

pytestmark = pytest.mark.slow   # a real ROS 2 graph: tens of seconds of wall clock

NODES = ("sim", "estimator", "planner", "sequencer")
STOPS = {"SIGINT": (signal.SIGINT,), "SIGINT twice": (signal.SIGINT, signal.SIGINT),
         "SIGTERM": (signal.SIGTERM,)}


@pytest.fixture(scope="module")
def observer():
    require_ros()
    isolate_domain()
    watching = Observer("muaori_test_nodes_observer", use_sim_time=False)
    yield watching
    watching.close()


def start(kind, name, tmp_path, **parameters):
    from muaori_ros.ros_graph import node_command
    log = tmp_path / f"{name}.log"
    process = subprocess.Popen(node_command(kind, name, parameters=parameters),
                               stdout=open(log, "w"), stderr=subprocess.STDOUT)
    return process, log


def test_every_node_exits_0_on_sigint_once_or_twice_and_on_sigterm_after_its_pump_stop(observer, tmp_path):
    started = {}
    for kind in NODES:
        for how in STOPS:
            name = f"{kind}_{how.replace(' ', '_').lower()}"
            started[(kind, how)] = start(kind, name, tmp_path, design="paper_2unit")
    # up: every sim is publishing, every other node is on the graph
    assert wait_for(lambda: len({s.t_s for s in observer.seen.pump}) >= 3, 120)
    assert wait_for(lambda: observer.node.count_publishers("/muaori/pump/command") >= 3
                    and observer.node.count_subscribers("/muaori/target") >= 3, 60)
    stops_before = sum(1 for c in observer.seen.commands if c.mode == "stop")
    for (kind, how), (process, _) in started.items():
        for index, signum in enumerate(STOPS[how]):
            if index:
                time.sleep(0.05)      # the second Ctrl-C arrives while the first is handled
            process.send_signal(signum)
    for (kind, how), (process, log) in started.items():
        code = process.wait(timeout=60)
        text = log.read_text()
        assert code == 0, f"{kind} after {how}: exit {code}\n{text[-2000:]}"
        assert "Traceback" not in text and "KeyboardInterrupt" not in text, text[-2000:]
        if kind == "sim":
            assert "stopping the pump" in text
    # each sequencer commanded a stop on its way out, and it was delivered
    assert wait_for(lambda: sum(1 for c in observer.seen.commands if c.mode == "stop") >= stops_before + 3, 10)


def test_parameters_come_by_p_and_a_wrongly_typed_one_is_one_line_and_exit_2(observer, tmp_path):
    process, log = start("sequencer", "sequencer_bad", tmp_path, design="paper_2unit", flow_ml_min=10)
    assert process.wait(timeout=60) == 2
    lines = [line for line in log.read_text().splitlines() if line.strip()]
    assert len(lines) == 1 and "flow_ml_min" in lines[0] and "Traceback" not in lines[0], lines
    process, log = start("estimator", "estimator_design", tmp_path, design="nonsense_design")
    assert process.wait(timeout=60) == 2
    assert "nonsense_design" in log.read_text() and "Traceback" not in log.read_text()


def test_a_params_file_sets_the_node_it_names(observer, tmp_path):
    """--params-file as `ros2 run ... --ros-args --params-file` reads it: the estimator's state
    carries the design the file gives."""
    import yaml
    from muaori_ros.ros_graph import node_command
    params = tmp_path / "estimator.yaml"
    params.write_text(yaml.safe_dump({"estimator_file": {"ros__parameters": {"design": "paper_3unit"}}}))
    log = tmp_path / "estimator_file.log"
    process = subprocess.Popen(node_command("estimator", "estimator_file", params), stdout=open(log, "w"),
                               stderr=subprocess.STDOUT)
    try:
        from muaori_ros.io import messages as m, topics
        designs = []
        observer.rt.subscription(topics.STATE, lambda message: designs.append(message.design))
        assert wait_for(lambda: any("4\\\\2" in d for d in designs), 60), \
            (designs[-3:], log.read_text())
    finally:
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=60) == 0

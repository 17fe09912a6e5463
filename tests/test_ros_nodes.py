"""Each node as its own process under real rclpy: how it stops, and how it takes parameters."""
import ctypes
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import ROOT
from tests.ros_support import Observer, isolate_domain, require_ros, wait_for

pytestmark = pytest.mark.slow   # a real ROS 2 graph: tens of seconds of wall clock

NODES = ("sim", "estimator", "planner", "sequencer")
STOPS = {"SIGINT": (signal.SIGINT,), "SIGINT twice": (signal.SIGINT, signal.SIGINT),
         "SIGTERM": (signal.SIGTERM,)}
# A signal to the process is taken by whichever thread the kernel picks; this one goes to a
# thread other than the main one, where Python's own handler alone is never run (the node
# used to go on running, deaf to every later SIGTERM).
THREAD_STOP = "SIGTERM to another thread"
# Every stop for the nodes with work to do on the way out (the sim and the sequencer stop the
# pump, the sequencer ends its goals); the estimator and planner have none beyond run_node's,
# which the others go through too: one stop each, the two that differ most. (Fourteen nodes
# starting at once took 67 s of a loaded machine; ten take less.)
STOPS_OF = {"sim": tuple(STOPS), "sequencer": tuple(STOPS), "estimator": ("SIGINT twice",),
            "planner": ("SIGTERM",)}


def signal_another_thread(process, signum):
    tids = sorted(int(t) for t in os.listdir(f"/proc/{process.pid}/task") if int(t) != process.pid)
    assert tids, "a node has DDS threads"
    if ctypes.CDLL(None, use_errno=True).tgkill(process.pid, tids[-1], int(signum)) != 0:
        raise OSError(ctypes.get_errno(), "tgkill")


@pytest.fixture(scope="module")
def observer():
    require_ros()
    isolate_domain()
    watching = Observer("muaori_test_nodes_observer", use_sim_time=False)
    yield watching
    watching.close()


STARTED: list = []


@pytest.fixture(autouse=True)
def no_process_outlives_its_test():
    """A failed assertion leaves the nodes it had not waited for: killed here, whatever failed
    (and if pytest itself dies, the kernel stops them: runtime.lifeline)."""
    yield
    while STARTED:
        process = STARTED.pop()
        if process.poll() is None:
            process.kill()
            process.wait(timeout=30)


def start(kind, name, tmp_path, params_file=None, **parameters):
    from muaori_ros.ros_graph import node_command
    from muaori_ros.runtime.lifeline import child_environment
    log = tmp_path / f"{name}.log"
    process = subprocess.Popen(node_command(kind, name, params_file, parameters), env=child_environment(),
                               stdout=open(log, "w"), stderr=subprocess.STDOUT)
    STARTED.append(process)
    return process, log


def not_ready(nodes) -> dict:
    """What a start-up that timed out leaves to go on: for each (pid, log) not ready, its
    threads' Python stacks (the node dumps them on SIGUSR1) and its log's tail."""
    from muaori_ros.runtime.ros import STACK_DUMP_SIGNAL

    def read(log):
        return log.read_text(errors="replace") if log.exists() else ""
    waiting = [(pid, log) for pid, log in nodes if ": ready" not in read(log)]
    for pid, _ in waiting:
        try:
            os.kill(pid, STACK_DUMP_SIGNAL)
        except OSError:
            pass      # gone already: its log says how
    time.sleep(2.0)   # the dump is written by the node itself
    return {log.stem: read(log)[-3000:] for _, log in waiting}


def test_every_node_exits_0_on_sigint_once_or_twice_and_on_sigterm_after_its_pump_stop(observer, tmp_path):
    started = {}
    for kind in NODES:
        for how in STOPS_OF[kind]:
            name = f"{kind}_{how.replace(' ', '_').lower()}"
            started[(kind, how)] = start(kind, name, tmp_path, design="paper_2unit")
    for kind in ("sim", "sequencer"):
        started[(kind, THREAD_STOP)] = start(kind, f"{kind}_sigterm_thread", tmp_path, design="paper_2unit")
    # up: every sim is publishing, every other node is on the graph
    logs = [(process.pid, log) for process, log in started.values()]
    assert wait_for(lambda: len({s.t_s for s in observer.seen.pump}) >= 3, 120), not_ready(logs)
    assert wait_for(lambda: observer.node.count_publishers("/muaori/pump/command") >= 4      # sequencers
                    and observer.node.count_subscribers("/muaori/target") >= 1                # planner
                    and observer.node.count_publishers("/muaori/state") >= 1, 60), \
        (observer.node.count_publishers("/muaori/pump/command"), observer.node.count_subscribers("/muaori/target"),
         observer.node.count_publishers("/muaori/state"), not_ready(logs))
    assert wait_for(lambda: all(": ready" in log.read_text() for (_, how), (_, log) in started.items()
                                if how == THREAD_STOP), 60), not_ready(logs)
    stops_before = sum(1 for c in observer.seen.commands if c.mode == "stop")
    for (kind, how), (process, _) in started.items():
        if how == THREAD_STOP:
            signal_another_thread(process, signal.SIGTERM)
            continue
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
    assert wait_for(lambda: sum(1 for c in observer.seen.commands if c.mode == "stop") >= stops_before + 4, 10)


def test_parameters_come_by_p_and_a_wrongly_typed_or_unknown_one_is_one_line_and_exit_2(observer, tmp_path):
    # started together, waited for together: four node start-ups in the time of one
    typed = start("sequencer", "sequencer_bad", tmp_path, design="paper_2unit", flow_ml_min=10)
    design = start("estimator", "estimator_design", tmp_path, design="nonsense_design")
    # the shared stack file gives the sim names it does not declare (flow_ml_min,
    # busy_policy...): those are fine; the misspelt -p is the sim's own and is refused
    typo = start("sim", "sim_typo", tmp_path, ROOT / "config/params/stack.yaml",
                 desgin="paper_2unit")
    # the estimator has no default design: the typo is named first, as the cause
    no_design = start("estimator", "estimator_typo", tmp_path, desgin="paper_2unit")
    process, log = typed
    assert process.wait(timeout=60) == 2
    lines = [line for line in log.read_text().splitlines() if line.strip()]
    assert len(lines) == 1 and "flow_ml_min" in lines[0] and "Traceback" not in lines[0], lines
    process, log = design
    assert process.wait(timeout=60) == 2
    assert "nonsense_design" in log.read_text() and "Traceback" not in log.read_text()
    process, log = typo
    assert process.wait(timeout=60) == 2
    text = log.read_text()
    errors = [line for line in text.splitlines() if "ERROR" in line]
    assert len(errors) == 1 and "Traceback" not in text and ": ready" not in text, text
    assert errors[0].endswith("node sim_typo: unknown parameter 'desgin' (did you mean 'design'?)"), errors
    process, log = no_design
    assert process.wait(timeout=60) == 2
    text = log.read_text()
    assert "unknown parameter 'desgin' (did you mean 'design'?), hence:" in text and "Traceback" not in text, text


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
    STARTED.append(process)
    try:
        from muaori_ros.io import messages as m, topics
        designs = []
        observer.rt.subscription(topics.STATE, lambda message: designs.append(message.design))
        assert wait_for(lambda: any("4\\\\2" in d for d in designs), 60), \
            (designs[-3:], log.read_text())
    finally:
        process.send_signal(signal.SIGINT)
        assert process.wait(timeout=60) == 0


PARENT = """
import sys, time
from pathlib import Path
from muaori_ros.ros_graph import RosGraph
graph = RosGraph("paper_2unit", Path(sys.argv[1]), only=("sim", "planner")).start()
print(" ".join(str(node.process.pid) for node in graph.nodes), flush=True)
time.sleep(600)    # no stop(), no finally: the test kills this process
"""


def alive(pid):
    """Running, and not a zombie waiting for whoever adopted it to reap it."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_the_nodes_of_a_graph_end_when_its_parent_is_killed_with_sigkill(observer, tmp_path):
    parent = subprocess.Popen([sys.executable, "-c", PARENT, str(tmp_path)], stdout=subprocess.PIPE,
                              text=True, cwd=ROOT)
    STARTED.append(parent)
    pids = [int(p) for p in parent.stdout.readline().split()]
    assert len(pids) == 2, pids
    logs = [tmp_path / "sim.log", tmp_path / "planner.log"]
    assert wait_for(lambda: all(log.exists() and ": ready" in log.read_text() for log in logs), 90), \
        not_ready(list(zip(pids, logs)))
    parent.kill()              # SIGKILL: no finally, no atexit, nothing of the parent runs
    parent.wait(timeout=10)
    assert wait_for(lambda: not any(alive(pid) for pid in pids), 30), \
        [(pid, alive(pid)) for pid in pids]
    assert "stopping the pump" in logs[0].read_text()     # SIGTERM: stopped as on Ctrl-C
    for log in logs:
        assert "Traceback" not in log.read_text(), log.read_text()[-2000:]

"""Scenes and `muaori run`: the nodes a scene names, the bag, the JSON report; launch parity."""
import json
import re
from pathlib import Path

import pytest
import yaml

from muaori_ros.errors import SceneError
from muaori_ros.io import messages as msgs
from muaori_ros.io.bag import bag_topics, read_bag
from muaori_ros.launching import launch_node_specs
from muaori_ros.runner import build_graph, run_scene
from muaori_ros.scene import load_scene, scene_nodes
from cli import muaori

ROOT = Path(__file__).resolve().parent.parent


def write_scene(tmp_path, **changes):
    scene = {"name": "t", "design": "paper_2unit", "seed": 2, "hardware": "sim", "duration_s": 5,
             "nodes": {"sim": {"parameters": {"mode": "quasi-static", "sample_period_s": 0.05}}}}
    scene.update(changes)
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(scene))
    return path


def test_muaori_run_json_reports_the_bag_topic_counts_and_times(tmp_path):
    report = muaori("run", write_scene(tmp_path), "--out", tmp_path / "out", "--json", check_json=True)
    assert report["bag"] == str(tmp_path / "out" / "bag")
    assert report["topics"]["/muaori/pressure"] == 100          # 5 s at 20 Hz
    assert report["topics"]["/muaori/pump/status"] == 50 + 1   # 10 Hz, plus the last word on shutdown
    assert report["sim_seconds"] == pytest.approx(5.0) and report["wall_seconds"] > 0
    counts = {t.name: t.count for t in bag_topics(report["bag"])}
    custom = yaml.safe_load((Path(report["bag"]) / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]["custom_data"]
    assert custom == {"muaori.scene": "t", "muaori.design": "paper_2unit", "muaori.hardware": "sim"}
    assert {k: v for k, v in counts.items() if v} == {k: v for k, v in report["topics"].items() if v}


def test_nodes_a_scene_does_not_name_are_not_started(tmp_path):
    scene = load_scene(write_scene(tmp_path))
    graph = build_graph(scene)
    try:
        assert list(graph.nodes) == ["sim"]
    finally:
        graph.shutdown()


def test_the_sweep_scene_sweeps_through_every_snap_and_ends_with_the_sweep(tmp_path):
    report = run_scene(load_scene("sweep"), tmp_path / "sweep")
    assert report["stopped"] == "sweep finished"
    assert report["topics"]["/muaori/sim/snap_events"] == 4
    snaps = [m.decode() for m in read_bag(report["bag"]) if m.topic == "/muaori/sim/snap_events"]
    assert [s.direction for s in snaps] == [1, 1, -1, -1]
    assert report["sim"]["sim"]["mode"] == "quasi-static"


@pytest.mark.parametrize("changes, match", [
    ({"nodes": {"planer": {}}}, "unknown kind 'planer'"),
    ({"nodes": {"pump": {}}}, "drives hardware"),
    ({"duration_s": -1}, "duration_s"),
    ({"hardware": "moon"}, "hardware must be"),
    ({"colour": "red"}, "unknown key"),
    ({"until": "sweep"}, "until names"),
    ({"nodes": {"sim": {"parameters": {"max_presure_kpa": 3.0}}}}, "unknown parameter.*max_presure_kpa"),
])
def test_a_bad_scene_is_one_clear_error_line(tmp_path, changes, match):
    result = muaori("run", write_scene(tmp_path, **changes), "--out", tmp_path / "o")
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1
    assert re.search(match, result.stderr), result.stderr


def test_an_unknown_scene_name_lists_the_shipped_ones():
    with pytest.raises(SceneError, match="demo"):
        load_scene("no_such_scene")


@pytest.mark.parametrize("name", ["demo", "hardware"])
def test_the_launch_files_start_the_graph_muaori_run_builds(name):
    scene = load_scene(name)
    assert launch_node_specs(name) == scene_nodes(scene)
    for launch_file in (ROOT / "launch").glob("*.launch.py"):
        assert "scene_launch_description" in launch_file.read_text()
    if scene.hardware == "sim":   # the hardware scene needs real ports to build in-process
        graph = build_graph(scene)
        try:
            assert list(graph.nodes) == [n for n, _, _ in scene_nodes(scene)]
            for node, _, parameters in scene_nodes(scene):
                declared = graph.nodes[node][1].declared
                # a shared parameter reaches every node; each takes those it declares
                assert all(declared[k] == v for k, v in parameters.items()
                           if k in declared or k not in scene.shared_parameters)
        finally:
            graph.shutdown()


def test_the_twins_scene_cannot_be_launched():
    with pytest.raises(SceneError, match="twins"):
        launch_node_specs("twins")


@pytest.mark.slow
def test_the_twins_scene_runs_the_real_drivers_end_to_end(tmp_path):
    # The run ends on a condition, not a wall-clock budget: the sweep reverses on the
    # pressure the real sensor driver reads and finishes when it is back at 0 kPa, however
    # slowly a loaded machine serves the twins (the scene's 40 s is only a backstop).
    # With both cores busy a reading came 1.19 s after the one before and the pump's 1 s
    # stale-pressure limit stopped the run, as it must (the limit is tested on its own,
    # test_pump_guard): here it has the 3 s the serial-ports test gives it. (The twins on the
    # graph's own clock, `twin_clock: simulated`, took 114 s here against 24 s.)
    scene = yaml.safe_load((ROOT / "config" / "scenes" / "twins.yaml").read_text())
    scene["nodes"]["pump"]["parameters"]["stale_pressure_s"] = 3.0
    (tmp_path / "twins.yaml").write_text(yaml.safe_dump(scene))
    report = muaori("run", tmp_path / "twins.yaml", "--out", tmp_path / "tw", "--json", timeout=300,
                    check_json=True)
    assert report["hardware"] == "twins" and report["stopped"] == "sweep finished"
    commands = [msgs.read_pump_command(m.decode()) for m in read_bag(report["bag"])
                if m.topic == "/muaori/pump/command"]
    assert [round(c.flow_ml_min) for c in commands] == [20, -20, 20, 0]   # in, out, back, stop
    assert report["topics"]["/muaori/pressure"] > 100   # a whole sweep's worth of readings
    assert report["topics"]["/muaori/pump/status"] > 5
    assert report["plant_seconds"] > 10


def _recorded(bag: Path, topic: str) -> int:
    """How many messages on `topic` an open bag's metadata.yaml says are recorded (0 before
    the file is there). The recorder rewrites it just before it flushes, at least once a
    second: a condition on the run's own progress that a test can poll."""
    try:
        info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        return sum(t["message_count"] for t in info["topics_with_message_count"]
                   if t["topic_metadata"]["name"] == topic)
    except (OSError, yaml.YAMLError, KeyError, TypeError):   # not there yet, or being rewritten
        return 0


def _start_long_sweep(tmp_path, pressures=20):
    """`muaori run` of a sweep of many cycles (far longer than a test waits), returned once
    its bag holds `pressures` readings (at 20 Hz: a second of the run per 20)."""
    import subprocess
    import sys
    import time
    scene = yaml.safe_load((ROOT / "config" / "scenes" / "sweep.yaml").read_text())
    scene["nodes"]["sweep"]["parameters"]["cycles"] = 10_000
    scene["duration_s"] = 1e6
    scene["nodes"]["sim"]["parameters"].update(syringe_capacity_ml=1e4, syringe_fill_ml=5e3)
    path = tmp_path / "long_sweep.yaml"
    path.write_text(yaml.safe_dump(scene))
    process = subprocess.Popen([sys.executable, "-m", "muaori_ros.cli", "run", str(path), "--out",
                                str(tmp_path / "run"), "--json"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300     # a limit for a stuck run, not a pace the test needs
    while _recorded(tmp_path / "run" / "bag", "/muaori/pressure") < pressures:
        if process.poll() is not None or time.monotonic() > deadline:
            process.kill()
            raise AssertionError(f"the run ended or stalled before {pressures} readings: "
                                 f"{process.communicate()[1][-2000:]}")
        time.sleep(0.05)
    return process


def test_a_killed_run_leaves_a_bag_that_reads_and_repairs(tmp_path):
    import signal
    from muaori_ros.io.bag import FLUSH_MESSAGES, is_complete, repair_bag
    # 60 s of readings in the bag's metadata, and a flush's worth more: written just before a
    # flush, its count can run ahead of what is on disk by at most that
    process = _start_long_sweep(tmp_path, pressures=60 * 20 + FLUSH_MESSAGES)
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=30)
    bag = tmp_path / "run" / "bag"
    assert not is_complete(bag)
    messages_ = list(read_bag(bag))
    # 60 s of 20 Hz pressure at least, less what the recorder may still have held
    assert len(messages_) > 60 * 20 - FLUSH_MESSAGES
    last = {}
    for message in messages_:
        message.decode()
        assert message.t_ns >= last.get(message.topic, 0)
        last[message.topic] = message.t_ns
    assert repair_bag(bag) == len(messages_) and is_complete(bag)


def test_sigterm_ends_a_run_cleanly_with_a_complete_bag_and_the_pump_stopped(tmp_path):
    import signal
    from muaori_ros.io import messages as msgs
    from muaori_ros.io.bag import is_complete
    process = _start_long_sweep(tmp_path)
    process.send_signal(signal.SIGTERM)
    out, _ = process.communicate(timeout=60)
    assert process.returncode == 130   # interrupted, as Ctrl-C: the scene did not finish
    report = json.loads(out)
    assert report["stopped"] == "interrupted" and is_complete(report["bag"])
    status = [msgs.read_pump_status(m.decode()) for m in read_bag(report["bag"])
              if m.topic == "/muaori/pump/status"]
    assert status[-1].flow_ml_min == 0.0


def test_ctrl_c_ends_a_run_with_status_130_and_a_complete_bag(tmp_path):
    import signal
    from muaori_ros.io.bag import is_complete
    process = _start_long_sweep(tmp_path)
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    report = json.loads(out)
    assert report["stopped"] == "interrupted" and is_complete(report["bag"])
    assert "Traceback" not in err and "the bag is complete" in err


@pytest.mark.slow
def test_a_serial_scene_drives_serve_sim_devices_over_real_pseudo_terminals(tmp_path):
    import subprocess
    import sys
    import time
    pump_link, sensor_link = tmp_path / "pump", tmp_path / "sensor"
    server = subprocess.Popen([sys.executable, "-m", "muaori_ros.cli", "serve-sim", "paper_2unit",
                               "--pump-link", str(pump_link), "--sensor-link", str(sensor_link),
                               "--time-scale", "10", "--duration", "900"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 20
        while not (pump_link.exists() and sensor_link.exists()) and time.monotonic() < deadline:
            time.sleep(0.05)
        scene = yaml.safe_load((ROOT / "config" / "scenes" / "serve_sim.yaml").read_text())
        scene["nodes"]["pump"]["parameters"]["port"] = str(pump_link)
        scene["nodes"]["pressure_sensor"]["parameters"]["port"] = str(sensor_link)
        # The simulator runs at 10x: at 20x a second of a starved process was 20 s of pumping,
        # enough to carry the sweep past the pump's 25 mL limit before it could turn.
        # A loaded machine can hold the simulator's reply up to the pump's 1 s read timeout,
        # and in the one process of `muaori run` that read holds the sensor's reads too: a
        # stale limit of 1 s then trips on load alone (the limit is tested on its own).
        scene["nodes"]["pump"]["parameters"]["stale_pressure_s"] = 3.0
        # Ends when the sweep is done (it turns on the pressures the driver reads), not after
        # a wall-clock budget a loaded machine may not meet; duration_s is only a backstop.
        scene["duration_s"] = 600
        (tmp_path / "scene.yaml").write_text(yaml.safe_dump(scene))
        report = muaori("run", tmp_path / "scene.yaml", "--out", tmp_path / "o", "--json",
                        timeout=700, check_json=True)
    finally:
        server.terminate()
        server.wait(timeout=20)
    assert report["stopped"] == "sweep finished"
    assert report["topics"]["/muaori/pressure"] > 100    # a whole sweep's worth of readings
    status = [msgs.read_pump_status(m.decode()) for m in read_bag(report["bag"])
              if m.topic == "/muaori/pump/status"]
    assert {s.state for s in status} >= {"infusing"} and "lost" not in {s.state for s in status}
    assert status[-1].flow_ml_min == 0.0


@pytest.mark.slow
def test_a_run_ended_by_a_safety_stop_reports_it_and_exits_1(tmp_path):
    scene = yaml.safe_load((ROOT / "config" / "scenes" / "twins.yaml").read_text())
    scene["nodes"]["pump"]["parameters"]["max_pressure_kpa"] = 8.0   # the sweep goes to 22 kPa
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(scene))
    result = muaori("run", path, "--out", tmp_path / "o", "--json", timeout=120)
    assert result.returncode == 1, result.stderr
    report = json.loads(result.stdout)
    assert report["failed"] and report["stopped"].startswith("fault: pump: safety stop: pressure")
    assert report["faults"][0]["node"] == "pump" and "safety stop" in report["faults"][0]["message"]
    status = [msgs.read_pump_status(m.decode()) for m in read_bag(report["bag"])
              if m.topic == "/muaori/pump/status"]
    assert "safety_stop" in {s.state for s in status} and status[-1].flow_ml_min == 0.0


def test_copies_delivered_without_bytes_give_the_bag_that_cdr_delivery_gives(tmp_path):
    """The local graph's fast delivery (muaori_ros.io.cdr_copy) against deserialising the CDR
    bytes for every subscriber: the whole closed loop, every message in the bag, byte for byte."""
    def run(delivery):
        report = run_scene(load_scene("demo"), tmp_path / delivery, duration_s=150.0,
                           delivery=delivery)
        return [(m.topic, m.t_ns, m.data) for m in read_bag(report["bag"])], report
    copied, report = run("copy")
    reference, _ = run("cdr")
    assert report["snaps_confirmed"] >= 1 and len(copied) > 5000
    assert copied == reference


def test_a_folder_named_like_a_shipped_scene_does_not_hide_it(tmp_path, monkeypatch):
    """`muaori run demo --out demo`, then `muaori run demo` again: the name is the scene."""
    from muaori_ros.paths import config_dir
    from muaori_ros.scene import scene_path
    monkeypatch.chdir(tmp_path)
    (tmp_path / "demo").mkdir()
    (tmp_path / "a_run").mkdir()
    assert scene_path("demo") == config_dir() / "scenes" / "demo.yaml"
    with pytest.raises(SceneError, match="scene a_run is a folder, not a scene file"):
        scene_path("a_run")

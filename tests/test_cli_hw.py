"""`muaori serve-sim` and `muaori hw check` as a user runs them, in subprocesses."""
import json
import os
import signal
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import pytest

from tests.cli import muaori


@contextmanager
def serve_sim(tmp_path, *extra):
    pump, sensor = tmp_path / "pump", tmp_path / "sensor"
    process = subprocess.Popen(
        [sys.executable, "-m", "muaori_ros.cli", "serve-sim", "paper_2unit", "--pump-link", pump,
         "--sensor-link", sensor, "--json", "--duration", "60", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ready = json.loads(process.stdout.readline())
        yield ready, process
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            raise


@pytest.fixture(scope="module")
def elite_sim(tmp_path_factory):
    """One Pump 11 Elite and a sensor reading 2 kPa at atmosphere (zero drift), shared."""
    with serve_sim(tmp_path_factory.mktemp("sim"), "--model", "elite", "--zero-offset-kpa", "2.0",
                   "--noise-kpa", "0.02") as (ready, _):
        yield ready


@pytest.mark.parametrize("protocol, model, named", [("ultra", "pump33dds", "ultra"),
                                                    ("elite", "pump33dds", "ultra"),
                                                    ("model33", "model33", "model33")])
def test_hw_check_finds_both_simulated_devices(tmp_path, protocol, model, named):
    with serve_sim(tmp_path, "--protocol", protocol) as (ready, process):
        assert ready["protocol"] == named  # `elite` is only an alias of ultra
        assert os.path.islink(ready["pump"]) and os.path.islink(ready["sensor"])
        report = muaori("hw", "check", "--pump", ready["pump"], "--sensor", ready["sensor"],
                        "--timeout", "0.5", "--seconds", "0.5", "--json", timeout=60,
                        check_json=True)
        assert report["ok"] and report["pump"]["model"] == model
        assert report["pump"]["motion"] == "idle" and report["pump"]["infused_ml"] == 0.0
        sensor = report["sensor"]
        assert sensor["bridge"]["format"] == "analog" and sensor["samples"]["valid"] > 10
        assert sensor["pressure_kpa"] == pytest.approx(0.0, abs=0.6) and not sensor["zeroed"]
        process.send_signal(signal.SIGINT)
        summary = json.loads(process.stdout.read())
        assert process.wait(timeout=10) == 0 and summary["pump_commands"] > 0
    assert not os.path.lexists(ready["pump"]) and not os.path.lexists(ready["sensor"])


def test_hw_check_table_names_the_pump(elite_sim):
    result = muaori("hw", "check", "--pump", elite_sim["pump"], "--timeout", "0.5", timeout=60)
    assert result.returncode == 0, result.stderr
    assert "elite (ultra)" in result.stdout and "11 Elite 3.0.4" in result.stdout  # the manual's `ver` form


@pytest.mark.parametrize("protocol", ["ultra", "elite"])
def test_hw_check_names_the_command_set_ultra_whichever_alias_was_given(elite_sim, protocol):
    report = muaori("hw", "check", "--pump", elite_sim["pump"], "--protocol", protocol,
                    "--timeout", "0.5", "--json", timeout=60, check_json=True)
    assert report["pump"]["protocol"] == "ultra" and report["pump"]["model"] == "elite"


def test_a_second_serve_sim_on_a_served_link_is_refused_and_leaves_the_first_serving(
        tmp_path, elite_sim):
    served = {option: Path(elite_sim[device]) for option, device in
              (("--pump-link", "pump"), ("--sensor-link", "sensor"))}
    targets = {option: os.readlink(link) for option, link in served.items()}
    for taken in served:
        links = {"--pump-link": tmp_path / "p", "--sensor-link": tmp_path / "s",
                 taken: served[taken]}
        result = muaori("serve-sim", "paper_2unit", *(a for item in links.items() for a in item),
                        "--duration", "30", timeout=60)
        assert result.returncode == 2 and "Traceback" not in result.stderr
        assert result.stderr.count("\n") == 1, result.stderr
        assert f"{taken} {served[taken]} is served by another server (pid " in result.stderr
        assert {option: os.readlink(link) for option, link in served.items()} == targets
        assert not os.path.lexists(tmp_path / "p") and not os.path.lexists(tmp_path / "s")
    result = muaori("hw", "check", "--pump", served["--pump-link"], "--sensor",
                    served["--sensor-link"], "--timeout", "0.5", timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr


def test_hw_check_of_a_pump_on_the_sensors_port_says_so_in_one_short_line(elite_sim):
    result = muaori("hw", "check", "--pump", elite_sim["sensor"], "--timeout", "0.3", timeout=60)
    assert result.returncode == 1 and "WARNING" not in result.stderr
    (line,) = result.stdout.splitlines()
    assert line.split()[:3] == ["pump", elite_sim["sensor"], "NOT"]
    assert len(line.split("NOT OK", 1)[1]) < 120   # what it found, beside device, port, status
    assert "no pump answered ver or VER within 0.3 s" in line and "swap --pump and --sensor" in line


def test_serve_sim_names_the_model_it_serves(tmp_path):
    result = muaori("serve-sim", "paper_2unit", "--model", "elite", "--pump-link", tmp_path / "p",
                    "--sensor-link", tmp_path / "s", "--duration", "0.1", "--json", timeout=60)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout.splitlines()[0])["model"] == "elite"
    assert f"serve-sim: pump elite (ultra) on {tmp_path / 'p'}, sensor on" in result.stderr


def test_hw_check_help_says_elite_is_an_alias_of_ultra():
    result = muaori("hw", "check", "--help")
    assert "'elite' is accepted as an alias of ultra" in " ".join(result.stdout.split())


def test_hw_check_reports_a_missing_pump_and_exits_1(tmp_path):
    result = muaori("hw", "check", "--pump", tmp_path / "nothing", "--json", timeout=60)
    assert result.returncode == 1
    report = json.loads(result.stdout)
    assert not report["ok"] and "cannot open serial port" in report["pump"]["error"]


def test_hw_check_without_devices_is_a_usage_error():
    result = muaori("hw", "check")
    assert result.returncode == 2 and "give --pump PORT" in result.stderr


def test_serve_sim_refuses_a_bad_condition(tmp_path):
    result = muaori("serve-sim", "paper_2unit", "--pump-link", tmp_path / "p", "--sensor-link",
                    tmp_path / "s", "--model", "elite", "--condition", "independent", "--duration", "1")
    assert result.returncode == 2 and "independent" in result.stderr and "Traceback" not in result.stderr


def test_hw_zero_stores_a_calibration_that_hw_check_applies(tmp_path, elite_sim):
    out = tmp_path / "zero.json"
    zero = muaori("hw", "zero", "--sensor", elite_sim["sensor"], "--out", out, "--samples", "30",
                  "--json", timeout=60, check_json=True)
    assert zero["offset_kpa"] == pytest.approx(2.0, abs=0.3) and out.exists()
    report = muaori("hw", "check", "--sensor", elite_sim["sensor"], "--zero", out, "--seconds",
                    "0.3", "--json", timeout=60, check_json=True)
    assert report["sensor"]["zeroed"]
    assert report["sensor"]["pressure_kpa"] == pytest.approx(0.0, abs=0.4)


def test_hw_zero_refuses_a_line_that_is_not_at_atmosphere(tmp_path, elite_sim):
    result = muaori("hw", "zero", "--sensor", elite_sim["sensor"], "--out", tmp_path / "z.json",
                    "--samples", "20", "--max-offset-kpa", "1", timeout=60)
    assert result.returncode == 2 and "open to atmosphere" in result.stderr
    assert not (tmp_path / "z.json").exists()


RUN_SCENE = """design: '[2//3;4//6]'
seed: 2
duration_s: 10
nodes:
  sim:
    parameters: {sensor_output: digital, zero_offset_kpa: 1.0, fault_leak_ml_min: 0.5}
"""


def test_serve_sim_takes_plant_and_sensor_from_a_run_scenes_sim_node(tmp_path):
    scene = tmp_path / "scene.yaml"
    scene.write_text(RUN_SCENE)
    with serve_sim(tmp_path, "--scene", scene) as (ready, _):
        report = muaori("hw", "check", "--sensor", ready["sensor"], "--seconds", "0.3", "--json",
                        timeout=60, check_json=True)
        assert report["sensor"]["bridge"]["format"] == "digital14"
        assert report["sensor"]["pressure_kpa"] == pytest.approx(1.0, abs=0.3)


@pytest.mark.parametrize("spec", [("demo",), ("config/scenes/demo.yaml",),
                                  ("paper_2unit", "demo")])
def test_serve_sim_takes_a_shipped_scene_by_name_or_path_with_or_without_its_design(
        tmp_path, spec):
    from pathlib import Path
    *design, scene = spec
    path = scene if scene == "demo" else Path(__file__).resolve().parents[1] / scene
    result = muaori("serve-sim", *design, "--scene", path, "--pump-link", tmp_path / "p",
                    "--sensor-link", tmp_path / "s", "--duration", "0.3", "--json", timeout=60)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout.splitlines()[0])["design"] == "[2//3;4//6]"


@pytest.mark.parametrize("args, message", [
    (("[3//1]", "--scene", "demo"), "scene demo is for design [2//3;4//6], not [3//1]"),
    (("--scene", "serve_sim"), "scene serve_sim has no sim node"),
    (("--scene", "no_such_scene"), "no scene 'no_such_scene'"),
    ((), "give a DESIGN, or a --scene"),
    (("paper_2unit", "--seed", "-1"), "seed must be an integer >= 0, got -1"),
])
def test_serve_sim_refuses_a_bad_scene_or_seed_in_one_line(tmp_path, args, message):
    result = muaori("serve-sim", *args, "--pump-link", tmp_path / "p", "--sensor-link",
                    tmp_path / "s", "--duration", "0.2", timeout=60)
    assert result.returncode == 2 and message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


@contextmanager
def pty_sending(chunk: bytes):
    """A pseudo-terminal whose far end keeps sending `chunk` (a device that is not the bridge)."""
    import threading
    import tty
    master, slave = os.openpty()
    tty.setraw(slave)
    stop = threading.Event()

    def talk():
        while not stop.is_set():
            try:
                os.write(master, chunk)
            except OSError:     # the reader closed its side: nothing to send to
                return
            stop.wait(0.01)

    sender = threading.Thread(target=talk, daemon=True)
    sender.start()
    try:
        yield os.ttyname(slave)
    finally:
        stop.set()
        sender.join(timeout=5)
        os.close(master)
        os.close(slave)


@pytest.mark.parametrize("chunk, counted", [
    (bytes(range(0x80, 0x100)) + b"\n", "dropped_lines"),    # a wrong baud rate: high bytes
    (b"OK 1234 5678\r\n", "no_header"),                      # ASCII, but not the bridge
])
def test_hw_check_on_a_line_of_garbage_reports_what_arrived_and_suspects_the_baud(chunk, counted):
    with pty_sending(chunk) as port:
        result = muaori("hw", "check", "--sensor", port, "--seconds", "0.5", "--json", timeout=60)
    assert result.returncode == 1, result.stderr
    sensor = json.loads(result.stdout)["sensor"]
    assert sensor["bytes"] >= len(chunk) and sensor[counted] >= 1
    assert "wrong baud rate" in sensor["error"] and "not the ADC bridge" in sensor["error"]
    assert f"{sensor['bytes']} bytes" in sensor["error"]


def test_hw_check_on_a_silent_line_says_nothing_arrived():
    with pty_sending(b"") as port:
        result = muaori("hw", "check", "--sensor", port, "--seconds", "0.3", "--json", timeout=60)
    sensor = json.loads(result.stdout)["sensor"]
    assert result.returncode == 1 and sensor["bytes"] == 0 and "nothing arrived" in sensor["error"]


def test_serve_sim_names_the_command_sets_ultra_and_model33():
    result = muaori("serve-sim", "--help")
    assert "{ultra,model33}" in result.stdout and "{elite" not in result.stdout
    assert "alias" in result.stdout


def test_serve_sim_serves_each_documented_reply_form(tmp_path):
    with serve_sim(tmp_path, "--model", "phd_ultra", "--address", "0", "--address0-replies",
                   "prefixed", "--version-text", "PHD ULTRA I/W 3.0.2") as (ready, _):
        report = muaori("hw", "check", "--pump", ready["pump"], "--timeout", "0.5", "--json",
                        timeout=60, check_json=True)
        assert report["pump"]["model"] == "phd_ultra" and report["pump"]["motion"] == "idle"

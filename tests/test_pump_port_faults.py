"""Port-level faults that need a real pseudo-terminal: unplugging, another process crashing."""
import os
import subprocess
import sys
import textwrap
import time

import pytest

from muaori_ros.drivers.asdx_bridge import open_sensor
from muaori_ros.drivers.errors import DeviceLost
from muaori_ros.drivers.harvard_pump import open_pump
from sim_driver.pump_twin import UltraPumpTwin
from sim_driver.sensor_twin import AdcBridgeTwin
from tests.twin_rig import SETTLE_S, TIMEOUT_S, make_plant, port_for, within


def test_unplug_is_lost_and_replug_is_found_again(tmp_path):
    plant = make_plant()
    twin = UltraPumpTwin(plant)
    with port_for(twin, "pty", tmp_path / "pump") as (path, server):
        with within(5, open_pump, path, "ultra", timeout_s=TIMEOUT_S, settle_s=SETTLE_S) as pump:
            server.unplug()
            with pytest.raises(DeviceLost):
                within(5, pump.volumes)
            server.replug()
            assert within(5, pump.identify).model == "pump33dds" and not pump.lost


def test_a_crashing_process_leaves_the_pump_stopped():
    twin = UltraPumpTwin(make_plant())
    with port_for(twin, "pty") as (path, _):
        run_crashing_controller(path)
    assert "irun" in twin.commands_seen and twin.commands_seen[-1] == "stop"
    assert twin.drives["a"].running is None


def run_crashing_controller(path):
    script = textwrap.dedent(f"""
        from muaori_ros.drivers.harvard_pump import open_pump
        pump = open_pump({path!r}, "ultra", timeout_s=0.5)
        pump.set_infuse_rate(5.0)
        pump.infuse()
        raise RuntimeError("controller crashed with the pump running")
    """)
    env = dict(os.environ, PYTHONPATH=os.getcwd())
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            timeout=30, env=env)
    assert result.returncode != 0 and "controller crashed" in result.stderr


def test_unplugged_sensor_bridge_is_lost_goes_stale_and_is_found_again(tmp_path):
    twin = AdcBridgeTwin(make_plant())
    with port_for(twin, "pty", tmp_path / "sensor") as (path, server):
        with open_sensor(path, stale_after_s=0.1) as reader:
            within(5, reader.read, 1.0)
            assert reader.reading().valid
            server.unplug()
            with pytest.raises(DeviceLost, match="sensor bridge"):
                for _ in range(10):
                    within(5, reader.poll, 0.02)
            time.sleep(0.15)
            assert not reader.reading().valid and reader.reading().status == "stale"
            server.replug()
            deadline = time.monotonic() + 3
            while not reader.reading().valid and time.monotonic() < deadline:
                within(5, reader.poll, 0.05)
            assert reader.reading().valid


def test_sigterm_leaves_the_pump_stopped_when_the_program_asked_for_it():
    twin = UltraPumpTwin(make_plant())
    with port_for(twin, "pty") as (path, _):
        script = textwrap.dedent(f"""
            import sys, time
            from muaori_ros.drivers.harvard_pump import open_pump, stop_pumps_on_sigterm
            stop_pumps_on_sigterm()
            pump = open_pump({path!r}, "ultra", timeout_s=0.5)
            pump.set_infuse_rate(5.0)
            pump.infuse()
            print("running", flush=True)
            time.sleep(30)
        """)
        env = dict(os.environ, PYTHONPATH=os.getcwd())
        process = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, text=True, env=env)
        try:
            assert process.stdout.readline().strip() == "running"
            assert twin.drives["a"].running == "infuse"
            process.terminate()
            assert process.wait(timeout=20) == 128 + 15
        finally:
            if process.poll() is None:
                process.kill()
    assert twin.commands_seen[-1] == "stop" and twin.drives["a"].running is None

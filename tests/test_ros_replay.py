"""Logs replayed into a live estimator over DDS: the `replay` node and the `estimator` node, each
its own process, started with `-p` parameters as `ros2 run` would, give the snaps that
`muaori replay` finds offline in the same log."""
import json
import math
import subprocess
import sys

import pytest

from tests.cli import muaori
from tests.ros_support import Observer, isolate_domain, require_ros, wait_for

pytestmark = pytest.mark.slow   # a real ROS 2 graph: tens of seconds of wall clock

DETECTOR = {"tube_resistance_kpa_per_ml_min": 0.1069, "tube_tau_s": 0.0, "noise_kpa": 0.05}
OFFLINE = ["--tube-resistance", "0.1069", "--tube-tau-ms", "0", "--noise-kpa", "0.05"]


@pytest.fixture(scope="module")
def ros():
    require_ros()
    isolate_domain()
    observer = Observer("muaori_test_replay_observer")
    yield observer
    observer.close()


def offline_snaps(log, design):
    report = muaori("replay", log, "--design", design, *OFFLINE, "--json", check_json=True)
    return [(e["direction"], e["group_delta_mm"], e["volume_ml"]) for e in report["events"]]


def run_replay(observer, tmp_path, log, design, rate, extra=None):
    """Start a live estimator, replay `log` into it, return the snaps it published."""
    from muaori_ros.ros_graph import node_command
    before = len(observer.seen.snaps)
    log_file = open(tmp_path / "estimator.log", "w")
    estimator = subprocess.Popen(
        node_command("estimator", "estimator", parameters={"design": design, "use_sim_time": True,
                                                           **DETECTOR}),
        stdout=log_file, stderr=subprocess.STDOUT)
    try:
        # up and listening (its clock, the replay's, starts with the replay)
        assert wait_for(lambda: observer.node.count_subscribers("/muaori/pump/status") >= 1, 60), \
            (tmp_path / "estimator.log").read_text()
        replay = subprocess.Popen(
            node_command("replay", "replay", parameters={"log": str(log), "rate": float(rate),
                                                         "publish_clock": True, **(extra or {})}),
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        for line in replay.stdout:
            if "replay finished" in line:
                break
        replay.send_signal(2)
        assert replay.wait(timeout=30) == 0
        wait_for(lambda: False, 2.0)    # the last readings through the estimator
    finally:
        estimator.send_signal(2)
        code = estimator.wait(timeout=30)
        log_file.close()
    assert code == 0, (tmp_path / "estimator.log").read_text()
    return [(s.direction, s.delta_mm, s.pumped_volume_ml) for s in observer.seen.snaps[before:]]


def assert_same_snaps(live, offline):
    assert [(d, g) for d, g, _ in live] == [(d, float(g)) for d, g, _ in offline]
    for (_, _, v_live), (_, _, v_off) in zip(live, offline):
        assert math.isclose(v_live, v_off, abs_tol=0.05)


def test_a_sim_csv_log_replayed_into_a_live_estimator_gives_the_offline_snaps(ros, tmp_path):
    log = tmp_path / "run.csv"
    result = muaori("sim", "paper_2unit", "--rate", "30", "--period", "0.1", "--csv", log)
    assert result.returncode == 0, result.stderr
    offline = offline_snaps(log, "paper_2unit")
    assert len(offline) >= 4
    live = run_replay(ros, tmp_path, log, "paper_2unit", rate=20.0)
    assert_same_snaps(live, offline)


def test_a_muaori_run_bag_replayed_into_a_live_estimator_gives_the_offline_snaps(ros, tmp_path):
    result = muaori("run", "sweep", "--out", tmp_path / "run", "--json", timeout=300)
    assert result.returncode == 0, result.stderr
    bag = json.loads(result.stdout)["bag"]
    offline = offline_snaps(bag, "paper_2unit")
    assert len(offline) >= 4
    live = run_replay(ros, tmp_path, bag, "paper_2unit", rate=20.0,
                      extra={"topics": "/muaori/pressure, /muaori/pump/status"})
    assert_same_snaps(live, offline)

"""`muaori replay` as a user runs it, on logs written from the simulator."""
import math

import numpy as np
import pytest
import yaml

from muaori_ros.io import messages as m, topics
from muaori_ros.io.bag import BagRecorder
from muaori_ros.io.pump_log import write_pump_log
from muaori_ros.paths import default_library_path
from tests.cli import muaori
from tests.sim_traces import THREE_GROUPS, simulate

DESIGN = THREE_GROUPS


@pytest.fixture(scope="module")
def trace():
    return simulate(DESIGN, seed=7, rate=20.0)


@pytest.fixture(scope="module")
def clean_log(trace, tmp_path_factory):
    return write_pump_log(tmp_path_factory.mktemp("logs") / "clean.csv", trace.t_s, trace.volume_ml,
                          trace.pressure_kpa)


@pytest.fixture(scope="module")
def first_snap_log(trace, tmp_path_factory):
    """The log up to 20 s past its first snap (the pump's start, one snap out): an eighth of
    the whole sweep, for what needs a start and a snap but not every threshold."""
    end = int(np.searchsorted(trace.t_s, trace.snaps[0].t_s)) + 2000
    return write_pump_log(tmp_path_factory.mktemp("logs") / "first.csv", trace.t_s[:end],
                          trace.volume_ml[:end], trace.pressure_kpa[:end])


@pytest.fixture(scope="module")
def outputs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("outputs")
    return folder / "pv.png", folder / "calibrated.yaml"


@pytest.fixture(scope="module")
def clean_report(clean_log, outputs):
    plot, library = outputs
    return muaori("replay", clean_log, "--design", DESIGN, "--json", "--plot", plot,
                  "--write-library", library, check_json=True)


def test_json_has_the_documented_fields(clean_report, trace):
    events = clean_report["events"]
    assert len(events) == len(trace.snaps) == 6
    for event, snap in zip(events, trace.snaps):
        assert {"t_s", "pressure_kpa", "direction", "group_delta_mm", "confidence"} <= set(event)
        assert event["direction"] == snap.direction and event["group_delta_mm"] == snap.delta_mm
        assert abs(event["t_s"] - snap.t_s) < 0.04 and 0.5 < event["confidence"] <= 1.0
        assert event["pressure_kpa"] == pytest.approx(snap.pressure_kpa, abs=0.4)
    assert clean_report["final_state"] == "s^{000}"
    assert set(clean_report["thresholds"]) == {"2", "3", "4"}
    for sides in clean_report["thresholds"].values():
        assert set(sides) == {"plus_kpa", "minus_kpa"}
        for side in sides.values():
            assert set(side) == {"mean", "std", "n", "standard_error", "written"}
            assert side["n"] == 1 and side["std"] is None and side["written"] is False
    assert clean_report["log"]["skipped_rows"] == 0 and clean_report["faults"] == []


def test_the_tube_is_estimated_from_the_log_when_not_given(clean_report, trace):
    tube = clean_report["tube"]
    assert tube["estimated_from_rate_changes"] >= 5
    assert tube["resistance_kpa_per_ml_min"] == pytest.approx(trace.resistance_kpa_per_ml_min, rel=0.1)
    assert tube["resistance_source"] == "estimated" and tube["tau_source"] == "estimated"


def test_the_table_says_where_r_and_tau_came_from_each(first_snap_log):
    # R given, tau not: tau is still the log's estimate, and the line says so (it said
    # "(given)" after tau, meaning R). The pump's start is all the estimate needs.
    given_r = muaori("replay", first_snap_log, "--design", DESIGN, "--tube-resistance", "0.1")
    assert given_r.returncode == 0
    assert "kPa per mL/min (given), tau = " in given_r.stdout and " ms (estimated);" in given_r.stdout
    both = muaori("replay", first_snap_log, "--design", DESIGN, "--tube-resistance", "0.1",
                  "--tube-tau-ms", "30")
    assert "(given), tau = 30.0 ms (given);" in both.stdout


def test_a_damaged_log_is_reported_row_by_row_and_gives_the_same_snaps(trace, clean_report, tmp_path):
    lines = [f"{t!r},{v!r},{p!r}" for t, v, p in zip(trace.t_s.tolist(), trace.volume_ml.tolist(),
                                                       trace.pressure_kpa.tolist())]
    damaged = lines[:1000] + [lines[999]] + lines[1000:2000] + ["1.5,nan,3.0"] + lines[2000:3000]
    damaged += [lines[2500]] + lines[3000:40000] + lines[40300:]      # duplicate, back, 3 s gap
    text = "t_s,volume_ml,pressure_kpa\n" + "\n".join(damaged) + "\n" + lines[-1][:-3]
    path = tmp_path / "damaged.csv"
    path.write_text(text)
    report = muaori("replay", path, "--design", DESIGN, "--json", check_json=True)
    assert report["log"]["problem_counts"] == {"duplicate": 1, "non_finite": 1, "out_of_order": 1,
                                               "truncated": 1, "gap": 1}
    assert report["log"]["skipped_rows"] == 4
    clean = [(e["direction"], e["group_delta_mm"], round(e["t_s"], 2)) for e in clean_report["events"]]
    assert [(e["direction"], e["group_delta_mm"], round(e["t_s"], 2)) for e in report["events"]] == clean


def test_a_log_without_the_columns_exits_2_with_one_line(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("time,p\n0,1\n")
    result = muaori("replay", path, "--design", DESIGN)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "missing column(s) t_s, volume_ml, pressure_kpa (header has time, p)" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_a_noise_of_zero_exits_2_with_one_line(clean_log):
    # z is a step over its noise: 0 would divide by it (an internal error before this).
    result = muaori("replay", clean_log, "--design", DESIGN, "--noise-kpa", "0")
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "--noise-kpa must be a finite number > 0, got 0" in result.stderr


def test_a_noise_too_small_for_the_fits_is_floored(tmp_path):
    # 1e-20 kPa: the fits' normal equations square it, and the residual resistance's was
    # singular on this simulated log (an internal error before the floor).
    log = tmp_path / "sim.csv"
    assert muaori("sim", "paper_3unit", "--seed", "3", "--csv", log).returncode == 0
    tiny = muaori("replay", log, "--design", "paper_3unit", "--noise-kpa", "1e-20")
    assert tiny.returncode == 0, tiny.stderr
    assert "Traceback" not in tiny.stderr and "internal error" not in tiny.stderr


def test_the_plot_and_the_calibrated_library_are_written(clean_report, outputs):
    plot, library = outputs
    assert clean_report["library_written"] == str(library)
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and plot.stat().st_size > 20_000
    # One sweep gives one snap per group and direction: no spread, so nothing is replaced yet
    # (the entries, not the comments: those of the shipped library are kept).
    written = yaml.safe_load(library.read_text())["module_types"]
    shipped = yaml.safe_load(default_library_path().read_text())["module_types"]
    assert written == shipped
    assert not any(isinstance(side, dict) and side.get("source") == "calibrated"
                   for entry in written.values()
                   for side in entry.get("thresholds_kpa", {}).values())
    states = muaori("states", DESIGN, "--library", library, "--json", check_json=True)
    assert len(states["states"]) == 8


def test_the_table_names_the_snaps_and_the_final_state(first_snap_log):
    result = muaori("replay", first_snap_log, "--design", DESIGN)
    assert result.returncode == 0, result.stderr
    assert "final state s^{100}" in result.stdout and "Delta mm" in result.stdout
    assert "samples from" in result.stderr


def test_a_bag_replays_like_the_csv(trace, clean_report, tmp_path):
    # The inflation half of the log (the three snaps out), as the pressure and pump nodes
    # publish it: a reading per sample, a pump status with its flow rate every 20 samples.
    bag = tmp_path / "run"
    recorder = BagRecorder(bag)
    end = int(np.searchsorted(trace.t_s, trace.snaps[2].t_s)) + 3000
    flow = np.diff(trace.volume_ml, append=trace.volume_ml[-1]) / 0.01 * 60.0
    for k in range(end):
        t, v, p = float(trace.t_s[k]), float(trace.volume_ml[k]), float(trace.pressure_kpa[k])
        stamp = int(round(t * 1e9))
        if k % 20 == 0 or abs(flow[k] - flow[k - 1]) > 0.01:
            state = "infusing" if flow[k] > 0 else "withdrawing" if flow[k] < 0 else "idle"
            recorder.write(topics.PUMP_STATUS, stamp,
                           m.serialize(m.pump_status(t, state, float(flow[k]), v), m.PUMP_STATUS))
        recorder.write(topics.PRESSURE, stamp, m.serialize(m.gauge_pressure(t, p), m.GAUGE_PRESSURE))
    recorder.write(topics.PRESSURE, stamp + 1000,
                   m.serialize(m.gauge_pressure(t + 1e-6, math.nan, status="saturated_high"),
                               m.GAUGE_PRESSURE))
    recorder.close()
    report = muaori("replay", bag, "--design", DESIGN, "--json", check_json=True)
    assert report["log"]["problem_counts"].get("non_finite") == 1
    expected = clean_report["events"][:3]
    assert [(e["direction"], e["group_delta_mm"]) for e in report["events"]] == \
        [(e["direction"], e["group_delta_mm"]) for e in expected]
    assert np.allclose([e["t_s"] for e in report["events"]], [e["t_s"] for e in expected], atol=0.03)
    assert report["final_state"] == "s^{111}"


def test_two_logs_are_calibrated_together_into_a_library(trace, clean_log, tmp_path, library):
    from sim_driver.sensor import SensorModel
    again = SensorModel(output="analog", adc_bits=10, noise_kpa=0.1, seed=99).read(
        np.arange(len(trace.t_s)), trace.t_s, trace.true_sensor_kpa)
    second = write_pump_log(tmp_path / "second.csv", trace.t_s, trace.volume_ml, again.pressure_kpa)
    out = tmp_path / "calibrated.yaml"
    report = muaori("replay", clean_log, second, "--design", DESIGN, "--json", "--write-library", out,
                    check_json=True)
    assert [entry["events"] for entry in report["logs"]] == [6, 6]
    assert [e["log"] for e in report["events"]] == [0] * 6 + [1] * 6
    truth = dict(zip(trace.plant.delta_mm, trace.plant.thresholds_kpa))
    for delta, sides in report["thresholds"].items():
        plus, minus = truth[int(delta)]
        assert sides["plus_kpa"]["n"] == 2 and sides["minus_kpa"]["n"] == 2
        spread = library.module_type(int(delta)).p_plus.spread_kpa
        assert abs(sides["plus_kpa"]["mean"] - plus) < spread
        assert abs(sides["minus_kpa"]["mean"] - minus) < spread
    # Two snaps per threshold are not enough to replace the library's (at least three): the
    # report says so, and the library written keeps the shipped numbers.
    assert not any(side["written"] for sides in report["thresholds"].values() for side in sides.values())
    calibrated = muaori("states", DESIGN, "--library", out, "--json", check_json=True)
    assert calibrated["thresholds_kpa"][0]["plus"] == pytest.approx(library.module_type(2).p_plus.mean_kpa)
    assert "source: calibrated" not in out.read_text().split("\n", 2)[2]


def test_a_folder_of_csv_logs_replays_as_its_csv_files(clean_log, clean_report):
    report = muaori("replay", clean_log.parent, "--design", DESIGN, "--json", check_json=True)
    assert [entry["path"] for entry in report["logs"]] == [str(clean_log)]
    assert report["events"] == [{**event, "log": 0} for event in clean_report["events"]]


def test_a_folder_that_is_neither_a_bag_nor_csv_logs_is_one_clear_line(tmp_path):
    (tmp_path / "notes.txt").write_text("not a log\n")
    result = muaori("replay", tmp_path, "--design", DESIGN)
    assert result.returncode == 2 and result.stderr.count("\n") == 1, result.stderr
    assert "not a rosbag2 bag (no metadata.yaml / .mcap)" in result.stderr
    assert "pass the CSV files" in result.stderr and "not closed" not in result.stderr


@pytest.fixture(scope="module")
def sweep_run(tmp_path_factory):
    """The shipped sweep scene run once (as `muaori run sweep` runs it, in this process)."""
    from muaori_ros.runner import run_scene
    from muaori_ros.scene import load_scene
    return run_scene(load_scene("sweep"), tmp_path_factory.mktemp("sweep") / "run")


def test_the_sweep_scenes_bag_replays_to_the_simulators_snaps_and_nothing_at_the_stop(sweep_run):
    # A real simulated run: the sweep ends with a stop after its return to 0, where the pump's
    # stop status carries the volume of its previous poll. Carried forward, that volume made
    # a flow spike the detector took for a 5th snap (+ at -2.76 kPa) and a belief fault.
    from muaori_ros.io.bag import read_bag
    run = sweep_run
    simulated = [logged.decode() for logged in read_bag(run["bag"])
                 if logged.topic == topics.SIM_SNAP_EVENTS.name]
    times = [s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec for s in simulated]
    report = muaori("replay", run["bag"], "--design", "paper_2unit", "--json", check_json=True)
    assert report["faults"] == []
    assert report["final_state"] == "s^{00}"
    assert len(report["events"]) == len(simulated) == 4
    assert np.allclose([e["t_s"] for e in report["events"]], times, atol=0.1)
    assert [e["direction"] for e in report["events"]] == ["+", "+", "-", "-"]
    # Readings before the pump's first status are not bad rows.
    assert report["log"]["skipped_rows"] == 0
    assert report["log"]["before_first_status"] >= 1


def test_a_bag_cut_in_half_is_replayed_up_to_its_cut_and_says_so(sweep_run, tmp_path):
    # A recording killed mid-run: its .mcap ends in the middle of a record and has no
    # footer (nor a metadata.yaml). Replay reads what is whole and reports the cut, in the
    # table and in the JSON, not as a logger warning on stderr.
    from pathlib import Path
    whole = next(Path(sweep_run["bag"]).glob("*.mcap")).read_bytes()
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "cut.mcap").write_bytes(whole[: len(whole) // 2])
    before = (cut / "cut.mcap").read_bytes()
    report = muaori("replay", cut, "--design", "paper_2unit", "--json", check_json=True)
    problems = report["logs"][0]["problems"] if "logs" in report else report["log"]["problems"]
    assert [p["kind"] for p in problems if p["kind"] == "unclosed"] == ["unclosed"]
    table = muaori("replay", cut, "--design", "paper_2unit")
    assert table.returncode == 0 and "was not closed (the recording was cut off)" in table.stdout
    assert "not closed" not in table.stderr, table.stderr
    assert (cut / "cut.mcap").read_bytes() == before

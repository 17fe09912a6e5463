"""The replay node: original timing with rate, start offset and loop, from CSV logs and bags."""
import pytest

from muaori_ros.errors import LogError, ParameterError
from muaori_ros.io import messages as m, topics
from muaori_ros.io.bag import BagRecorder
from muaori_ros.nodes.replay import ReplayNode
from muaori_ros.runtime.local import LocalGraph


class Recorder:
    def __init__(self, rt):
        self.pressures, self.status = [], []
        rt.subscription(topics.PRESSURE, lambda msg: self.pressures.append(
            (rt.now_s(), m.read_gauge_pressure(msg).pressure_kpa)))
        rt.subscription(topics.PUMP_STATUS, lambda msg: self.status.append(m.read_pump_status(msg)))


def run_replay(parameters, seconds):
    graph = LocalGraph(parameters={"replay": parameters})
    recorder = graph.add_node(Recorder, "recorder")
    replay = graph.add_node(ReplayNode, "replay")
    graph.run_until(seconds)
    return recorder, replay


@pytest.fixture
def csv_log(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("t_s,volume_ml,pressure_kpa\n10,0,0\n11,0.5,1\n12.5,1.0,2\n14,1.0,3\nbad,row\n")
    return path


def test_a_csv_log_replays_at_its_original_times(csv_log):
    recorder, replay = run_replay({"log": str(csv_log)}, 10.0)
    assert recorder.pressures == [(0.0, 0.0), (1.0, 1.0), (2.5, 2.0), (4.0, 3.0)]
    assert [s.pumped_volume_ml for s in recorder.status] == pytest.approx([0, 0.5, 1.0, 1.0])
    # each status states the rate from its row to the next, as a pump's status does
    assert [(s.state, s.flow_ml_min) for s in recorder.status] == \
        [("infusing", pytest.approx(30.0)), ("infusing", pytest.approx(20.0)), ("idle", 0.0), ("idle", 0.0)]
    assert replay.finished and any("line 6" in note for note in replay.notes)


def test_rate_and_start_offset_rescale_and_skip(csv_log):
    recorder, _ = run_replay({"log": str(csv_log), "rate": 2.0, "start_offset_s": 1.0}, 10.0)
    assert [t for t, _ in recorder.pressures] == [0.0, 0.75, 1.5]
    assert [p for _, p in recorder.pressures] == [1.0, 2.0, 3.0]


def test_loop_starts_again_one_sample_gap_after_the_end(csv_log):
    recorder, replay = run_replay({"log": str(csv_log), "loop": True}, 11.0)
    times = [t for t, _ in recorder.pressures]
    assert times[:6] == [0.0, 1.0, 2.5, 4.0, 5.5, 6.5]   # span 4 s + median gap 1.5 s
    assert replay.loops_done == 2 and not replay.finished


def test_a_bag_replays_on_its_topics_with_its_timing(tmp_path):
    recorder = BagRecorder(tmp_path / "bag")
    for i, t in enumerate((100.0, 100.2, 101.0)):
        recorder.write(topics.PRESSURE, int(t * 1e9), m.serialize(m.gauge_pressure(t, float(i))))
    recorder.close()
    got, _ = run_replay({"log": str(tmp_path / "bag")}, 5.0)
    assert [t for t, _ in got.pressures] == pytest.approx([0.0, 0.2, 1.0])
    assert [p for _, p in got.pressures] == [0.0, 1.0, 2.0]


@pytest.mark.parametrize("parameters, error", [
    ({}, ParameterError), ({"rate": 0.0}, ParameterError), ({"start_offset_s": -1.0}, ParameterError),
    ({"format": "xls"}, ParameterError), ({"start_offset_s": 100.0}, LogError),
])
def test_bad_replay_parameters_are_refused(csv_log, parameters, error):
    with pytest.raises(error):
        run_replay({"log": str(csv_log), **parameters} if parameters else {}, 1.0)

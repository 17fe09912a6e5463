"""Bags: recorded by the local runtime, read back by rosbags, salvaged when cut short."""
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml
from rosbags.rosbag2 import Reader

from muaori_ros.errors import BagError
from muaori_ros.io import messages as m, topics
from muaori_ros.io.bag import BagRecorder, bag_topics, is_complete, read_bag, repair_bag
from muaori_ros.runtime.local import LocalGraph

ROOT = Path(__file__).resolve().parent.parent


class Sensor:
    def __init__(self, rt):
        pressure, status = rt.publisher(topics.PRESSURE), rt.publisher(topics.PUMP_STATUS)
        self.n = 0

        def tick():
            self.n += 1
            pressure.publish(m.gauge_pressure(rt.now_s(), 0.1 * self.n))
            if self.n % 10 == 0:
                status.publish(m.pump_status(rt.now_s(), "infusing", 10.0, self.n / 60))
        rt.timer(0.01, tick)


def record(path, seconds=2.0):
    recorder = BagRecorder(path)
    graph = LocalGraph(recorder=recorder)
    graph.add_node(Sensor, "sensor")
    graph.run_until(seconds)
    recorder.close()
    return graph


def test_a_recorded_bag_reads_back_with_plain_rosbags_every_message_decoding(tmp_path):
    graph = record(tmp_path / "run")
    seen = {}
    with Reader(tmp_path / "run") as reader:
        for connection, t_ns, data in reader.messages():
            message = m.typestore().deserialize_cdr(data, connection.msgtype)
            assert m.stamp_ns(message.header.stamp) == t_ns
            assert t_ns >= seen.get(connection.topic, -1), "timestamps must not go back per topic"
            seen[connection.topic] = t_ns
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts == {"/muaori/pressure": 200, "/muaori/pump/status": 20} == dict(graph.counts)


def test_the_bag_records_each_topics_offered_qos_in_metadata(tmp_path):
    record(tmp_path / "run", 0.1)
    info = yaml.safe_load((tmp_path / "run" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["storage_identifier"] == "mcap"
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"][0]
           for t in info["topics_with_message_count"]}
    assert qos["/muaori/pressure"]["reliability"] == "best_effort"
    assert qos["/muaori/pump/status"]["durability"] == "transient_local"
    assert {t.name: t.qos[0] for t in bag_topics(tmp_path / "run")}["/muaori/pressure"] == topics.PRESSURE.qos


CHILD = textwrap.dedent("""
    import sys
    sys.path.insert(0, {root!r})
    from muaori_ros.io import messages as m, topics
    from muaori_ros.io.bag import BagRecorder
    from muaori_ros.runtime.local import LocalGraph

    class Announcing(BagRecorder):
        def write(self, topic, t_ns, data):
            super().write(topic, t_ns, data)
            self.written = getattr(self, "written", 0) + 1
            print(self.written, flush=True)   # only after write() returned

    class Counter:
        def __init__(self, rt):
            pub = rt.publisher(topics.PUMP_COMMAND)
            self.n = 0
            def tick():
                self.n += 1
                pub.publish(m.pump_command(rt.now_s(), "flow", float(self.n)))
            rt.timer(0.01, tick)

    graph = LocalGraph(recorder=Announcing({bag!r}))
    graph.add_node(Counter, "counter")
    graph.run_until(600.0)   # 60000 messages: far more than the parent lets it write
""")


@pytest.mark.parametrize("kill_after", [1, 37, 400])
def test_a_bag_cut_by_sigkill_still_yields_every_message_written_before_the_cut(tmp_path, kill_after):
    bag = tmp_path / "cut"
    child = subprocess.Popen([sys.executable, "-c", CHILD.format(root=str(ROOT), bag=str(bag))],
                             stdout=subprocess.PIPE, text=True)
    try:
        announced = 0
        for line in child.stdout:
            announced = int(line)
            if announced >= kill_after:
                os.kill(child.pid, signal.SIGKILL)
                break
    finally:
        child.kill()
        child.wait(timeout=30)
    assert child.returncode == -signal.SIGKILL
    assert not is_complete(bag)
    flows = [m.read_pump_command(message.decode()).flow_ml_min for message in read_bag(bag)]
    assert len(flows) >= announced
    assert flows == pytest.approx([float(i) for i in range(1, len(flows) + 1)])


def test_a_repaired_bag_is_complete_and_opens_with_rosbags(tmp_path):
    record(tmp_path / "run", 1.0)
    mcap = tmp_path / "run" / "run.mcap"
    data = mcap.read_bytes()
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "cut.mcap").write_bytes(data[: len(data) // 3])
    kept = len(list(read_bag(cut)))
    assert 0 < kept < 110
    assert repair_bag(cut) == kept
    assert is_complete(cut) and (cut / "cut.mcap.cut").exists()
    with Reader(cut) as reader:
        assert sum(c.msgcount for c in reader.connections) == kept
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    assert qos["/muaori/pressure"][0].depth == topics.PRESSURE.qos.depth


def test_reading_something_that_is_not_a_bag_is_a_clear_error(tmp_path):
    with pytest.raises(BagError, match="not a rosbag2 bag directory"):
        list(read_bag(tmp_path / "nothing"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="no .mcap"):
        list(read_bag(tmp_path / "empty"))
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "junk.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(BagError, match="bad magic"):
        list(read_bag(tmp_path / "junk"))


def test_a_recorder_refuses_to_overwrite_an_existing_bag(tmp_path):
    (tmp_path / "run").mkdir()
    with pytest.raises(BagError, match="cannot create"):
        BagRecorder(tmp_path / "run")


def test_any_cut_of_a_recorded_file_yields_a_prefix_of_its_messages(tmp_path):
    record(tmp_path / "run", 0.3)
    full = [(x.topic, x.t_ns, x.data) for x in read_bag(tmp_path / "run")]
    data = (tmp_path / "run" / "run.mcap").read_bytes()
    seen = set()
    for n, cut in enumerate(range(8, len(data), 53)):
        bag = tmp_path / f"c{n}"
        bag.mkdir()
        (bag / f"c{n}.mcap").write_bytes(data[:cut])
        got = [(x.topic, x.t_ns, x.data) for x in read_bag(bag)]
        assert got == full[:len(got)]
        seen.add(len(got))
    assert min(seen) == 0 and max(seen) == len(full)

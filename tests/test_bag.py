"""Bags: recorded by the local runtime, read back by rosbags, salvaged when cut short."""
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml
from rosbags.rosbag2 import Reader, StoragePlugin, Writer

from muaori_ros.errors import BagError
from muaori_ros.io import messages as m, topics
from muaori_ros.io.bag import FLUSH_MESSAGES, BagRecorder, bag_topics, is_complete, read_bag, repair_bag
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


def record(path, seconds=2.0, **flushing):
    recorder = BagRecorder(path, **flushing)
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


def test_the_recorder_writes_the_file_rosbags_own_writer_writes(tmp_path):
    """The recorder packs mcap message records itself and keeps rosbags' bookkeeping
    (bag.py): the same bytes, as rosbags' writer with one chunk for the whole run, and the
    same metadata.yaml, its time span included."""
    ours_path, theirs_path = tmp_path / "ours" / "run", tmp_path / "theirs" / "run"
    ours_path.parent.mkdir(), theirs_path.parent.mkdir()
    record(ours_path, flush_messages=10**9, flush_s=1e9)
    with Reader(ours_path) as reader:
        connections = [(c.topic, c.msgtype, c.ext.offered_qos_profiles) for c in reader.connections]
        recorded = [(c.topic, t_ns, bytes(data)) for c, t_ns, data in reader.messages()]
    with Writer(theirs_path, version=Writer.VERSION_LATEST,
                storage_plugin=StoragePlugin.MCAP) as writer:
        added = {topic: writer.add_connection(topic, msgtype, typestore=m.typestore(),
                                              offered_qos_profiles=qos)
                 for topic, msgtype, qos in connections}
        for topic, t_ns, data in recorded:
            writer.write(added[topic], t_ns, data)
    ours, theirs = ((path / "run.mcap").read_bytes() for path in (ours_path, theirs_path))
    assert len(recorded) == 220 and ours == theirs
    span = yaml.safe_load((ours_path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert span["starting_time"]["nanoseconds_since_epoch"] == 10_000_000          # the first sample
    assert span["duration"]["nanoseconds"] == 1_990_000_000
    assert (ours_path / "metadata.yaml").read_text() == (theirs_path / "metadata.yaml").read_text()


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
            # only after write() returned: written so far, and flushed to the OS so far
            print(self.written, self.durable, flush=True)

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


@pytest.mark.parametrize("kill_after", [1, 37, 400, 3000])
def test_a_bag_cut_by_sigkill_loses_at_most_the_pending_batch(tmp_path, kill_after):
    """Everything flushed before the kill is read back, in order, and what is lost is at
    most the batch still pending (FLUSH_MESSAGES), whatever the machine's speed."""
    bag = tmp_path / "cut"
    child = subprocess.Popen([sys.executable, "-c", CHILD.format(root=str(ROOT), bag=str(bag))],
                             stdout=subprocess.PIPE, text=True)
    try:
        announced = durable = 0
        for line in child.stdout:
            announced, durable = map(int, line.split())
            if announced >= kill_after:
                os.kill(child.pid, signal.SIGKILL)
                break
    finally:
        child.kill()
        child.wait(timeout=30)
    assert child.returncode == -signal.SIGKILL
    assert not is_complete(bag)
    assert announced - durable < FLUSH_MESSAGES    # the bound holds at the moment of the kill
    flows = [m.read_pump_command(message.decode()).flow_ml_min for message in read_bag(bag)]
    assert len(flows) >= durable
    assert announced - len(flows) < FLUSH_MESSAGES
    assert flows == pytest.approx([float(i) for i in range(1, len(flows) + 1)])
    if kill_after > FLUSH_MESSAGES:
        assert durable > 0   # batches do reach the disk while the run goes on


def test_a_recorder_flushes_a_batch_once_it_is_full_and_a_short_one_when_asked(tmp_path):
    recorder = BagRecorder(tmp_path / "run", flush_messages=10, flush_s=3600.0)
    for k in range(25):
        recorder.write(topics.PUMP_COMMAND, k, m.serialize(m.pump_command(k * 0.1, "flow", 1.0)))
    assert recorder.durable == 20            # two full batches, five pending
    recorder.flush()
    assert recorder.durable == 25
    recorder.close()
    assert len(list(read_bag(tmp_path / "run"))) == 25


def test_a_wall_clock_graph_flushes_the_recorder_before_it_waits(tmp_path):
    from muaori_ros.runtime.local import WallClock
    recorder = BagRecorder(tmp_path / "run", flush_messages=1000, flush_s=3600.0)

    class FakeTime:                       # sleep advances this clock: no real waiting
        def __init__(self):
            self.ns = 0
        def time_ns(self):
            return self.ns
        def monotonic_ns(self):
            return self.ns
        def sleep(self, s):
            self.ns += int(s * 1e9)

    graph = LocalGraph(recorder=recorder, clock=WallClock(FakeTime()))
    publisher = None

    def node(rt):
        nonlocal publisher
        publisher = rt.publisher(topics.PUMP_COMMAND)
        rt.timer(0.5, lambda: publisher.publish(m.pump_command(rt.now_s(), "stop")))
    graph.add_node(node, "n")
    graph.run_until(0.75)                 # one tick at 0.5 s, then an idle wait to 0.75 s
    assert recorder.counts[topics.PUMP_COMMAND.name] == 1 and recorder.durable == 1
    recorder.close()


def test_a_repaired_bag_is_complete_and_opens_with_rosbags(tmp_path):
    record(tmp_path / "run", 1.0, flush_messages=8)   # small batches: a cut keeps some whole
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

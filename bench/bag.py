"""What the durable bag costs: per-message flushed chunks against rosbags' buffered writer.

Baseline in the same run: rosbags' own mcap writer (1 MiB chunks, nothing on disk until a
chunk fills, nothing readable without close). Measured: write throughput, file size per
message, and how many messages a reader gets back when the writer dies before close (the
reason for paying). Also the local runtime's publish-to-callback cost with and without the
recorder. Run: `PYTHONPATH=. python3 bench/bag.py [--messages N]`.
"""
from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer

from bench.common import best_time, print_table, write_results
from muaori_ros.io import messages as m, topics
from muaori_ros.io.bag import BagRecorder, read_bag
from muaori_ros.runtime.local import LocalGraph


def payloads(n: int) -> list[bytes]:
    return [m.serialize(m.gauge_pressure(i * 0.01, 0.01 * i, 0.01)) for i in range(n)]


def write_durable(path: Path, data: list[bytes], close: bool = True) -> None:
    recorder = BagRecorder(path)
    for i, payload in enumerate(data):
        recorder.write(topics.PRESSURE, i * 10_000_000, payload)
    if close:
        recorder.close()


def write_buffered(path: Path, data: list[bytes], close: bool = True) -> None:
    writer = Writer(path, version=Writer.VERSION_LATEST, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    connection = writer.add_connection(topics.PRESSURE.name, topics.PRESSURE.type,
                                       typestore=m.typestore(),
                                       offered_qos_profiles=[topics.PRESSURE.qos.to_bag()])
    for i, payload in enumerate(data):
        writer.write(connection, i * 10_000_000, payload)
    if close:
        writer.close()
    else:
        writer.storage.bio.flush()   # what a killed process leaves: the OS has what was written


def recovered(path: Path) -> int:
    try:
        return sum(1 for _ in read_bag(path))
    except Exception:  # noqa: BLE001 - the baseline's cut file may not even scan
        return 0


class Talker:
    def __init__(self, rt):
        pub = rt.publisher(topics.PRESSURE)
        rt.timer(0.01, lambda: pub.publish(m.gauge_pressure(rt.now_s(), 1.0)))


class Listener:
    def __init__(self, rt):
        rt.subscription(topics.PRESSURE, lambda msg: None)


def graph_run(n: int, root: Path | None) -> None:
    recorder = BagRecorder(root / f"g{time.perf_counter_ns()}") if root else None
    graph = LocalGraph(recorder=recorder)
    graph.add_node(Talker, "talker")
    graph.add_node(Listener, "listener")
    graph.run_until(n * 0.01)
    if recorder:
        recorder.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--messages", type=int, default=20000)
    args = parser.parse_args()
    n = args.messages
    data = payloads(n)
    root = Path(tempfile.mkdtemp(prefix="muaori-bench-bag-"))
    rows = []
    try:
        for name, write in (("rosbags buffered (baseline)", write_buffered),
                            ("durable, chunk per message", write_durable)):
            counter = iter(range(10**6))
            seconds = best_time(lambda: write(root / f"{name[:4]}{next(counter)}", data), repeats=3)
            full = root / f"{name[:4]}-size"
            write(full, data)
            size = sum(f.stat().st_size for f in full.iterdir())
            cut = root / f"{name[:4]}-cut"
            write(cut, data, close=False)
            rows.append({"writer": name, "messages": n, "us_per_message": 1e6 * seconds / n,
                         "bytes_per_message": size / n,
                         "recovered_without_close": recovered(cut)})
        graph_rows = []
        for label, bag_root in (("local graph, no recorder", None), ("local graph, recording", root)):
            seconds = best_time(lambda: graph_run(n, bag_root), repeats=3)
            graph_rows.append({"run": label, "messages": n, "us_per_message": 1e6 * seconds / n})
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print_table(rows, [("writer", ""), ("messages", "d"), ("us_per_message", ".1f"),
                       ("bytes_per_message", ".1f"), ("recovered_without_close", "d")])
    print()
    print_table(graph_rows, [("run", ""), ("messages", "d"), ("us_per_message", ".1f")])
    print(f"\nresults: {write_results('bag', rows, {'graph': graph_rows})}")


if __name__ == "__main__":
    main()

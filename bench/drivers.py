"""Driver costs: reply parsing and bridge-line parsing against a bare split, and pump command
round trips byte level vs over a real PTY, with and without the XON that ends a reply early.

Usage: python bench/drivers.py    (prints two tables, writes bench/results/drivers.json)
"""
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
os.environ.setdefault("OMP_NUM_THREADS", "1")

from bench.common import best_time, print_table, write_results  # noqa: E402
from muaori_ros.drivers import harvard_protocol as hp  # noqa: E402
from muaori_ros.drivers.asdx_bridge import (BridgeFormat, PressureSensorReader,  # noqa: E402
                                            encode_header, encode_sample)
from muaori_ros.drivers.harvard_pump import open_pump  # noqa: E402
from muaori_ros.drivers.serial_link import SerialLink  # noqa: E402
from sim_driver.pump_twin import UltraPumpTwin  # noqa: E402
from tests.twin_rig import make_plant, port_for  # noqa: E402

REPLY = b"\nA: 10.000 ml/min\r\nB: 2.5000 ml/min\r\n>"
N_LINES = 2000


def parsing_rows() -> list[dict]:
    fmt = BridgeFormat()
    stream = encode_header(fmt) + b"".join(encode_sample(fmt, i * 10, 400 + i % 300) for i in range(N_LINES))
    reader = PressureSensorReader(SerialLink("loop://"))
    per_reply = best_time(lambda: [hp.parse_reply(REPLY) for _ in range(1000)]) / 1000
    split_reply = best_time(lambda: [REPLY.split(b"\n") for _ in range(1000)]) / 1000
    per_line = best_time(lambda: reader.feed(stream), repeats=3) / N_LINES
    split_line = best_time(lambda: [l.split(b",") for l in stream.split(b"\n")], repeats=3) / N_LINES
    reader.close()
    return [{"work": "pump reply (2 axis lines)", "baseline": "bytes.split", "us": per_reply * 1e6,
             "baseline_us": split_reply * 1e6, "ratio": per_reply / split_reply},
            {"work": "bridge sample line (checksum)", "baseline": "bytes.split", "us": per_line * 1e6,
             "baseline_us": split_line * 1e6, "ratio": per_line / split_line}]


def round_trip_ms(transport: str, poll_mode: bool, n: int = 40) -> float:
    twin = UltraPumpTwin(make_plant(time_scale=1.0), poll_mode=poll_mode)
    with port_for(twin, transport) as (port, _):
        with open_pump(port, "ultra", timeout_s=1.0) as pump:
            times = []
            for _ in range(n):
                start = time.perf_counter()
                pump.volumes()  # two commands
                times.append((time.perf_counter() - start) / 2)
    return statistics.median(times) * 1e3


def round_trip_rows() -> list[dict]:
    rows = []
    for transport in ("direct", "pty"):
        for poll_mode in (False, True):
            rows.append({"transport": transport, "reply_end": "XON" if poll_mode else "settle 30 ms",
                         "median_ms": round_trip_ms(transport, poll_mode)})
    base = rows[0]["median_ms"]
    for row in rows:
        row["vs_direct_settle"] = row["median_ms"] / base
    return rows


def main() -> None:
    parsing = parsing_rows()
    print_table(parsing, [("work", ""), ("us", ".2f"), ("baseline", ""), ("baseline_us", ".2f"),
                          ("ratio", ".1f")])
    print()
    trips = round_trip_rows()
    print_table(trips, [("transport", ""), ("reply_end", ""), ("median_ms", ".2f"),
                        ("vs_direct_settle", ".2f")])
    print(f"results: {write_results('drivers', parsing + trips)}")


if __name__ == "__main__":
    main()

"""Node `replay`: publishes a logged run again with its original timing.

Reads a rosbag2 bag (ours or one from `ros2 bag record`; every topic whose type the typestore
knows) or a CSV pump log (pressure -> /muaori/pressure, pumped volume -> /muaori/pump/status).
`rate` scales time (2 = twice as fast), `start_offset_s` skips the log's first seconds, `loop`
starts again after the end, `topics` picks some (replay a run's sensor and pump topics into a
live estimator without its recorded beliefs). Header stamps are set to the replay clock (`restamp`), so
downstream nodes see a consistent time base.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import units
from ..errors import LogError, MessageError, ParameterError
from ..io import messages, topics
from ..io.bag import bag_topics, read_bag
from ..io.pump_log import PumpLogColumns, read_pump_log
from ..runtime.port import Runtime, Topic
from ..runtime.qos import COMMANDS
from .sim_clock import SimClockRuntime

NODE_NAME = "replay"
CLOCK_PERIOD_S = 0.01      # with publish_clock: the step of the replay's own /clock


@dataclass(frozen=True)
class LoggedMessage:
    t_s: float
    topic: Topic
    message: Any


def events_from_csv(path: Path, columns: PumpLogColumns) -> tuple[list[LoggedMessage], list[str]]:
    log = read_pump_log(path, columns)
    notes = [f"{path} line {n}: {why} (skipped)" for n, why in log.skipped]
    events: list[LoggedMessage] = []
    rows = log.rows
    flow = 0.0
    for i, row in enumerate(rows):
        # A pump status states the rate from its stamp on (what the pump was told to do next),
        # so each row's status carries the rate to the next row, not the one that led to it.
        if i + 1 < len(rows) and rows[i + 1].t_s > row.t_s:
            flow = units.flow_ml_min(rows[i + 1].volume_ml - row.volume_ml, rows[i + 1].t_s - row.t_s)
        state = "infusing" if flow > 0 else "withdrawing" if flow < 0 else "idle"
        events.append(LoggedMessage(row.t_s, topics.PRESSURE,
                                    messages.gauge_pressure(row.t_s, row.pressure_kpa)))
        events.append(LoggedMessage(row.t_s, topics.PUMP_STATUS,
                                    messages.pump_status(row.t_s, state, flow, row.volume_ml)))
    return events, notes


def events_from_bag(path: Path) -> tuple[list[LoggedMessage], list[str]]:
    known = {t.name: t for t in topics.TOPICS}
    replayable: dict[str, Topic] = {}
    notes = []
    for info in bag_topics(path):
        if info.name in known and known[info.name].type == info.type:
            replayable[info.name] = known[info.name]
        elif info.type in messages.typestore().fielddefs:
            qos = info.qos[0] if info.qos else COMMANDS
            replayable[info.name] = Topic(info.name, info.type, qos)
        else:
            notes.append(f"{path}: topic {info.name} ({info.type}) has a type this stack does "
                         "not know; not replayed")
    events = []
    for logged in read_bag(path):
        if logged.topic in replayable:
            try:
                message = logged.decode()
            except MessageError as exc:
                notes.append(f"{path}: a message on {logged.topic} does not decode ({exc}); skipped")
                continue
            events.append(LoggedMessage(units.ns_to_seconds(logged.t_ns), replayable[logged.topic], message))
    return events, notes


class ReplayNode:
    def __init__(self, rt: Runtime):
        log_path = rt.parameter("log", "", "rosbag2 bag directory or CSV pump log to replay")
        kind = rt.parameter("format", "auto", "auto (bag if a directory), bag or csv")
        self.rate = rt.parameter("rate", 1.0, "time scale: 2.0 replays twice as fast")
        publish_clock = rt.parameter(
            "publish_clock", False, "own the graph's time: /clock runs `rate` times the wall and "
            "stamps keep the log's spacing (other nodes: use_sim_time)")
        if publish_clock:
            if not (math.isfinite(self.rate) and self.rate > 0):
                raise ParameterError(f"node replay: rate must be > 0, got {self.rate}")
            # Faster than the wall on a clock of its own: downstream nodes see the log's own
            # time base (flows and stamps agree), only sooner.
            rt = SimClockRuntime(rt, CLOCK_PERIOD_S, self.rate)
            self.rate = 1.0
        self.rt = rt
        self.loop = rt.parameter("loop", False, "start again after the last message")
        self.offset_s = rt.parameter("start_offset_s", 0.0, "skip this many seconds of the log")
        self.restamp = rt.parameter("restamp", True, "set header stamps to the replay clock")
        only = rt.parameter("topics", "", "replay only these topics, comma-separated ('' = all), "
                                          "e.g. '/muaori/pressure, /muaori/pump/status'")
        columns = PumpLogColumns(
            rt.parameter("time_column", "t_s", "CSV column with the time"),
            rt.parameter("volume_column", "volume_ml", "CSV column with the pumped volume"),
            rt.parameter("pressure_column", "pressure_kpa", "CSV column with the gauge pressure"),
            rt.parameter("time_unit", "s", "unit of the time column: s, ms, us, min"),
            rt.parameter("volume_unit", "ml", "unit of the volume column: ml, ul, l, m3"),
            rt.parameter("pressure_unit", "kpa", "unit of the pressure column: kpa, pa, mbar, bar, psi"))
        if not log_path:
            raise ParameterError("node replay: parameter 'log' must name a bag or a CSV file")
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise ParameterError(f"node replay: rate must be > 0, got {self.rate}")
        if not (math.isfinite(self.offset_s) and self.offset_s >= 0):
            raise ParameterError(f"node replay: start_offset_s must be >= 0, got {self.offset_s}")
        path = Path(log_path)
        if kind == "auto":
            kind = "bag" if path.is_dir() else "csv"
        if kind not in ("bag", "csv"):
            raise ParameterError(f"node replay: format must be auto, bag or csv, got {kind!r}")
        events, self.notes = events_from_bag(path) if kind == "bag" else events_from_csv(path, columns)
        for note in self.notes:
            rt.logger.warning(note)
        wanted = {name.strip() for name in only.split(",") if name.strip()}
        if wanted:
            missing = wanted - {e.topic.name for e in events}
            if missing:
                raise ParameterError(f"node replay: {path} holds no {', '.join(sorted(missing))} "
                                     "(parameter 'topics')")
            events = [e for e in events if e.topic.name in wanted]
        events.sort(key=lambda e: e.t_s)
        if events:
            start = events[0].t_s + self.offset_s
            events = [e for e in events if e.t_s >= start]
        if not events:
            raise LogError(f"{path}: nothing to replay after {self.offset_s:g} s")
        self.events = events
        self.t0 = events[0].t_s
        gaps = sorted(b.t_s - a.t_s for a, b in zip(events, events[1:]) if b.t_s > a.t_s)
        # A loop lasts the log plus one typical sample gap, so its last and first messages
        # do not land on the same instant.
        self.loop_span_s = (events[-1].t_s - self.t0) + (gaps[len(gaps) // 2] if gaps else 1.0)
        self.publishers = {}
        for event in events:
            if event.topic.name not in self.publishers:
                self.publishers[event.topic.name] = rt.publisher(event.topic)
        self.published = 0
        self.loops_done = 0
        self.finished = False
        self._index = 0
        self._loop_start_s = rt.now_s()
        self._timer = None
        self._advance()

    def _due_s(self, index: int) -> float:
        return self._loop_start_s + (self.events[index].t_s - self.t0) / self.rate

    def _advance(self) -> None:
        """Publish whatever is due now, then arm a one-shot timer for the next message."""
        while True:
            if self._index == len(self.events):
                if not self.loop:
                    self.finished = True
                    self.rt.logger.info(f"replay finished: {self.published} messages")
                    return
                self.loops_done += 1
                self._index = 0
                self._loop_start_s += self.loop_span_s / self.rate
            delay = self._due_s(self._index) - self.rt.now_s()
            if delay > 1e-9:
                self._timer = self.rt.timer(delay, self._on_timer)
                return
            event = self.events[self._index]
            message = messages.restamped(event.message, self.rt.now_s()) if self.restamp else event.message
            self.publishers[event.topic.name].publish(message)
            self.published += 1
            self._index += 1

    def _on_timer(self) -> None:
        self._timer.cancel()
        self._advance()


def main(args: list[str] | None = None) -> int:
    from ..runtime.ros import run_node
    return run_node(ReplayNode, NODE_NAME, args)


if __name__ == "__main__":
    import sys
    sys.exit(main())

"""rosbag2 bags (mcap storage) written and read with rosbags, and salvage of bags cut short.

Durability: rosbags' mcap writer keeps up to 1 MiB of messages in an in-memory chunk and
writes the summary and metadata.yaml only on close, so a killed process loses the pending
chunk and leaves a file no reader opens. `BagRecorder` instead closes the chunk and flushes
it to the operating system in small batches: after `flush_messages` messages (256), or
when the oldest pending message is `flush_s` of wall time old (0.1 s) at the next write,
and whenever the graph is about to wait (a wall-clock run going idle calls `flush()`), and
on close. So a SIGKILL loses at most the last 256 messages, all written within 0.1 s of
wall time of one another (the messages still pending; `durable` counts the ones that are
not); what was flushed is in the kernel's page cache and survives the death of the process
(only a power loss or kernel crash could lose it, which would need an fsync). A chunk per
message, as before, cost one chunk header and index each (about 70 bytes) and most of the
recording time; `flush_messages=1` still gives that. A cut bag (no metadata.yaml, no mcap
footer) is read by a linear scan of its
complete records (`read_bag` does this by itself) and `repair_bag` rewrites it as a
complete bag that `ros2 bag play` and `rosbags` open as usual.
"""
from __future__ import annotations

import logging
import shutil
import struct
import time
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path
from typing import Any, Iterator

from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.metadata import dump_qos_v8, dump_qos_v9
from rosbags.rosbag2.storage_mcap import McapWriter, decompress, get_qos
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer

from ..errors import BagError
from ..runtime.qos import Qos
from . import messages

log = logging.getLogger(__name__)

MCAP_MAGIC = b"\x89MCAP0\r\n"
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_FOOTER, OP_DATA_END = 0x03, 0x04, 0x05, 0x06, 0x02, 0x0F


# An mcap Message record: opcode, record length, then channel id, sequence, log and publish
# time before the data (the length counts those 22 bytes and the data).
_MESSAGE_RECORD = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS = 22
_CHUNK_BYTES = 2**20      # rosbags closes a chunk past this size

FLUSH_MESSAGES = 256     # at most this many messages pending (lost by a SIGKILL)
FLUSH_S = 0.1            # ... and none pending longer than this (wall s) when the next one comes
METADATA_S = 1.0         # an open bag's metadata.yaml is rewritten at most this often (wall s)
OPEN_MARK = "muaori.open"   # custom_data of an open bag's metadata.yaml (never of a closed one)
REPAIR_HINT = "`muaori bag repair BAG` rewrites it as a closed bag"


# What keeps an unclosed mcap file readable: a Data End record and a Footer with no summary
# (summary start 0), then the closing magic. Readers then scan the records before it
# (rosbags' meta_scan, the mcap library's linear read). Each flush writes its chunk over
# this tail and the tail after it, in one write; close() writes the real summary over it.
_OPEN_TAIL = (struct.pack("<BQI", OP_DATA_END, 4, 0)
              + struct.pack("<BQQQI", OP_FOOTER, 20, 0, 0, 0) + MCAP_MAGIC)
_FOOTER_BYTES = 37   # footer record (29) and magic (8)


class _Staged(BytesIO):
    """Bytes bound for the file at offset `base`: tell() gives the file's offset, so
    rosbags' chunk index records where the chunk will lie."""

    def __init__(self, base: int):
        super().__init__()
        self.base = base

    def tell(self) -> int:
        return self.base + super().tell()


class _FlushingMcapWriter(McapWriter):
    """rosbags' mcap writer that closes its chunk and flushes it in small batches, each
    followed by an open tail (_OPEN_TAIL), so the file reads as it stands after every flush.

    `flush_messages` and `flush_s` are set by the recorder after construction (rosbags
    builds the storage writer itself); `before_flush` too (the recorder's metadata.yaml)."""

    flush_messages = FLUSH_MESSAGES
    flush_s = FLUSH_S

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.pending = 0
        self.durable = 0
        self._oldest_pending = 0.0
        self.before_flush = lambda: None

    def write_tail(self, staged: bytes = b"") -> None:
        """`staged` and the open tail at the end of the file, in one write, the position left
        where the tail starts (the next chunk, or close()'s summary, goes over it)."""
        self.bio.write(staged + _OPEN_TAIL)
        self.bio.flush()
        self.bio.seek(-len(_OPEN_TAIL), 1)

    def write(self, connection, timestamp: int, data) -> None:
        # rosbags' McapWriter.write with the message record packed at once (its per-field
        # writes into a fresh BytesIO were most of the recording cost); the bytes are the
        # same, which tests/test_bag.py checks against rosbags' own writer.
        if timestamp < self.message_start_time:
            self.message_start_time = timestamp
        if timestamp > self.message_end_time:
            self.message_end_time = timestamp
        self.channel_stats[connection.id] += 1
        chunk = self.chunk
        if timestamp < chunk.message_start_time:
            chunk.message_start_time = timestamp
        if timestamp > chunk.message_end_time:
            chunk.message_end_time = timestamp
        bio = chunk.bio
        offset = bio.tell()
        chunk.msgs[connection.id].append((timestamp, offset))
        bio.write(_MESSAGE_RECORD.pack(OP_MESSAGE, _MESSAGE_FIELDS + len(data), connection.id,
                                       0, timestamp, timestamp) + data)
        now = time.monotonic()
        if not self.pending:
            self._oldest_pending = now
        self.pending += 1
        if self.pending >= self.flush_messages or now - self._oldest_pending >= self.flush_s \
                or offset + _MESSAGE_FIELDS + 9 + len(data) > _CHUNK_BYTES:
            self.flush()

    def flush(self) -> None:
        """Close the pending chunk and hand it, with the open tail after it, to the
        operating system in one write."""
        if self.pending:
            self.before_flush()
            file = self.bio
            self.bio = _Staged(file.tell())
            try:
                self.close_chunk()
                staged = self.bio.getvalue()
            finally:
                self.bio = file
            self.write_tail(staged)
            self.durable += self.pending
            self.pending = 0


class _DurableWriter(Writer):
    STORAGE_PLUGINS = {StoragePlugin.MCAP: _FlushingMcapWriter, StoragePlugin.SQLITE3: Sqlite3Writer}

    def write_open_metadata(self) -> None:
        """metadata.yaml as it stands (topics, counts and time span so far), replaced in one
        rename: what rosbags and ros2 bag need to open the bag before close() writes the
        final one. custom_data `muaori.open: "true"` says the recording was not closed."""
        import yaml
        dump_qos = dump_qos_v9 if self.version >= 9 else dump_qos_v8
        name = self.storage.path.name
        count = sum(self.counts.values())
        start = self.min_timestamp if count else 0
        duration = max(0, self.max_timestamp - self.min_timestamp) if count else 0
        info = {
            "version": self.version, "storage_identifier": "mcap", "relative_file_paths": [name],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start}, "message_count": count,
            "topics_with_message_count": [
                {"topic_metadata": {"name": c.topic, "type": c.msgtype,
                                    "serialization_format": c.ext.serialization_format,
                                    "offered_qos_profiles": dump_qos(c.ext.offered_qos_profiles),
                                    "type_description_hash": c.digest},
                 "message_count": self.counts[c.id]} for c in self.connections],
            "compression_format": "", "compression_mode": "",
            "files": [{"path": name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": count}],
            "custom_data": {**(self.custom_data or {}), OPEN_MARK: "true"},
            "ros_distro": "rosbags"}
        text = yaml.dump({"rosbag2_bagfile_information": info},
                         Dumper=getattr(yaml, "CSafeDumper", yaml.SafeDumper),
                         default_flow_style=False)
        temporary = self.metapath.with_suffix(".yaml.tmp")
        temporary.write_text(text, "utf8")
        temporary.replace(self.metapath)


@dataclass(frozen=True)
class BagTopic:
    name: str
    type: str
    qos: tuple[Qos, ...]
    count: int


@dataclass(frozen=True)
class BagMessage:
    topic: str
    type: str
    t_ns: int
    data: bytes

    def decode(self) -> Any:
        return messages.deserialize(self.data, self.type)


class BagRecorder:
    """Records topics to a new rosbag2 bag directory, flushed in small batches (see above)."""

    def __init__(self, path: str | Path, custom_data: dict[str, str] | None = None, *,
                 flush_messages: int = FLUSH_MESSAGES, flush_s: float = FLUSH_S):
        if not (isinstance(flush_messages, int) and flush_messages >= 1 and flush_s >= 0):
            raise BagError(f"bag flushing needs flush_messages >= 1 and flush_s >= 0, got "
                           f"{flush_messages!r} and {flush_s!r}")
        self.path = Path(path)
        try:
            self._writer = _DurableWriter(self.path, version=Writer.VERSION_LATEST,
                                          storage_plugin=StoragePlugin.MCAP)
            for key, value in (custom_data or {}).items():   # metadata.yaml custom_data
                self._writer.set_custom_data(key, str(value))
            self._writer.open()
        except WriterError as exc:
            raise BagError(f"cannot create bag {self.path}: {exc}") from exc
        self._storage = self._writer.storage       # the _FlushingMcapWriter
        self._storage.flush_messages, self._storage.flush_s = flush_messages, flush_s
        self._storage.before_flush = self._keep_metadata_current
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        # the mcap header and an open tail, and metadata.yaml: even a bag killed at once
        # opens (empty) in rosbags' AnyReader and ros2 bag
        self._storage.write_tail()
        self._metadata_topics, self._metadata_wall = -1, 0.0
        self._keep_metadata_current()

    def _keep_metadata_current(self) -> None:
        """Before a flush: metadata.yaml rewritten when a topic came since the last, or
        METADATA_S of wall time went by (so its counts lag by at most that)."""
        now = time.monotonic()
        if len(self._connections) != self._metadata_topics or now - self._metadata_wall >= METADATA_S:
            self._writer.write_open_metadata()
            self._metadata_topics, self._metadata_wall = len(self._connections), now

    @property
    def durable(self) -> int:
        """Messages flushed to the operating system (what a SIGKILL now would leave)."""
        return self._storage.durable

    def flush(self) -> None:
        """Flush every pending message now (before an idle wait, say)."""
        self._storage.flush()

    def add_topic(self, topic) -> None:
        """Declare a topic (name, type, offered QoS) once; later calls for it are ignored."""
        if topic.name in self._connections:
            return
        self._connections[topic.name] = self._writer.add_connection(
            topic.name, topic.type, typestore=messages.typestore(),
            offered_qos_profiles=[topic.qos.to_bag()])
        self.counts[topic.name] = 0

    def write(self, topic, t_ns: int, data: bytes) -> None:
        connection = self._connections.get(topic.name)
        if connection is None:
            self.add_topic(topic)
            connection = self._connections[topic.name]
        # Straight to the storage writer: rosbags' Writer.write only checks that the
        # connection is one of its own (a list scan of dataclass comparisons per message,
        # most of its cost) -- ours always is -- and keeps the counts and the time span
        # metadata.yaml states (its starting_time and duration), as here.
        self._storage.write(connection, t_ns, data)
        writer = self._writer
        writer.counts[connection.id] += 1
        if t_ns < writer.min_timestamp:
            writer.min_timestamp = t_ns
        if t_ns > writer.max_timestamp:
            writer.max_timestamp = t_ns
        self.counts[topic.name] += 1

    def close(self) -> None:
        self._writer.close()

    def __enter__(self) -> "BagRecorder":
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


# -- reading ------------------------------------------------------------------------------------
def _mcap_files(path: Path) -> list[Path]:
    files = sorted(path.glob("*.mcap"))
    if not files:
        raise BagError(f"{path} holds no .mcap file (not a rosbag2 bag with mcap storage?)")
    return files


def looks_like_bag(path: str | Path) -> bool:
    """A folder with a metadata.yaml or an .mcap file: a rosbag2 bag (perhaps cut short)."""
    path = Path(path)
    return path.is_dir() and ((path / "metadata.yaml").is_file() or any(path.glob("*.mcap")))


def is_complete(path: str | Path) -> bool:
    """True when the bag was closed: its metadata.yaml is there and every mcap file ends
    with a footer that points at a summary (an open bag's footer points at none)."""
    path = Path(path)
    if not (path / "metadata.yaml").is_file():
        return False
    for file in path.glob("*.mcap"):
        with file.open("rb") as handle:
            handle.seek(0, 2)
            if handle.tell() < len(MCAP_MAGIC) + _FOOTER_BYTES:
                return False
            handle.seek(-_FOOTER_BYTES, 2)
            footer = handle.read()
        if footer[-len(MCAP_MAGIC):] != MCAP_MAGIC or footer[0] != OP_FOOTER \
                or struct.unpack_from("<Q", footer, 9)[0] == 0:
            return False
    return True


def custom_data(path: str | Path) -> dict[str, str]:
    """The bag's metadata.yaml custom_data ({} when it has none or no metadata.yaml)."""
    import yaml
    try:
        info = yaml.safe_load((Path(path) / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        return {str(k): str(v) for k, v in (info.get("custom_data") or {}).items()}
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError):
        return {}


def recorded_design(path: str | Path) -> str | None:
    """The design `muaori run` noted in the bag (custom_data muaori.design), or None."""
    return custom_data(path).get("muaori.design") or None


def _read_string(record: BytesIO) -> str:
    (size,) = struct.unpack("<I", record.read(4))
    return record.read(size).decode()


@dataclass
class _Salvage:
    topics: dict[int, tuple[str, str, tuple[Qos, ...]]]
    schemas: dict[int, tuple[str, str]]      # id -> (type name, definition)
    messages: list[BagMessage]
    cut_at: int


def _scan_records(data: bytes, start: int, salvage: _Salvage, top_level: bool) -> int:
    """Parse complete records from data[start:]; returns where the first incomplete one starts."""
    pos = start
    while pos + 9 <= len(data):
        op = data[pos]
        (size,) = struct.unpack_from("<Q", data, pos + 1)
        end = pos + 9 + size
        if end > len(data):
            break
        body = BytesIO(data[pos + 9:end])
        if op == OP_SCHEMA:
            (schema_id,) = struct.unpack("<H", body.read(2))
            name = _read_string(body)
            _read_string(body)  # encoding
            (length,) = struct.unpack("<I", body.read(4))
            salvage.schemas[schema_id] = (name, body.read(length).decode())
        elif op == OP_CHANNEL:
            channel_id, schema_id = struct.unpack("<HH", body.read(4))
            topic = _read_string(body)
            _read_string(body)  # message encoding
            metadata = body.read()
            qos = tuple(Qos.from_bag(q) for q in get_qos(metadata[4:]))
            salvage.topics[channel_id] = (topic, salvage.schemas.get(schema_id, ("", ""))[0], qos)
        elif op == OP_MESSAGE:
            channel_id, _, log_time, _ = struct.unpack("<HIQQ", body.read(22))
            if channel_id in salvage.topics:
                topic, typename, _ = salvage.topics[channel_id]
                salvage.messages.append(BagMessage(topic, typename, log_time, body.read()))
        elif op == OP_CHUNK and top_level:
            _, _, uncompressed_size, crc = struct.unpack("<QQQI", body.read(28))
            compression = _read_string(body)
            (compressed_size,) = struct.unpack("<Q", body.read(8))
            try:
                raw = decompress(body.read(compressed_size), compression, uncompressed_size, crc)
            except ReaderError as exc:
                log.warning("bag chunk at byte %d is damaged (%s); salvage stops there", pos, exc)
                break
            _scan_records(raw, 0, salvage, top_level=False)
        elif op in (OP_FOOTER, OP_DATA_END) and top_level:
            return pos
        pos = end
    return pos


def salvage_mcap(file: Path) -> _Salvage:
    """Every complete message of an mcap file, however it ends (footer or cut mid-record)."""
    data = file.read_bytes()
    if not data.startswith(MCAP_MAGIC):
        raise BagError(f"{file} is not an mcap file (bad magic)")
    salvage = _Salvage({}, {}, [], 0)
    salvage.cut_at = _scan_records(data, len(MCAP_MAGIC), salvage, top_level=True)
    return salvage


def bag_topics(path: str | Path) -> list[BagTopic]:
    """Topics with type, recorded QoS and message count (a cut bag is scanned)."""
    path = Path(path)
    if is_complete(path):
        try:
            with Reader(path) as reader:
                return [BagTopic(c.topic, c.msgtype,
                                 tuple(Qos.from_bag(q) for q in c.ext.offered_qos_profiles),
                                 c.msgcount) for c in reader.connections]
        except ReaderError as exc:
            raise BagError(f"cannot read bag {path}: {exc}") from exc
    counts: dict[str, BagTopic] = {}
    for file in _mcap_files(path):
        salvage = salvage_mcap(file)
        for topic, typename, qos in salvage.topics.values():
            n = sum(1 for m in salvage.messages if m.topic == topic)
            old = counts.get(topic)
            counts[topic] = BagTopic(topic, typename, qos, n + (old.count if old else 0))
    return list(counts.values())


def read_bag(path: str | Path) -> Iterator[BagMessage]:
    """Every message of a bag in time order; a bag cut short yields all it holds."""
    path = Path(path)
    if not path.is_dir():
        raise BagError(f"{path} is not a rosbag2 bag directory")
    if not looks_like_bag(path):   # not a bag cut short either: nothing to salvage
        raise BagError(f"{path} is not a rosbag2 bag (no metadata.yaml, no .mcap file)")
    if is_complete(path):
        try:
            with Reader(path) as reader:
                for connection, t_ns, data in reader.messages():
                    yield BagMessage(connection.topic, connection.msgtype, t_ns, bytes(data))
            return
        except ReaderError as exc:
            raise BagError(f"cannot read bag {path}: {exc}") from exc
    log.warning("bag %s was not closed (process killed?): reading its complete records; %s",
                path, REPAIR_HINT.replace("BAG", str(path)))
    yield from _salvaged_messages(path)


def _salvaged_messages(path: Path) -> list[BagMessage]:
    """Every complete message of an unclosed bag's mcap files, in time order."""
    found: list[BagMessage] = []
    for file in _mcap_files(path):
        found.extend(salvage_mcap(file).messages)
    found.sort(key=lambda m: m.t_ns)
    return found


def repair_bag(path: str | Path) -> int:
    """Rewrite a cut bag as a complete one (metadata.yaml, mcap summary); returns messages kept.

    The original mcap files are kept beside it as `<name>.cut`."""
    path = Path(path)
    if is_complete(path):
        return sum(t.count for t in bag_topics(path))
    topics = {t.name: t for t in bag_topics(path)}
    kept = _salvaged_messages(path)
    # Written beside the bag under the same name, so metadata.yaml names the right file.
    workdir = path.with_name(f".{path.name}.repairing")
    if workdir.exists():
        shutil.rmtree(workdir)
    workdir.mkdir()
    staging = workdir / path.name
    writer = _DurableWriter(staging, version=Writer.VERSION_LATEST, storage_plugin=StoragePlugin.MCAP)
    with writer:
        connections = {name: writer.add_connection(name, topic.type, typestore=messages.typestore(),
                                                   offered_qos_profiles=[q.to_bag() for q in topic.qos])
                       for name, topic in topics.items()}
        for message in kept:
            writer.write(connections[message.topic], message.t_ns, message.data)
    for file in _mcap_files(path):
        file.rename(file.with_suffix(".mcap.cut"))
    for file in staging.iterdir():
        file.replace(path / file.name)
    shutil.rmtree(workdir)
    return len(kept)

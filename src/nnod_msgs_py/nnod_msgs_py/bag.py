"""MCAP bags that rosbag2 (Jazzy, ``mcap`` storage) can play, written and read without a ROS graph.

File layout (what rosbag2's own MCAP plugin writes): profile ``ros2``; one Schema per type,
encoding ``ros2msg``, data = the .msg text with its dependency closure appended as
``====...====\\nMSG: pkg/Type`` blocks (``message_definition``); Channels with message
encoding ``cdr`` and metadata ``offered_qos_profiles`` (rosbag2 YAML, version 9 spelling) and
``topic_type_hash`` (RIHS01, from the type-description JSON installed next to the .msg);
a ``rosbag2`` Metadata record (``serialized_metadata``), Statistics, chunk/message indexes and
summary offsets on ``close()``.

Crash safety: the file is written through (no user-space buffer), and a chunk is closed when
full or once it spans ``chunk_flush_s`` of log time, so a SIGKILL loses at most the last
``chunk_flush_s`` of messages. ``BagReader`` reads such an unfinished file up to its last
complete chunk and warns (``BagTruncatedWarning``) instead of raising.
"""
from __future__ import annotations

import contextlib
import os
import struct
import sys
import threading
import warnings
import zlib
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path
from typing import Any, Iterator, NamedTuple, Sequence

import yaml
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from .ros_types import (BagError, message_class, message_definition, qos_dict, qos_yaml,  # noqa: F401 - re-exported
                        ros_type_of, serialize, split_type, type_hash)
from .topics import DEFAULT_QOS, QosSpec, find_topic

MAGIC = b"\x89MCAP0\r\n"
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
ROSBAG2_VERSION = 9  # Jazzy's metadata version


class BagTruncatedWarning(UserWarning):
    """The bag ends early (writer crashed): read up to the last complete record."""


@contextlib.contextmanager
def reported_truncation(prefix: str):
    """Collect the warnings of the block (BagTruncatedWarning every time it is raised) and,
    when the block ends normally, print each distinct one once to stderr, after `prefix` (a
    tool's "nnod-x: warning: "). A block that raises prints none."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", BagTruncatedWarning)
        yield
    for text in dict.fromkeys(str(w.message) for w in caught):
        print(prefix + text, file=sys.stderr)


def _time(name: str, value: Any) -> int:
    if isinstance(value, bool) or not hasattr(value, "__index__"):
        raise BagError(f"{name} must be an int [ns], got {type(value).__name__}")
    value = int(value)
    if not 0 <= value < 2**64:
        raise BagError(f"{name} must be in [0, 2^64) ns, got {value}")
    return value


# ------------------------------------------------------------------------------ writing

class _Sink:
    """Write-through sink for the mcap writer (it would wrap a raw file in a BufferedWriter,
    which a SIGKILL loses): each record reaches the OS when written."""

    def __init__(self, f) -> None:
        self._f = f
        self.written = 0

    def write(self, data) -> int:
        view = memoryview(data)
        while view:
            view = view[self._f.write(view):]
        self.written += len(data)
        return len(data)

    def tell(self) -> int:
        return self.written

    def flush(self) -> None:
        pass


@dataclass
class _Chan:
    id: int
    ros_type: str
    qos: list[QosSpec]
    hash: str | None
    count: int = 0


class BagWriter:
    """Write a rosbag2-compatible MCAP file (see module docstring).

    path: output .mcap (refuses to overwrite unless ``overwrite``); chunk_size: bytes before a
    chunk is closed; chunk_flush_s: max log-time span [s] of an open chunk (crash loss bound);
    compression: zstd | lz4 | none; fsync: fsync after every closed chunk (power-loss safety).
    Use as a context manager or call ``close()`` (from normal code, not a signal handler).
    Thread-safe.
    """

    def __init__(self, path: Path | str, chunk_size: int = 1024 * 1024, chunk_flush_s: float = 1.0,
                 compression: str = "zstd", fsync: bool = False, overwrite: bool = False) -> None:
        self.path = Path(path)
        if compression not in _COMPRESSION:
            raise BagError(f"compression must be one of {sorted(_COMPRESSION)}, got {compression!r}")
        if not chunk_flush_s > 0 or chunk_size <= 0:
            raise BagError("chunk_flush_s and chunk_size must be > 0")
        if self.path.exists() and not overwrite:
            raise BagError(f"{self.path} exists; pass overwrite=True to replace it")
        self.fsync = fsync
        self._flush_ns = int(round(chunk_flush_s * 1e9))
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, _Chan] = {}
        self._lock = threading.Lock()
        self._chunk_min_ns: int | None = None  # oldest log time in the open chunk
        self._start_ns: int | None = None
        self._end_ns = 0
        self._count = 0
        self._closed = False
        self._file = open(self.path, "wb", buffering=0)
        self._sink = _Sink(self._file)
        self._writer = Writer(self._sink, chunk_size=chunk_size, compression=_COMPRESSION[compression],
                              enable_crcs=True, enable_data_crcs=True)
        self._writer.start(profile="ros2", library=f"nnod_msgs_py; {LIBRARY_IDENTIFIER}")

    @property
    def message_count(self) -> int:
        return self._count

    def write(self, topic: str, ros_type: str, msg_or_bytes: Any, log_time_ns: int,
              publish_time_ns: int | None = None, qos: QosSpec | Sequence[QosSpec] | None = None) -> None:
        """Append one message: an rclpy message of ``ros_type`` or its CDR bytes.

        log_time_ns: receive/log time [ns] (rosbag2 ``recv_timestamp``); publish_time_ns:
        defaults to log_time_ns. qos: offered profile(s) recorded with the topic on its first
        message; default = the registry's QoS for the topic (``topics.find_topic``), else
        reliable/volatile/keep_last 10.
        """
        if not isinstance(topic, str) or not topic.startswith("/") or any(c.isspace() for c in topic):
            raise BagError(f"topic must be an absolute ROS name, got {topic!r}")
        split_type(ros_type)
        if isinstance(msg_or_bytes, (bytes, bytearray, memoryview)):
            data = bytes(msg_or_bytes)
        else:
            actual = ros_type_of(msg_or_bytes)
            if actual is None:
                hint = " (call .to_msg() on wrappers)" if hasattr(msg_or_bytes, "to_msg") else ""
                raise BagError(f"{topic}: expected an rclpy message or CDR bytes, got "
                               f"{type(msg_or_bytes).__name__}{hint}")
            if actual != ros_type:
                raise BagError(f"{topic}: message is {actual}, not {ros_type}")
            data = serialize(msg_or_bytes)
        log_ns = _time("log_time_ns", log_time_ns)
        pub_ns = log_ns if publish_time_ns is None else _time("publish_time_ns", publish_time_ns)
        with self._lock:
            if self._closed:
                raise BagError(f"{self.path}: write after close")
            chan = self._channels.get(topic) or self._add_channel(topic, ros_type, qos)
            if chan.ros_type != ros_type:
                raise BagError(f"{topic}: recorded as {chan.ros_type}, cannot write {ros_type}")
            before = self._sink.written
            self._writer.add_message(chan.id, log_ns, data, pub_ns, sequence=chan.count)
            chan.count += 1
            self._count += 1
            self._start_ns = log_ns if self._start_ns is None else min(self._start_ns, log_ns)
            self._end_ns = max(self._end_ns, log_ns)
            if self._sink.written != before:  # the mcap writer closed a full chunk
                self._chunk_min_ns = None
                self._sync()
            else:
                self._chunk_min_ns = log_ns if self._chunk_min_ns is None else min(self._chunk_min_ns, log_ns)
                if log_ns - self._chunk_min_ns >= self._flush_ns:
                    self._flush_locked()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Add an MCAP Metadata record (string key-values), e.g. run configuration."""
        with self._lock:
            if self._closed:
                raise BagError(f"{self.path}: write after close")
            self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def flush(self) -> None:
        """Close the open chunk now (e.g. from a wall-clock timer while no messages arrive)."""
        with self._lock:
            if not self._closed:
                self._flush_locked()

    def close(self) -> None:
        """Write the rosbag2 metadata, summary, indexes and footer; idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.flush()
                self._writer.add_metadata("rosbag2", {"serialized_metadata": self._rosbag2_metadata()})
                self._writer.finish()
                self._sync()
            finally:
                self._file.close()

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---------------------------------------------------------------- internals
    def _add_channel(self, topic: str, ros_type: str, qos) -> _Chan:
        if qos is None:
            found = find_topic(topic)
            qos = found[1].qos if found else DEFAULT_QOS
        profiles = [qos] if isinstance(qos, QosSpec) else list(qos)
        if not profiles or not all(isinstance(q, QosSpec) for q in profiles):
            raise BagError(f"{topic}: qos must be a QosSpec or a non-empty sequence of them")
        if ros_type not in self._schemas:
            self._schemas[ros_type] = self._writer.register_schema(
                ros_type, "ros2msg", message_definition(ros_type).encode("utf-8"))
        meta = {"offered_qos_profiles": qos_yaml(profiles)}
        digest = type_hash(ros_type)
        if digest:
            meta["topic_type_hash"] = digest
        cid = self._writer.register_channel(topic, "cdr", self._schemas[ros_type], meta)
        chan = self._channels[topic] = _Chan(cid, ros_type, profiles, digest)
        return chan

    def _flush_locked(self) -> None:
        self._writer.flush()
        self._chunk_min_ns = None
        self._sync()

    def _sync(self) -> None:
        if self.fsync:
            os.fsync(self._file.fileno())

    def _rosbag2_metadata(self) -> str:
        topics = [(topic, c.ros_type, [qos_dict(q) for q in c.qos], c.hash, c.count)
                  for topic, c in self._channels.items()]
        return rosbag2_metadata(self.path.name, topics, self._start_ns or 0, self._end_ns, self._count)


def rosbag2_metadata(name: str, topics: Sequence[tuple[str, str, list, str | None, int]],
                     start_ns: int, end_ns: int, count: int) -> str:
    """The ``rosbag2`` metadata record's ``serialized_metadata`` (YAML, version 9) of a one-file
    bag ``name``; topics: (topic, ros_type, offered QoS dicts, type hash or None, count)."""
    duration = end_ns - start_ns if count else 0
    rows = [{"topic_metadata": {"name": topic, "type": ros_type, "serialization_format": "cdr",
                                "offered_qos_profiles": qos, "type_description_hash": digest or ""},
             "message_count": n} for topic, ros_type, qos, digest, n in topics]
    doc = {"version": ROSBAG2_VERSION, "storage_identifier": "mcap",
           "duration": {"nanoseconds": duration}, "starting_time": {"nanoseconds_since_epoch": start_ns},
           "message_count": count, "topics_with_message_count": rows,
           "compression_format": "", "compression_mode": "", "relative_file_paths": [name],
           "files": [{"path": name, "starting_time": {"nanoseconds_since_epoch": start_ns},
                      "duration": {"nanoseconds": duration}, "message_count": count}],
           "custom_data": {}, "ros_distro": "jazzy"}
    return yaml.safe_dump(doc, sort_keys=False, default_flow_style=False)


# ------------------------------------------------------------------------------ reading

class BagMessage(NamedTuple):
    topic: str
    ros_type: str
    log_time_ns: int
    msg: Any  # rclpy message, or CDR bytes with raw=True


class BagReader:
    """Read an MCAP bag in file order without a ROS graph, validating chunk and data CRCs.

    Raises ``BagError`` for a missing file, a non-MCAP file and corrupt records. A file that
    ends early (crashed writer, no summary) is read up to its last complete record with a
    ``BagTruncatedWarning``; ``truncated`` tells after a full pass.
    """

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise BagError(f"no such bag file: {self.path}")
        with open(self.path, "rb") as f:
            head = f.read(len(MAGIC))
            first = f.read(9)
        if head != MAGIC:
            what = "empty or cut inside the magic" if MAGIC.startswith(head) else "bad magic"
            raise BagError(f"{self.path} is not an MCAP file ({what})")
        # The MCAP spec puts a Header record right after the magic: anything else is not a bag
        # (e.g. the magic followed by garbage), however it might happen to parse further on. A
        # file cut inside the Header (a writer killed at once) is a truncated, empty bag.
        if len(first) == 9 and first[0] != Opcode.HEADER:
            raise BagError(f"{self.path} is not a readable MCAP bag (no Header record after the "
                           f"magic: opcode {first[0]:#04x})")
        self.truncated: bool | None = None

    def __iter__(self) -> Iterator[BagMessage]:
        return self.messages()

    def messages(self, topics: str | Sequence[str] | None = None, raw: bool = False) -> Iterator[BagMessage]:
        """Yield (topic, ros_type, log_time_ns, msg) in file order, optionally for ``topics``."""
        wanted = None if topics is None else ({topics} if isinstance(topics, str) else set(topics))
        for kind, channel, schema, rec in self._scan():
            if kind != "message" or (wanted is not None and channel.topic not in wanted):
                continue
            ros_type = schema.name if schema is not None else ""
            if raw:
                yield BagMessage(channel.topic, ros_type, rec.log_time, bytes(rec.data))
                continue
            if channel.message_encoding != "cdr" or not ros_type:
                raise BagError(f"{channel.topic}: cannot decode encoding {channel.message_encoding!r} "
                               f"type {ros_type!r}; use raw=True")
            yield BagMessage(channel.topic, ros_type, rec.log_time,
                             self._decode(channel.topic, ros_type, rec))

    def topics(self) -> dict[str, tuple[str, int]]:
        """{topic: (ros_type, message count)} over the readable part of the file."""
        out: dict[str, list] = {}
        for kind, channel, schema, _ in self._scan():
            if kind in ("channel", "message"):
                entry = out.setdefault(channel.topic, [schema.name if schema is not None else "", 0])
                entry[1] += kind == "message"
        return {t: (typ, n) for t, (typ, n) in out.items()}

    def records(self) -> Iterator[tuple[str, Channel | None, Schema | None, Any]]:
        """Every readable record in file order: ("channel", channel, schema, None),
        ("message", channel, schema, mcap Message) and ("metadata", None, None, Metadata)."""
        return self._scan()

    def metadata(self) -> dict[str, dict[str, str]]:
        """MCAP Metadata records by name (e.g. ``rosbag2``), last one wins."""
        return {rec.name: dict(rec.metadata) for kind, _, _, rec in self._scan() if kind == "metadata"}

    # ---------------------------------------------------------------- internals
    def _decode(self, topic: str, ros_type: str, rec: Message) -> Any:
        from rclpy.serialization import deserialize_message  # ROS only to decode: raw reads need none
        cls = message_class(ros_type)
        try:
            return deserialize_message(bytes(rec.data), cls)
        except Exception as exc:  # the C extension raises assorted types
            raise BagError(f"{self.path}: cannot deserialise {ros_type} on {topic} at "
                           f"log time {rec.log_time}: {exc}") from exc

    def _scan(self) -> Iterator[tuple[str, Channel | None, Schema | None, Any]]:
        """Walk the data section record by record: ('channel' | 'message' | 'metadata', ...)."""
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        self.truncated = None
        with open(self.path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            f.read(len(MAGIC))
            pos, crc = len(MAGIC), zlib.crc32(MAGIC)
            while True:
                head = f.read(9)
                if len(head) < 9:
                    return self._warn_truncated(pos, "no DataEnd record")
                opcode, length = struct.unpack("<BQ", head)
                if length > size - pos - 9:
                    return self._warn_truncated(pos, f"record of {length} bytes is cut short")
                body = f.read(length)
                if opcode in (Opcode.DATA_END, Opcode.FOOTER):
                    if opcode == Opcode.DATA_END:
                        (expected,) = struct.unpack_from("<I", body) if length >= 4 else (0,)
                        if expected and expected != crc:
                            raise BagError(f"{self.path}: corrupt data section (CRC {crc:#010x}, "
                                           f"DataEnd says {expected:#010x})")
                    self.truncated = False
                    return
                crc = zlib.crc32(body, zlib.crc32(head, crc))
                try:
                    records = self._parse(opcode, length, body)
                except Exception as exc:  # mcap, struct, zstd, lz4, unicode errors
                    name = Opcode(opcode).name if opcode in set(Opcode) else f"opcode {opcode:#x}"
                    raise BagError(f"{self.path}: corrupt {name} record at byte {pos}: {exc}") from exc
                for rec in records:
                    if isinstance(rec, Schema):
                        schemas[rec.id] = rec
                    elif isinstance(rec, Channel):
                        channels[rec.id] = rec
                        yield "channel", rec, schemas.get(rec.schema_id), None
                    elif isinstance(rec, Message):
                        channel = channels.get(rec.channel_id)
                        if channel is None:
                            raise BagError(f"{self.path}: message at byte {pos} on unknown "
                                           f"channel {rec.channel_id}")
                        yield "message", channel, schemas.get(channel.schema_id), rec
                    elif isinstance(rec, Metadata):
                        yield "metadata", None, None, rec
                pos += 9 + length

    @staticmethod
    def _parse(opcode: int, length: int, body: bytes) -> list:
        stream = ReadDataStream(BytesIO(body))
        if opcode == Opcode.CHUNK:
            return breakup_chunk(Chunk.read(stream), validate_crc=True)
        if opcode == Opcode.MESSAGE:
            return [Message.read(stream, length)]
        if opcode == Opcode.SCHEMA:
            return [Schema.read(stream)]
        if opcode == Opcode.CHANNEL:
            return [Channel.read(stream)]
        if opcode == Opcode.METADATA:
            return [Metadata.read(stream)]
        return []

    def _warn_truncated(self, pos: int, why: str) -> None:
        self.truncated = True
        warnings.warn(f"{self.path} is truncated at byte {pos} ({why}); read up to the last "
                      "complete record", BagTruncatedWarning, stacklevel=3)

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

import importlib
import json
import os
import re
import struct
import sys
import threading
import warnings
import zlib
from dataclasses import dataclass
from functools import lru_cache
from io import BytesIO
from pathlib import Path
from typing import Any, Iterator, NamedTuple, Sequence

import yaml
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from .topics import DEFAULT_QOS, QosSpec, find_topic

MAGIC = b"\x89MCAP0\r\n"
_SEPARATOR = "=" * 80
_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
                         "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring"})
_TYPE_RE = re.compile(r"([A-Za-z][A-Za-z0-9_]*)/(?:(msg|srv|action)/)?([A-Za-z][A-Za-z0-9_]*)")
_INFINITE = {"sec": 9223372036, "nsec": 854775807}  # RMW_DURATION_INFINITE, as Jazzy reports it
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
ROSBAG2_VERSION = 9  # Jazzy's metadata version


class BagError(ValueError):
    """A bag that cannot be read or written (missing, not MCAP, corrupt, misuse)."""


class BagTruncatedWarning(UserWarning):
    """The bag ends early (writer crashed): read up to the last complete record."""


# ------------------------------------------------------------------- type definitions

def _prefixes() -> list[Path]:
    """Install prefixes to search for share/<pkg>/...: AMENT_PREFIX_PATH, then sys.prefix."""
    env = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    return list(dict.fromkeys(Path(p) for p in [*env, sys.prefix]))


def _split_type(ros_type: str) -> tuple[str, str, str]:
    m = _TYPE_RE.fullmatch(ros_type)
    if not m:
        raise BagError(f"not a ROS type name (pkg/msg/Type): {ros_type!r}")
    return m.group(1), m.group(2) or "msg", m.group(3)


def _interface_file(ros_type: str, suffix: str) -> Path | None:
    pkg, ns, name = _split_type(ros_type)
    for prefix in _prefixes():
        path = prefix / "share" / pkg / ns / f"{name}{suffix}"
        if path.is_file():
            return path
    return None


def _dependencies(text: str, package: str) -> set[str]:
    """Non-primitive field types of a .msg text, as written (``pkg/Type``; bare = same package)."""
    deps = set()
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        base = line.split()[0].split("[")[0].split("<=")[0]
        if base in _PRIMITIVES:
            continue
        deps.add(base if "/" in base else f"{package}/{base}")
    return deps


@lru_cache(maxsize=None)
def message_definition(ros_type: str) -> str:
    """Full ``ros2msg`` schema text of ``ros_type``, built like rosbag2's MCAP plugin: the
    type's .msg text, then for each not-yet-seen dependency (sorted, depth first)
    ``\\n====(80)\\nMSG: pkg/Type\\n`` and its text. Reads share/<pkg>/msg/*.msg."""
    seen: set[str] = set()

    def text_of(type_name: str) -> str:
        path = _interface_file(type_name, ".msg")
        if path is None:
            raise BagError(f"no .msg definition for {type_name} under {[str(p) for p in _prefixes()]}")
        text = path.read_text(encoding="utf-8")
        out = text
        for dep in sorted(_dependencies(text, _split_type(type_name)[0])):
            if dep not in seen:
                seen.add(dep)
                out += f"\n{_SEPARATOR}\nMSG: {dep}\n" + text_of(dep)
        return out

    return text_of(ros_type)


@lru_cache(maxsize=None)
def type_hash(ros_type: str) -> str | None:
    """RIHS01 type hash from the installed type-description JSON, or None if not installed."""
    path = _interface_file(ros_type, ".json")
    if path is None:
        return None
    pkg, ns, name = _split_type(ros_type)
    full = f"{pkg}/{ns}/{name}"
    for entry in json.loads(path.read_text(encoding="utf-8")).get("type_hashes", []):
        if entry.get("type_name") == full:
            return entry.get("hash_string")
    return None


def _qos_dict(q: QosSpec) -> dict:
    return {"history": q.history, "depth": q.depth, "reliability": q.reliability,
            "durability": q.durability, "deadline": dict(_INFINITE), "lifespan": dict(_INFINITE),
            "liveliness": "automatic", "liveliness_lease_duration": dict(_INFINITE),
            "avoid_ros_namespace_conventions": False}


def qos_yaml(profiles: Sequence[QosSpec]) -> str:
    """``offered_qos_profiles`` as rosbag2 (metadata v9) writes it: a YAML list of profiles."""
    return yaml.safe_dump([_qos_dict(q) for q in profiles], sort_keys=False,
                          default_flow_style=False).rstrip("\n")


def _ros_type_of(msg: Any) -> str | None:
    cls = type(msg)
    parts = cls.__module__.split(".")
    if (len(parts) >= 2 and parts[1] in ("msg", "srv", "action")
            and hasattr(cls, "get_fields_and_field_types")):
        return f"{parts[0]}/{parts[1]}/{cls.__name__}"
    return None


@lru_cache(maxsize=None)
def message_class(ros_type: str) -> type:
    """The rclpy message class of ``pkg/msg/Type``."""
    pkg, ns, name = _split_type(ros_type)
    try:
        from rosidl_runtime_py.utilities import get_message  # not in the PyPI wheels
        return get_message(f"{pkg}/{ns}/{name}")
    except ImportError:
        pass
    except (AttributeError, ValueError) as exc:
        raise BagError(f"cannot import message type {ros_type}: {exc}") from None
    try:
        return getattr(importlib.import_module(f"{pkg}.{ns}"), name)
    except (ImportError, AttributeError) as exc:
        raise BagError(f"cannot import message type {ros_type}: {exc}") from None


_PRIM_SIZE = {"boolean": 1, "octet": 1, "char": 1, "uint8": 1, "int8": 1, "int16": 2, "uint16": 2,
              "int32": 4, "uint32": 4, "float": 4, "int64": 8, "uint64": 8, "double": 8}
_ARRAY_RE = re.compile(r"(.+)\[(\d+)\]")


def _cdr_end(value: Any, typ: str, pos: int) -> int:
    """Offset just past ``value`` (IDL type string as in ``get_fields_and_field_types``)
    serialised in classic little-endian CDR at payload offset ``pos``."""
    if typ in _PRIM_SIZE:
        n = _PRIM_SIZE[typ]
        return -(-pos // n) * n + n
    if typ == "string" or typ.startswith("string<"):
        return -(-pos // 4) * 4 + 4 + len(value.encode("utf-8")) + 1
    if typ.startswith("sequence<"):
        inner = typ[len("sequence<"):-1]
        head, _, bound = inner.rpartition(",")
        inner = head.strip() if head and bound.strip().isdigit() else inner
        return _cdr_items(value, inner, -(-pos // 4) * 4 + 4)
    m = _ARRAY_RE.fullmatch(typ)
    if m:
        return _cdr_items(value, m.group(1), pos)
    if "/" in typ:
        fields = value.get_fields_and_field_types()
        if not fields:  # empty structs carry one dummy uint8
            return pos + 1
        for name, ftyp in fields.items():
            pos = _cdr_end(getattr(value, name), ftyp, pos)
        return pos
    raise NotImplementedError(typ)  # wstring and friends


def _cdr_items(values: Any, typ: str, pos: int) -> int:
    n = _PRIM_SIZE.get(typ)
    if n is not None:  # aligned once, then packed
        return -(-pos // n) * n + n * len(values) if len(values) else pos
    for v in values:
        pos = _cdr_end(v, typ, pos)
    return pos


def serialize(msg: Any) -> bytes:
    """CDR bytes of an rclpy message, exactly as long as the payload.

    ``rclpy.serialization.serialize_message`` returns rmw_fastrtps' *estimated* size, which can
    exceed the payload by a few uninitialised bytes (e.g. 8 for a JointState with empty
    velocity/effort); strict readers (rosbags) reject that, so the excess is cut off.
    """
    from rclpy.serialization import serialize_message
    data = serialize_message(msg)
    try:
        end = 4 + _cdr_end(msg, "x/" + type(msg).__name__, 0)
    except NotImplementedError:
        return data
    return data[:end] if end <= len(data) else data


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
        _split_type(ros_type)
        if isinstance(msg_or_bytes, (bytes, bytearray, memoryview)):
            data = bytes(msg_or_bytes)
        else:
            actual = _ros_type_of(msg_or_bytes)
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
        topics = [(topic, c.ros_type, [_qos_dict(q) for q in c.qos], c.hash, c.count)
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
        from rclpy.serialization import deserialize_message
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

"""nnod-bag: bag maintenance without a ROS graph.

    nnod-bag repair IN.mcap [OUT.mcap]   rewrite a bag cut by a crash into a complete one
    nnod-bag info BAG.mcap               topics, message counts, time span, complete or not

``repair`` is the analogue of ``ros2 bag reindex``: a recorder killed with SIGKILL leaves an
MCAP file with no summary, no footer and no ``rosbag2`` metadata record, which seeking readers
(rosbags' AnyReader, mcap's reader with CRC validation) refuse. ``repair`` reads every record up
to the last complete chunk (CRCs checked) and writes a complete bag: the same schemas, channels
(with their ``offered_qos_profiles`` and ``topic_type_hash`` metadata, filled from the topic
registry where a channel lacks them), messages (log and publish times, sequence numbers, CDR
bytes unchanged), metadata records, then a fresh ``rosbag2`` record, statistics, chunk and
message indexes, summary and footer. Without OUT the bag is replaced in place (written to a
temporary file beside it first). A complete bag is rewritten the same way (idempotent).

Exit codes: 0 done; 1 the input is not a readable bag or holds no messages (a clear message
on stderr); 2 usage.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import warnings
from pathlib import Path
from typing import Sequence

import yaml
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from .bag import BagReader, BagTruncatedWarning, reported_truncation, rosbag2_metadata
from .ros_types import BagError, qos_dict, qos_yaml, type_hash
from .topics import DEFAULT_QOS, find_topic


class RepairReport(dict):
    """{messages, channels, truncated, start_ns, end_ns, topics: {topic: count}}."""


def _read_all(src: Path):
    """(schemas, channels, messages, metadata, truncated, warning text) of a bag's readable part."""
    reader = BagReader(src)
    schemas, channels, messages, metadata = {}, {}, [], []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", BagTruncatedWarning)
        for kind, channel, schema, rec in reader.records():
            if kind == "channel":
                channels[channel.id] = channel
                if schema is not None:
                    schemas[schema.id] = schema
            elif kind == "message":
                messages.append(rec)
            elif kind == "metadata" and rec.name != "rosbag2":
                metadata.append(rec)
    text = "; ".join(dict.fromkeys(str(w.message) for w in caught))
    return schemas, channels, messages, metadata, bool(reader.truncated), text


def repair(src: Path | str, dst: Path | str | None = None, compression: str = "zstd") -> RepairReport:
    """Rewrite bag ``src`` as a complete bag at ``dst`` (None: in place). Raises BagError for a
    file that is not a readable bag or that holds no messages."""
    src = Path(src)
    dst = src if dst is None else Path(dst)
    schemas, channels, messages, metadata, truncated, _ = _read_all(src)
    if not messages:
        raise BagError(f"{src}: holds no messages (nothing to repair)")
    count: dict[int, int] = {}
    for m in messages:
        count[m.channel_id] = count.get(m.channel_id, 0) + 1
    dst.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{dst.name}.", suffix=".repair", dir=dst.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                    "none": CompressionType.NONE}[compression]
            w = Writer(f, compression=comp, enable_crcs=True, enable_data_crcs=True)
            w.start(profile="ros2", library=f"nnod_msgs_py repair; {LIBRARY_IDENTIFIER}")
            schema_ids = {sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in schemas.items()}
            chan_ids, topics = {}, []
            for cid, c in channels.items():
                ros_type = schemas[c.schema_id].name if c.schema_id in schemas else ""
                meta = dict(c.metadata)
                if "offered_qos_profiles" not in meta:
                    found = find_topic(c.topic)
                    meta["offered_qos_profiles"] = qos_yaml([found[1].qos if found else DEFAULT_QOS])
                if "topic_type_hash" not in meta and ros_type:
                    digest = type_hash(ros_type)
                    if digest:
                        meta["topic_type_hash"] = digest
                chan_ids[cid] = w.register_channel(c.topic, c.message_encoding,
                                                   schema_ids.get(c.schema_id, 0), meta)
                try:
                    qos = yaml.safe_load(meta["offered_qos_profiles"]) or []
                except yaml.YAMLError:
                    qos = [qos_dict(DEFAULT_QOS)]
                topics.append((c.topic, ros_type, qos, meta.get("topic_type_hash"), count.get(cid, 0)))
            for m in messages:
                w.add_message(chan_ids[m.channel_id], m.log_time, m.data, m.publish_time, sequence=m.sequence)
            for rec in metadata:
                w.add_metadata(rec.name, dict(rec.metadata))
            start = min(m.log_time for m in messages)
            end = max(m.log_time for m in messages)
            w.add_metadata("rosbag2", {"serialized_metadata": rosbag2_metadata(
                dst.name, topics, start, end, len(messages))})
            w.finish()
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, dst)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return RepairReport(messages=len(messages), channels=len(channels), truncated=truncated,
                        start_ns=start, end_ns=end,
                        topics={c.topic: count.get(cid, 0) for cid, c in channels.items()})


def info(path: Path | str) -> dict:
    """{topics: {topic: (type, count)}, messages, start_ns, end_ns, complete}. Raises BagError
    for a file that is not a readable bag or holds no messages."""
    schemas, channels, messages, _, truncated, _ = _read_all(Path(path))
    if not messages:
        raise BagError(f"{path}: holds no messages")
    count: dict[int, int] = {}
    for m in messages:
        count[m.channel_id] = count.get(m.channel_id, 0) + 1
    topics = {c.topic: (schemas[c.schema_id].name if c.schema_id in schemas else "", count.get(cid, 0))
              for cid, c in channels.items()}
    return {"topics": topics, "messages": len(messages), "start_ns": min(m.log_time for m in messages),
            "end_ns": max(m.log_time for m in messages), "complete": not truncated}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="nnod-bag", description="Bag maintenance: repair a bag cut by a "
                                "crash (like ros2 bag reindex), or show what a bag holds.")
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("repair", help="rewrite a crashed recorder's bag into a complete one")
    r.add_argument("bag", metavar="IN.mcap")
    r.add_argument("out", metavar="OUT.mcap", nargs="?", help="output (default: replace IN in place)")
    r.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")
    i = sub.add_parser("info", help="topics, message counts and time span of a bag")
    i.add_argument("bag", metavar="BAG.mcap")
    return p


def print_repair(a: argparse.Namespace) -> None:
    """nnod-bag repair: repair a.bag (to a.out) and print one line of what it held."""
    with reported_truncation("nnod-bag: "):
        rep = repair(a.bag, a.out, a.compression)
    span = (rep["end_ns"] - rep["start_ns"]) / 1e9
    print(f"nnod-bag: repaired {a.bag} -> {a.out or a.bag}: {rep['messages']} messages on "
          f"{rep['channels']} topics, {span:.3f} s ({'was truncated' if rep['truncated'] else 'was complete'})")


def print_info(a: argparse.Namespace) -> None:
    """nnod-bag info: a.bag's span, completeness and topics (its truncation is in the line)."""
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always", BagTruncatedWarning)
        d = info(a.bag)
    print(f"{a.bag}: {d['messages']} messages, {(d['end_ns'] - d['start_ns']) / 1e9:.3f} s "
          f"from {d['start_ns'] / 1e9:.3f} s, "
          f"{'complete' if d['complete'] else 'truncated (run: nnod-bag repair ' + a.bag + ')'}")
    for topic, (typ, n) in sorted(d["topics"].items()):
        print(f"  {topic}  {typ}  {n}")


def run(a: argparse.Namespace) -> int:
    """The subcommand a.cmd; 1 with a message for a file that is not a readable bag."""
    try:
        (print_repair if a.cmd == "repair" else print_info)(a)
    except (BagError, OSError) as exc:
        print(f"nnod-bag: error: {exc}", file=sys.stderr)
        return 1
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())

"""nnod-record: record the racing stack's topics into an MCAP bag that rosbag2 can play.

    nnod-record --output PATH.mcap [--topics T ...] [--all] [--overwrite] [--wall-time]
                [--ros-args ...]

Discovery: every ``SCAN_S`` the graph is scanned (``get_topic_names_and_types``); each
registry topic (``topics.find_topic``), or each of ``--topics``, or with ``--all`` every
discovered topic (except hidden ones, /rosout and /parameter_events) gets a raw subscription
(CDR bytes, no decoding) with its registry QoS. Topics outside the registry are subscribed,
once they have a publisher, with QoS compatible with their publishers (best effort if any
publisher is, transient local if all are) and recorded with the publishers' offered profiles
(DDS discovery does not carry the history depth: it is recorded as 10).

Stamps: log time = the node clock at receipt. The node runs with use_sim_time (unless
``--wall-time`` or ``-p use_sim_time:=false``), so stamps are sim time; messages that come
before the first /clock are held back and stamped with it, and if no /clock arrives within
``CLOCK_WAIT_S`` (wall time) of the first held message the recorder falls back to wall time
for good (a sim that starts late is fine: nothing is decided before data arrives). Stamps never go
backwards by less than ``RESET_S`` (the ordering of /clock and data callbacks is clamped);
a larger jump back is a sim reset and is kept as is.

Crash safety: ``BagWriter`` closes a chunk once it spans ``CHUNK_SPAN_S`` of log (sim) time,
and the recorder also closes the open chunk every ``FLUSH_S`` of wall time, so a SIGKILL loses
at most min(CHUNK_SPAN_S of sim time, FLUSH_S of wall time) with a /clock (up to CLOCK_WAIT_S +
FLUSH_S while messages are held for one), however fast the sim runs. Each channel's QoS
(``offered_qos_profiles``) and type hash are written with its first message, so a cut bag has
them too; ``nnod-bag repair`` turns such a bag into a complete one. SIGINT / SIGTERM write the
summary and indexes, print one line of message counts per topic and exit 0.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Iterable, Sequence

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from .bag import BagError, BagWriter, message_class
from .node_params import close_ros, init_ros_stoppable, split_ros_args, wants_wall_time
from .topics import DEFAULT_QOS, QosSpec, find_topic, per_topic, qos_profile

SCAN_S = 0.5        # graph scan period [s, wall]
FLUSH_S = 0.25      # close the open chunk at least this often [s, wall]
CHUNK_SPAN_S = 0.25  # ... and once it spans this much log time [s, sim]
CLOCK_WAIT_S = 1.0  # hold messages this long for a first /clock, then use wall time [s]
RESET_S = 1.0       # a stamp more than this far behind the last one is a sim reset [s]
EXCLUDED = frozenset({"/rosout", "/parameter_events"})
"""Not recorded by ``--all`` (name them in ``--topics`` to record them)."""


def is_hidden(topic: str) -> bool:
    """ROS hidden names: a token starting with an underscore."""
    return any(tok.startswith("_") for tok in topic.split("/"))


SUB_DEPTH = 1000  # the recorder's own queue: a burst never drops messages (recorded QoS unchanged)


def selected_topics(names_and_types: Iterable[tuple[str, Sequence[str]]], wanted: Sequence[str] | None,
                    record_all: bool) -> dict[str, tuple[str, QosSpec | None]]:
    """The topics of a graph scan to record: {topic: (ros_type, registry QoS or None)}.

    wanted: explicit topic names (None: the registry's topics); record_all: also every other
    discovered topic except hidden and ``EXCLUDED`` ones. The first advertised type wins.
    """
    out = {}
    for topic in wanted or ():  # named registry topics: subscribe at once, before discovery
        found = find_topic(topic)
        if found is not None:
            out[topic] = (found[1].ros_type, found[1].qos)
    for topic, types in names_and_types:
        if not types:
            continue
        found = find_topic(topic)
        if wanted is not None:
            take = topic in wanted
        else:
            take = found is not None or (record_all and not is_hidden(topic) and topic not in EXCLUDED)
        if take and topic not in out:
            out[topic] = (types[0], found[1].qos if found else None)
    return out


def _spec_of(profile) -> QosSpec:
    """QosSpec of an rclpy QoSProfile (unknown/system-default policies -> ROS defaults)."""
    def name(policy, allowed, default):
        text = getattr(policy, "name", str(policy)).lower()
        return text if text in allowed else default
    history = name(profile.history, ("keep_last", "keep_all"), "keep_last")
    depth = int(profile.depth) if profile.depth > 0 else (DEFAULT_QOS.depth if history == "keep_last" else 0)
    return QosSpec(depth=depth,
                   reliability=name(profile.reliability, ("reliable", "best_effort"), "reliable"),
                   durability=name(profile.durability, ("volatile", "transient_local"), "volatile"),
                   history=history)


def adapted_qos(offered: Sequence[QosSpec]) -> QosSpec:
    """Subscription QoS that matches every offered profile (rosbag2's rule): best effort if
    any publisher is, transient local only if all are; keep_last with the largest depth."""
    if not offered:
        return DEFAULT_QOS
    best_effort = any(q.reliability == "best_effort" for q in offered)
    transient = all(q.durability == "transient_local" for q in offered)
    depth = max([q.depth for q in offered if q.history == "keep_last"] or [DEFAULT_QOS.depth])
    return QosSpec(depth=max(depth, 1), reliability="best_effort" if best_effort else "reliable",
                   durability="transient_local" if transient else "volatile")


class Recorder:
    """Subscribes raw to the selected topics of ``node`` and writes what arrives to ``writer``.

    Call ``scan()`` now and then (graph discovery) and ``poll()`` often (flush, clock
    fallback); ``close()`` finishes the bag. sim_time: stamp by the node clock (sim time)
    once a /clock has arrived, else wall time.
    """

    def __init__(self, node, writer: BagWriter, topics: Sequence[str] | None = None,
                 record_all: bool = False, sim_time: bool = True, clock_wait_s: float = CLOCK_WAIT_S) -> None:
        self.node = node
        self.writer = writer
        self.wanted = None if topics is None else list(topics)
        self.record_all = record_all
        self.mode = "wait" if sim_time else "wall"
        self._clock_wait_s = clock_wait_s
        self._held_since = 0.0  # monotonic time of the first held message
        self._subs: dict[str, object] = {}
        self._skipped: set[str] = set()
        self._held: list[tuple[str, str, list[QosSpec], bytes, int]] = []  # before the first /clock
        self._last_ns = 0
        self._clock_ns: int | None = None  # latest /clock seen by our own subscription
        self._dirty = False
        self.counts: dict[str, int] = {}
        if sim_time:  # the node clock reads 0 both before the first /clock and at sim time 0
            node.create_subscription(Clock, "/clock", self._on_clock, qos_profile(DEFAULT_QOS))

    def _on_clock(self, msg) -> None:
        self._clock_ns = int(msg.clock.sec) * 10**9 + int(msg.clock.nanosec)
        self._update_mode()

    # ------------------------------------------------------------------ discovery
    def scan(self) -> None:
        """Subscribe to every newly discovered topic that is to be recorded."""
        found = selected_topics(self.node.get_topic_names_and_types(), self.wanted, self.record_all)
        for topic, (ros_type, qos) in found.items():
            if topic in self._subs or topic in self._skipped:
                continue
            try:
                cls = message_class(ros_type)
            except BagError as exc:
                self._skipped.add(topic)
                self.node.get_logger().warn(f"not recording {topic}: {exc}")
                continue
            if qos is None:  # match the publishers; wait until there is one to match
                offered = [_spec_of(i.qos_profile) for i in self.node.get_publishers_info_by_topic(topic)]
                if not offered:
                    continue
                sub_qos, recorded = adapted_qos(offered), offered
            else:
                sub_qos, recorded = qos, [qos]
            self._subs[topic] = self.node.create_subscription(
                cls, topic, lambda data, t=topic, r=ros_type, q=recorded: self._on_message(t, r, q, data),
                qos_profile(dataclasses.replace(sub_qos, depth=max(sub_qos.depth, SUB_DEPTH))
                               if sub_qos.history == "keep_last" else sub_qos), raw=True)
            self.counts.setdefault(topic, 0)
            self.node.get_logger().info(f"recording {topic} [{ros_type}] ({sub_qos.describe()})")

    # ------------------------------------------------------------------ messages
    def _on_message(self, topic: str, ros_type: str, qos: list[QosSpec], data: bytes) -> None:
        self._update_mode()
        if self.mode == "wait":
            if not self._held:
                self._held_since = time.monotonic()
            self._held.append((topic, ros_type, qos, bytes(data), time.time_ns()))
            return
        self._write(topic, ros_type, qos, data, self._now_ns())

    def _now_ns(self) -> int:
        if self.mode == "sim":  # the node clock, or our /clock if the time source lags behind it
            t = max(self.node.get_clock().now().nanoseconds, self._clock_ns or 0)
        else:
            t = time.time_ns()
        if t < self._last_ns and self._last_ns - t <= RESET_S * 1e9:
            t = self._last_ns
        self._last_ns = t
        return t

    def _write(self, topic: str, ros_type: str, qos: list[QosSpec], data: bytes, stamp_ns: int) -> None:
        self.writer.write(topic, ros_type, bytes(data), stamp_ns, qos=qos)
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self._dirty = True

    def _update_mode(self, closing: bool = False) -> None:
        if self.mode != "wait":
            return
        if self._clock_ns is not None or self.node.get_clock().now().nanoseconds > 0:
            self.mode = "sim"
            stamp = self._now_ns()
            for topic, ros_type, qos, data, _ in self._held:
                self._write(topic, ros_type, qos, data, stamp)
        elif self._held and (closing or time.monotonic() - self._held_since > self._clock_wait_s):
            self.mode = "wall"
            self.node.get_logger().warn("no /clock " + ("received" if closing else f"within {self._clock_wait_s:g} s")
                                        + ": stamping by wall time")
            for topic, ros_type, qos, data, recv_ns in self._held:
                self._write(topic, ros_type, qos, data, max(recv_ns, self._last_ns))
                self._last_ns = max(recv_ns, self._last_ns)
        else:
            return
        self._held.clear()

    def poll(self) -> None:
        """Resolve the clock mode and close the open chunk (bounds the crash loss)."""
        self._update_mode()
        if self._dirty:
            self.writer.flush()
            self._dirty = False

    def close(self) -> None:
        """Write what is held back (wall stamps if no /clock ever came), then finish the bag."""
        self._update_mode(closing=True)
        self.writer.close()

    def summary(self) -> str:
        """One line: total and messages per topic."""
        return f"nnod-record: {sum(self.counts.values())} messages to {self.writer.path} ({per_topic(self.counts)})"


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="nnod-record", description="Record the racing stack's topics into a rosbag2-compatible "
        "MCAP bag (stamps in sim time). Stop with SIGINT or SIGTERM. ROS arguments go after --ros-args.")
    p.add_argument("--output", "-o", required=True, metavar="PATH.mcap", help="bag file to write")
    p.add_argument("--topics", nargs="+", metavar="T", help="record only these topics (registry or not)")
    p.add_argument("--all", action="store_true",
                   help="also record every other discovered topic (not hidden ones, /rosout, /parameter_events)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.add_argument("--wall-time", action="store_true", help="stamp by wall time instead of sim time")
    return p.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    own, ros = split_ros_args(argv)
    return record(parse_args(own), ros)


def record(args: argparse.Namespace, ros: list[str]) -> int:
    """Record until SIGINT / SIGTERM; 2 for contradicting options, 1 if the bag cannot be made."""
    if args.topics and args.all:
        print("nnod-record: error: --topics and --all exclude each other", file=sys.stderr)
        return 2
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        writer = BagWriter(out, overwrite=args.overwrite, chunk_flush_s=CHUNK_SPAN_S)
    except (BagError, OSError) as exc:
        print(f"nnod-record: error: {exc}", file=sys.stderr)
        return 1

    stop = init_ros_stoppable("nnod-record", ros)
    sim_time = not (args.wall_time or wants_wall_time(ros))
    node = rclpy.create_node("nnod_record", parameter_overrides=[
        Parameter("use_sim_time", Parameter.Type.BOOL, sim_time)])
    rec = Recorder(node, writer, topics=args.topics, record_all=args.all, sim_time=sim_time)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        next_scan = next_flush = time.monotonic()
        while not stop:
            now = time.monotonic()
            if now >= next_scan:
                rec.scan()
                next_scan = now + SCAN_S
            if now >= next_flush:
                rec.poll()
                next_flush = now + FLUSH_S
            ex.spin_once(timeout_sec=0.05)
    finally:
        rec.close()
        print(rec.summary(), flush=True)
        close_ros(node, ex)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""nnod-replay: republish a bag on its recorded time.

    nnod-replay BAG [--rate R] [--loop] [--topics T ...] [--start S] [--no-clock]
                [--delay S] [--wait-for T ...] [--ros-args ...]

Each topic is published with its recorded type and QoS (the channel's first
``offered_qos_profiles`` entry, else the registry's, else reliable/volatile/keep_last 10), as
the recorded CDR bytes (no re-serialisation: subscribers get identical data). Messages go out
in file order, at wall time = start + (log time - first log time) / rate.

Clock: if the bag holds /clock it is republished as recorded; otherwise (unless
``--no-clock``) a /clock message with the log time is published before every message whose
log time is newer than the last one sent. With ``--no-clock`` no /clock goes out at all.

A missing or corrupt bag is a clear error (exit 1); a truncated bag (crashed recorder) is
played up to its last complete chunk, with a warning. Prints messages per topic at the end;
SIGINT / SIGTERM stop early (exit 0).
"""
from __future__ import annotations

import argparse
import sys
import time
import warnings
from typing import Sequence

import rclpy
import yaml
from rosgraph_msgs.msg import Clock

from .bag import BagError, BagReader, BagTruncatedWarning, message_class, reported_truncation
from .node_params import close_ros, init_ros_stoppable, split_ros_args
from .msg_fields import stamp_from_ns
from .topics import DEFAULT_QOS, QosSpec, find_topic, per_topic, qos_profile

CLOCK = "/clock"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
WAIT_FOR_S = 10.0  # --wait-for gives up after this long [s]


def recorded_qos(meta: dict[str, str]) -> QosSpec | None:
    """First profile of a channel's ``offered_qos_profiles`` metadata, or None if absent/bad."""
    text = meta.get("offered_qos_profiles")
    if not text:
        return None
    try:
        profiles = yaml.safe_load(text)
        q = profiles[0]
        history = q.get("history", "keep_last")
        depth = int(q.get("depth", DEFAULT_QOS.depth))
        return QosSpec(depth=depth if depth > 0 or history == "keep_all" else DEFAULT_QOS.depth,
                       reliability=q.get("reliability", "reliable"),
                       durability=q.get("durability", "volatile"), history=history)
    except (yaml.YAMLError, TypeError, KeyError, IndexError, ValueError, AttributeError):
        return None


def bag_channels(reader: BagReader) -> dict[str, tuple[str, QosSpec, int]]:
    """{topic: (ros_type, QoS, message count)} over the readable part of the bag (warns with
    ``BagTruncatedWarning`` for a truncated one)."""
    out: dict[str, list] = {}
    # BagReader has no public per-channel metadata yet; _scan is the same package's walk.
    for kind, channel, schema, _ in reader._scan():
        if kind not in ("channel", "message"):
            continue
        entry = out.get(channel.topic)
        if entry is None:
            found = find_topic(channel.topic)
            qos = recorded_qos(channel.metadata) or (found[1].qos if found else DEFAULT_QOS)
            entry = out[channel.topic] = [schema.name if schema is not None else "", qos, 0]
        entry[2] += kind == "message"
    return {t: (typ, q, n) for t, (typ, q, n) in out.items()}


class Player:
    """Publishes the messages of ``reader`` from ``node`` (see module docstring); channels:
    ``bag_channels(reader)``."""

    def __init__(self, node, reader: BagReader, channels: dict[str, tuple[str, QosSpec, int]],
                 topics: Sequence[str] | None = None, clock: bool = True) -> None:
        self.node = node
        self.reader = reader
        wanted = set(channels) if topics is None else set(topics)
        missing = sorted(wanted - set(channels))
        if missing:
            node.get_logger().warn(f"not in the bag: {', '.join(missing)}")
        if not clock:
            wanted.discard(CLOCK)
        self.synth_clock = clock and CLOCK not in wanted
        self.pubs: dict[str, object] = {}
        for topic in sorted(wanted & set(channels)):
            ros_type, qos, _ = channels[topic]
            try:
                cls = message_class(ros_type)
            except BagError as exc:
                node.get_logger().warn(f"not replaying {topic}: {exc}")
                continue
            self.pubs[topic] = node.create_publisher(cls, topic, qos_profile(qos))
        if self.synth_clock:
            self._clock_pub = node.create_publisher(message_class(CLOCK_TYPE), CLOCK, qos_profile(DEFAULT_QOS))
        self.counts = {t: 0 for t in self.pubs}
        self._last_clock_ns = -1

    def wait_for(self, topics: Sequence[str], timeout_s: float, stop) -> bool:
        """Wait until each of ``topics`` has a matched subscription (False on timeout)."""
        deadline = time.monotonic() + timeout_s
        pubs = [self.pubs[t] for t in topics if t in self.pubs]
        while any(p.get_subscription_count() < 1 for p in pubs):
            if time.monotonic() > deadline or stop():
                return False
            time.sleep(0.02)
        return True

    def play(self, rate: float = 1.0, start_s: float = 0.0, stop=lambda: False) -> None:
        """One pass over the bag: messages from ``start_s`` [s] after the bag's first log time."""
        t_bag0 = t_wall0 = None
        for m in self.reader.messages(raw=True):
            if stop():
                return
            if t_bag0 is None:
                t_bag0 = m.log_time_ns + int(round(start_s * 1e9))
            if m.log_time_ns < t_bag0 or m.topic not in self.pubs:
                continue
            if t_wall0 is None:
                t_wall0 = time.monotonic()
            target = t_wall0 + (m.log_time_ns - t_bag0) / 1e9 / rate
            while (now := time.monotonic()) < target:
                if stop():
                    return
                time.sleep(min(target - now, 0.05))
            if self.synth_clock and m.log_time_ns > self._last_clock_ns:
                self._clock_pub.publish(Clock(clock=stamp_from_ns(m.log_time_ns)))
                self._last_clock_ns = m.log_time_ns
            self.pubs[m.topic].publish(m.msg)
            self.counts[m.topic] += 1
        self._last_clock_ns = -1  # a loop starts the clock again

    def summary(self) -> str:
        return f"nnod-replay: {sum(self.counts.values())} messages from {self.reader.path} ({per_topic(self.counts)})"


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="nnod-replay", description="Republish an MCAP bag on its recorded time, with /clock. "
        "ROS arguments go after --ros-args.")
    p.add_argument("bag", metavar="BAG", help="MCAP bag (e.g. from nnod-record)")
    p.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1)")
    p.add_argument("--loop", action="store_true", help="play again and again until stopped")
    p.add_argument("--topics", nargs="+", metavar="T", help="replay only these topics")
    p.add_argument("--start", type=float, default=0.0, metavar="S",
                   help="skip the first S seconds of the bag (log time)")
    p.add_argument("--no-clock", action="store_true", help="publish no /clock (neither recorded nor made)")
    p.add_argument("--delay", type=float, default=0.5, metavar="S",
                   help="wait S seconds after advertising before playing (discovery; default 0.5)")
    p.add_argument("--wait-for", nargs="+", default=[], metavar="T",
                   help=f"before playing, wait (up to {WAIT_FOR_S:g} s) until each topic T has a subscriber")
    a = p.parse_args(argv)
    if not a.rate > 0:
        p.error("--rate must be > 0")
    if a.start < 0 or a.delay < 0:
        p.error("--start and --delay must be >= 0")
    return a


def main(argv: Sequence[str] | None = None) -> int:
    own, ros = split_ros_args(argv)
    return replay(parse_args(own), ros)


def replay(args: argparse.Namespace, ros: list[str]) -> int:
    """Play args.bag (once, or looped until SIGINT / SIGTERM); 1 with a message on a bad bag."""
    try:
        reader = BagReader(args.bag)
        with reported_truncation("nnod-replay: warning: "):
            channels = bag_channels(reader)
    except BagError as exc:
        print(f"nnod-replay: error: {exc}", file=sys.stderr)
        return 1

    stopped = init_ros_stoppable("nnod-replay", ros)
    node = rclpy.create_node("nnod_replay")
    rc = 0
    try:
        player = Player(node, reader, channels, topics=args.topics, clock=not args.no_clock)
        if not player.pubs:
            print(f"nnod-replay: error: nothing to replay in {args.bag}", file=sys.stderr)
            return 1
        if args.wait_for and not player.wait_for(args.wait_for, WAIT_FOR_S, lambda: bool(stopped)):
            node.get_logger().warn(f"no subscriber on {args.wait_for} within {WAIT_FOR_S:g} s; playing anyway")
        end = time.monotonic() + args.delay
        while time.monotonic() < end and not stopped:
            time.sleep(0.02)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", BagTruncatedWarning)  # reported above
            while not stopped:
                player.play(args.rate, args.start, stop=lambda: bool(stopped))
                if not args.loop:
                    break
        time.sleep(0.2)  # let reliable delivery finish before the publishers go
        print(player.summary(), flush=True)
    except BagError as exc:
        print(f"nnod-replay: error: {exc}", file=sys.stderr)
        rc = 1
    finally:
        close_ros(node)
    return rc


if __name__ == "__main__":
    sys.exit(main())

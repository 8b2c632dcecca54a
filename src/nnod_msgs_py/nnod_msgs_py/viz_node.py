"""nnod-viz: live rerun view of the race.

    nnod-viz [--save FILE.rrd] [--serve [--bind IP] [--port N]] [--track SPEC] [--ros-args ...]

Subscribes to every registry topic it discovers (graph scan every 0.5 s; registry QoS, so the
transient-local /race/events history arrives too) and logs it with ``viz.RaceViz`` (layout:
see ``viz``; plans on the node clock, which runs on sim time unless
``-p use_sim_time:=false``). Sinks, at least one:
  --save FILE.rrd   stream to a file (the footer is written on SIGINT / SIGTERM)
  --serve           a rerun gRPC server on --bind (default 127.0.0.1, loopback only) and --port
                    (default 9876, 0 = any free port); connect with
                    ``rerun rerun+http://127.0.0.1:PORT/proxy``. The URL is printed.
rerun's own web-viewer server cannot be bound to loopback (it always listens on all
interfaces), so it is not started.
SIGINT / SIGTERM flush, close the file and exit 0.
"""
from __future__ import annotations

import argparse
import socket
import sys
import time
from typing import Sequence

import rclpy
import rerun as rr
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from .bag import BagError, message_class
from .node_params import close_ros, init_ros_stoppable, split_ros_args, wants_wall_time
from .record_node import SCAN_S
from .topics import TOPICS, find_topic, per_topic, qos_profile
from .viz import RaceViz, default_blueprint, log_track_spec, make_recording

DRAWN = frozenset(TOPICS) - {"clock", "odom"}
"""Registry keys the viewer subscribes to."""


class VizNode:
    """Subscribes to the drawn registry topics of ``node`` and logs them to ``viz``."""

    def __init__(self, node, viz) -> None:
        self.node = node
        self.viz = viz
        self._subs: dict[str, object] = {}
        self.counts: dict[str, int] = {}

    def scan(self) -> None:
        """Subscribe to newly discovered topics of the registry."""
        for topic, types in self.node.get_topic_names_and_types():
            found = find_topic(topic)
            if topic in self._subs or found is None or found[0] not in DRAWN:
                continue
            key, spec, _ = found
            if spec.ros_type not in types:
                self.node.get_logger().warn(f"{topic}: advertised as {types}, expected {spec.ros_type}; skipped")
                self._subs[topic] = None
                continue
            try:
                cls = message_class(spec.ros_type)
            except BagError as exc:
                self.node.get_logger().warn(f"{topic}: {exc}")
                self._subs[topic] = None
                continue
            self._subs[topic] = self.node.create_subscription(
                cls, topic, lambda msg, t=topic: self._on_message(t, msg), qos_profile(spec.qos))
            self.counts[topic] = 0

    def _on_message(self, topic: str, msg) -> None:
        if self.viz.log_message(topic, msg, self.node.get_clock().now().nanoseconds):
            self.counts[topic] += 1
        elif self.viz.errors.get(topic) == 1:
            self.node.get_logger().warn(self.viz.last_error[topic])

    def summary(self) -> str:
        return f"nnod-viz: {sum(self.counts.values())} messages logged ({per_topic(self.counts)})"


def free_port(host: str) -> int:
    """A TCP port that is free on ``host`` right now (rerun's sink does not report the port
    it picks for 0)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="nnod-viz", description="Live rerun view of the race: save to a file and/or serve it "
        "over gRPC on loopback. ROS arguments go after --ros-args.")
    p.add_argument("--save", metavar="FILE.rrd", help="stream the recording to this file")
    p.add_argument("--serve", action="store_true", help="serve the recording over gRPC (see --bind, --port)")
    p.add_argument("--bind", default="127.0.0.1", metavar="IP",
                   help="address of the gRPC server (default 127.0.0.1; 0.0.0.0 exposes it to the network)")
    p.add_argument("--port", type=int, default=9876, help="gRPC port (default 9876; 0 = any free port)")
    p.add_argument("--track", metavar="SPEC", help="track to draw: default, thunderhill, a TUMFTM name or a CSV")
    a = p.parse_args(argv)
    if not (a.save or a.serve):
        p.error("give --save FILE.rrd and/or --serve")
    return a


def main(argv: Sequence[str] | None = None) -> int:
    own, ros = split_ros_args(argv)
    return view(parse_args(own), ros)


def open_recording(args: argparse.Namespace):
    """The rerun recording with its sinks (--save file, --serve gRPC server) and a RaceViz on
    it, the track of --track drawn. Raises ValueError (TrackError) for an unknown track."""
    rec = make_recording()
    sinks = []
    if args.save:
        sinks.append(rr.FileSink(args.save))
    if args.serve:
        server = rr.GrpcServerSink(bind_ip=args.bind, port=args.port or free_port(args.bind))
        sinks.append(server)
    rec.set_sinks(*sinks, default_blueprint=default_blueprint())
    if args.serve:
        print(f"nnod-viz: serving {server.uri} (open with: rerun {server.uri})", flush=True)
    viz = RaceViz(rec)
    if args.track:
        try:
            log_track_spec(viz, args.track)
        except ValueError:
            rec.disconnect()
            raise
    return rec, viz


def view(args: argparse.Namespace, ros: list[str]) -> int:
    """Log the live topics until SIGINT / SIGTERM; 1 with a message for an unknown track."""
    try:
        rec, viz = open_recording(args)
    except ValueError as exc:  # TrackError
        print(f"nnod-viz: error: {exc}", file=sys.stderr)
        return 1
    stop = init_ros_stoppable("nnod-viz", ros)
    node = rclpy.create_node("nnod_viz", parameter_overrides=[
        Parameter("use_sim_time", Parameter.Type.BOOL, not wants_wall_time(ros))])
    vn = VizNode(node, viz)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    try:
        next_scan = time.monotonic()
        while not stop:
            if time.monotonic() >= next_scan:
                vn.scan()
                next_scan = time.monotonic() + SCAN_S
            ex.spin_once(timeout_sec=0.05)
    finally:
        rec.flush()
        rec.disconnect()
        print(vn.summary(), flush=True)
        if viz.errors:
            print(viz.error_summary(), file=sys.stderr)
        close_ros(node, ex)
    return 0


if __name__ == "__main__":
    sys.exit(main())

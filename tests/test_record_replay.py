"""nnod-record and nnod-replay over real DDS: a publisher process (tests/ros_publisher_helper.py)
and the recorder in separate processes; the bag read back by BagReader and rosbags; a
SIGKILLed recorder leaves a bag that reaches to within 1 s of the kill; nnod-replay of that
bag reproduces the /race/state stream byte for byte (received in this process)."""
import os
import signal
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from nnod_msgs_py.bag import BagReader, BagTruncatedWarning

HERE = Path(__file__).resolve().parent
PUBLISHER = HERE / "ros_publisher_helper.py"
T0 = 5_000_000_000   # = ros_publisher_helper.T0
RATE = 50.0          # ticks per second (wall and sim)
DT = int(1e9 / RATE)
TOPICS = {"/clock": "rosgraph_msgs/msg/Clock", "/race/state": "sensor_msgs/msg/JointState",
          "/ego/control": "sensor_msgs/msg/JointState"}


def command(script: str, module: str) -> list[str]:
    """The console script next to this interpreter, else ``python -m module``."""
    exe = Path(sys.executable).parent / script
    return [str(exe)] if exe.exists() else [sys.executable, "-m", module]


RECORD = command("nnod-record", "nnod_msgs_py.record_node")
REPLAY = command("nnod-replay", "nnod_msgs_py.replay_node")




def output(p) -> str:
    return Path(p.log_path).read_text()


def wait_exit(p, timeout):
    try:
        return p.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{p.args} still running after {timeout} s:\n{output(p)}")


def test_help_is_fast_and_needs_no_ros():
    for cmd in (RECORD, REPLAY):
        t = time.monotonic()
        out = subprocess.run([*cmd, "--help"], capture_output=True, text=True, timeout=30)
        assert out.returncode == 0 and "usage:" in out.stdout
        assert time.monotonic() - t < 10


def test_record_sigint_gives_complete_bag(tmp_path, procs):
    bag = tmp_path / "race.mcap"
    ticks = 60
    rec = procs([*RECORD, "--output", bag, "--ros-args", "-p", "use_sim_time:=true"], "record")
    pub = procs([sys.executable, PUBLISHER, "--ticks", ticks, "--rate", RATE], "publisher")
    assert wait_exit(pub, 40) == 0, output(pub)
    time.sleep(0.3)
    rec.send_signal(signal.SIGINT)
    assert wait_exit(rec, 15) == 0, output(rec)
    summary = output(rec).strip().splitlines()[-1]
    assert summary.startswith("nnod-record:") and "/race/state" in summary

    reader = BagReader(bag)
    topics = reader.topics()
    assert reader.truncated is False
    assert {t: typ for t, (typ, _) in topics.items()} == TOPICS
    for topic, (_, n) in topics.items():
        assert abs(n - ticks) <= 1, (topic, n)
    msgs = list(reader.messages())
    stamps = [m.log_time_ns for m in msgs]
    assert stamps == sorted(stamps)
    assert T0 <= stamps[0] and stamps[-1] <= T0 + (ticks - 1) * DT  # sim time, not wall time
    # Stamped by the node clock (sim time, the range check above): near the header. /clock and
    # /race/state reach the recorder over separate DDS topics, so on a loaded 2-core machine its
    # clock can lag a few ticks at 50 Hz (6 seen in CI); wall time would be seconds off.
    for m in msgs:
        if m.topic == "/race/state":
            header = m.msg.header.stamp.sec * 10**9 + m.msg.header.stamp.nanosec
            assert abs(m.log_time_ns - header) <= 10 * DT

    with AnyReader([bag]) as any_reader:  # an independent reader
        conns = {c.topic: c for c in any_reader.connections}
        assert {t: c.msgtype for t, c in conns.items()} == TOPICS
        assert {t: c.msgcount for t, c in conns.items()} == {t: n for t, (_, n) in topics.items()}
        seen = [any_reader.deserialize(raw, c.msgtype).name
                for c, _, raw in any_reader.messages(connections=[conns["/race/state"]])]
        assert seen[0][:2] == ["ego/x", "ego/y"]
        times = [t for _, t, _ in any_reader.messages()]
        assert times == sorted(times)

    with open(bag, "rb") as f:  # rosbag2 needs the offered QoS with every channel
        channels = make_reader(f).get_summary().channels.values()
        for ch in channels:
            qos = yaml.safe_load(ch.metadata["offered_qos_profiles"])
            assert qos[0]["reliability"] == "reliable" and qos[0]["durability"] == "volatile"


def test_sigkilled_recorder_then_replay(tmp_path, procs):
    bag = tmp_path / "killed.mcap"
    progress = tmp_path / "progress.txt"
    rec = procs([*RECORD, "--output", bag], "record")
    pub = procs([sys.executable, PUBLISHER, "--ticks", 400, "--rate", RATE, "--progress", progress], "publisher")
    deadline = time.monotonic() + 40
    tick = -1
    while tick < 100:  # 2 s of recording
        assert time.monotonic() < deadline and pub.poll() is None, output(pub)
        time.sleep(0.02)
        if progress.exists():
            tick = int(progress.read_text().split()[0])
    os.kill(rec.pid, signal.SIGKILL)
    last_stamp = int(progress.read_text().split()[1])  # published by the time of the kill
    assert wait_exit(rec, 10) == -signal.SIGKILL
    os.killpg(pub.pid, signal.SIGKILL)

    reader = BagReader(bag)
    with pytest.warns(BagTruncatedWarning):
        msgs = list(reader.messages(raw=True))
    assert reader.truncated
    stamps = [m.log_time_ns for m in msgs]
    assert stamps == sorted(stamps)
    assert stamps[-1] >= last_stamp - 10**9, f"lost {(last_stamp - stamps[-1]) / 1e9:.2f} s"
    recorded = [m.msg for m in msgs if m.topic == "/race/state"]
    n_clock = sum(m.topic == "/clock" for m in msgs)
    assert len(recorded) >= 50

    # Replay that (truncated) bag; receive /race/state and /clock here.
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from nnod_msgs_py.topics import qos_profile

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    got = {"/race/state": [], "/clock": []}
    try:
        node = rclpy.create_node("test_replay_listener", context=ctx)
        node.create_subscription(JointState, "/race/state", got["/race/state"].append,
                                 qos_profile("race_state"), raw=True)
        node.create_subscription(Clock, "/clock", got["/clock"].append, qos_profile("clock"), raw=True)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        spinner = threading.Thread(target=ex.spin, daemon=True)
        spinner.start()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            play = procs([*REPLAY, bag, "--rate", 2.0, "--wait-for", "/race/state", "/clock"], "replay")
            assert wait_exit(play, 40) == 0, output(play)
        end = time.monotonic() + 5
        while len(got["/race/state"]) < len(recorded) and time.monotonic() < end:
            time.sleep(0.05)
        ex.shutdown(timeout_sec=2)
    finally:
        rclpy.try_shutdown(context=ctx)
    assert "truncated" in output(play)
    assert len(got["/race/state"]) == len(recorded)
    assert got["/race/state"] == recorded  # identical CDR bytes, same order
    assert len(got["/clock"]) == n_clock  # the recorded /clock, republished

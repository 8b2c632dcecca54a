"""MCAP bags: our writer read back by our reader and, independently, by rosbags' AnyReader,
the mcap reader (CRCs validated) and mcap_ros2's decoder; crash recovery from truncated
files and from a writer killed with SIGKILL."""
import json
import os
import random
import shutil
import signal
import struct
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import NonSeekingReader, make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import Float64MultiArray

from nnod_msgs_py import wrappers as W
from nnod_msgs_py.bag import (BagError, BagReader, BagTruncatedWarning, BagWriter,
                              message_definition, serialize, type_hash)

T0 = 1_000_000_000  # first log time [ns]
DT = 10_000_000     # 10 ms between ticks
CARS = ("ego", "rival")
JS = "sensor_msgs/msg/JointState"


def state(i):
    x = np.array([[i, 0.5 * i, 0.1, 10.0], [i + 3.0, -1.0, -0.2, 9.5]])
    return W.RaceState(T0 + i * DT, CARS, x, [i, i + 3.0], [0.2, -0.1], [i, i + 3.0], [0, 8 if i == 3 else 0])


def write_race(path, ticks=40, **kw):
    """A small race: every tick /clock, /race/state, /ego/odom, /ego/control, /ego/plan,
    /rival/control as raw CDR; events and diagnostics now and then. Returns what was written."""
    written = []
    with BagWriter(path, **kw) as bag:
        for i in range(ticks):
            t = T0 + i * DT
            items = [("/clock", "rosgraph_msgs/msg/Clock", W.clock(t)),
                     ("/race/state", JS, state(i).to_msg()),
                     ("/ego/odom", "nav_msgs/msg/Odometry", W.odometry(t, "ego", state(i).x[0])),
                     ("/ego/control", JS, W.Control(t, 0.1 * i, -0.01 * i).to_msg()),
                     ("/ego/plan", "std_msgs/msg/Float64MultiArray",
                      W.Plan(CARS, np.full((2, 3, 4), float(i))).to_msg())]
            if i % 10 == 0:
                items.append(("/race/events", "std_msgs/msg/String",
                              W.RaceEvent(t, "lap", ("ego",), {"lap": i // 10}).to_msg()))
                items.append(("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray",
                              W.PlannerDiagnostics(t, "ego", 2.5, i, True, False, 0, "neural_nod").to_msg()))
            for topic, typ, msg in items:
                bag.write(topic, typ, msg, t)
                written.append((topic, typ, t, msg))
            rival = W.Control(t, -0.1, 0.02).to_msg()
            bag.write("/rival/control", JS, serialize(rival), t, publish_time_ns=t - 1)
            written.append(("/rival/control", JS, t, rival))
    return written


@pytest.fixture(scope="module")
def race(tmp_path_factory):
    path = tmp_path_factory.mktemp("bag") / "race.mcap"
    return path, write_race(path)


def test_our_reader_round_trip(race):
    path, written = race
    reader = BagReader(path)
    got = list(reader)
    assert reader.truncated is False
    assert [(m.topic, m.ros_type, m.log_time_ns) for m in got] == [w[:3] for w in written]
    assert all(m.msg == w[3] for m, w in zip(got, written))
    counts = {}
    for topic, typ, _, _ in written:
        counts[topic] = (typ, counts.get(topic, (typ, 0))[1] + 1)
    assert reader.topics() == counts
    states = [W.RaceState.from_msg(m.msg) for m in reader.messages(topics="/race/state")]
    assert [s.stamp_ns for s in states] == [T0 + i * DT for i in range(40)]
    np.testing.assert_array_equal(states[7].x, state(7).x)
    assert list(states[3].status) == [0, 8]
    raw = next(reader.messages(topics=["/rival/control"], raw=True))
    assert W.Control.from_msg(deserialize_message(raw.msg, W.JointState)).delta == 0.02


def test_rosbags_reads_the_bare_mcap(race):
    path, written = race
    with AnyReader([path]) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert {t: (c.msgtype, c.msgcount) for t, c in conns.items()} == BagReader(path).topics()
        assert conns["/race/events"].ext.offered_qos_profiles[0].depth == 100
        assert conns["/race/events"].ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"
        for c in reader.connections:  # schema text and channel hash agree (rosbags hashes the text)
            assert reader.typestore.hash_rihs01(c.msgtype) == type_hash(c.msgtype)
        got = [(c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]
    assert sorted((t, ts) for t, ts, _ in got) == sorted((w[0], w[2]) for w in written)
    by_topic = {}
    for topic, t, msg in got:
        by_topic.setdefault(topic, []).append((t, msg))
    t, st = by_topic["/race/state"][5]
    assert t == T0 + 5 * DT and st.header.stamp.nanosec == (T0 + 5 * DT) % 10**9
    np.testing.assert_array_equal(st.position, state(5).to_msg().position)
    assert list(st.name) == list(state(5).to_msg().name)
    assert [m.position.tolist() for _, m in by_topic["/rival/control"][:1]] == [[-0.1, 0.02]]
    assert json.loads(by_topic["/race/events"][1][1].data)["detail"] == {"lap": 1}
    (status,) = by_topic["/diagnostics"][0][1].status
    assert status.name == "nnod_planner/ego" and status.values[0].value == "2.5"
    assert by_topic["/ego/odom"][2][1].child_frame_id == "ego/base_link"
    assert by_topic["/ego/plan"][4][1].data.tolist() == [4.0] * 24


def test_mcap_reader_with_crcs_and_metadata(race):
    path, written = race
    with open(path, "rb") as f:  # non-seeking: validates chunk CRCs and the data-section CRC
        assert sum(1 for _ in NonSeekingReader(f, validate_crcs=True).iter_messages()) == len(written)
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(written)
        assert summary.statistics.message_end_time == written[-1][2]
        assert all(s.encoding == "ros2msg" for s in summary.schemas.values())
        chans = {c.topic: c for c in summary.channels.values()}
        assert all(c.message_encoding == "cdr" for c in chans.values())
        for topic, chan in chans.items():
            (qos,) = yaml.safe_load(chan.metadata["offered_qos_profiles"])
            assert qos["reliability"] == "reliable" and qos["history"] == "keep_last"
            assert qos["durability"] == ("transient_local" if topic == "/race/events" else "volatile")
            assert chan.metadata["topic_type_hash"].startswith("RIHS01_")
        decoded = [m.decoded_message for m in reader.iter_decoded_messages(topics=["/ego/control"])]
        assert [list(d.position) for d in decoded[:2]] == [[0.0, 0.0], [0.1, -0.01]]
        (meta,) = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
    info = yaml.safe_load(meta.metadata["serialized_metadata"])
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["message_count"] == len(written)
    assert info["duration"]["nanoseconds"] == written[-1][2] - T0
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert topics["/race/state"]["message_count"] == 40
    assert topics["/race/events"]["topic_metadata"]["offered_qos_profiles"][0]["depth"] == 100


def test_message_definition_text():
    text = message_definition("nav_msgs/msg/Odometry")
    own = (Path(sys.prefix) / "share/nav_msgs/msg/Odometry.msg").read_text()
    assert text.startswith(own)
    blocks = text.split("\n" + "=" * 80 + "\n")
    names = [b.split("\n", 1)[0] for b in blocks[1:]]
    assert all(n.startswith("MSG: ") for n in names)
    # rosbag2's order: each dependency once, sorted, depth first
    assert [n[len("MSG: "):] for n in names] == [
        "geometry_msgs/PoseWithCovariance", "geometry_msgs/Pose", "geometry_msgs/Point",
        "geometry_msgs/Quaternion", "geometry_msgs/TwistWithCovariance", "geometry_msgs/Twist",
        "geometry_msgs/Vector3", "std_msgs/Header", "builtin_interfaces/Time"]
    store = get_typestore(Stores.EMPTY)  # an independent parser accepts it and hashes it alike
    from rosbags.typesys import get_types_from_msg
    store.register(get_types_from_msg(text, "nav_msgs/msg/Odometry"))
    assert store.hash_rihs01("nav_msgs/msg/Odometry") == type_hash("nav_msgs/msg/Odometry")
    with pytest.raises(BagError, match="definition"):
        message_definition("nope_msgs/msg/Nothing")


def test_serialize_is_exact():
    store = get_typestore(Stores.ROS2_JAZZY)
    msgs = [W.Control(1, 2.0, 3.0).to_msg(), W.JointState(), Float64MultiArray(),
            W.String(data="héllo"), W.PlannerDiagnostics(1, "ego", 1.0, 2, True, False, 0, "p").to_msg(),
            W.odometry(1, "ego", [1, 2, 3, 4]), W.Plan(CARS, np.ones((2, 2, 4))).to_msg()]
    for msg in msgs:
        data = serialize(msg)
        assert len(data) <= len(serialize_message(msg))
        assert deserialize_message(data, type(msg)) == msg
        typ = f"{type(msg).__module__.split('.')[0]}/msg/{type(msg).__name__}"
        store.deserialize_cdr(data, typ)  # strict about trailing bytes
    assert len(serialize(W.JointState())) < len(serialize_message(W.JointState()))


@settings(max_examples=40, deadline=None)
@given(names=st.lists(st.text(st.characters(blacklist_categories=("Cs", "Cc")), max_size=6), max_size=4),
       frame=st.text(st.characters(blacklist_categories=("Cs", "Cc")), max_size=9),
       pos=st.lists(st.floats(allow_nan=False), max_size=4), vel=st.lists(st.floats(allow_nan=False), max_size=2))
def test_serialize_is_exact_for_any_joint_state(names, frame, pos, vel):
    msg = W.JointState(name=names, position=pos, velocity=vel)
    msg.header.frame_id = frame
    data = serialize(msg)
    assert deserialize_message(data, W.JointState) == msg
    STORE.deserialize_cdr(data, JS)  # fails on more than 3 trailing bytes


STORE = get_typestore(Stores.ROS2_JAZZY)


def message_times(path):
    return [m.log_time_ns for m in BagReader(path)]


def test_truncated_file_reads_up_to_last_complete_chunk(tmp_path):
    path = tmp_path / "long.mcap"
    with BagWriter(path, chunk_size=4096) as bag:
        for i in range(300):
            bag.write("/race/state", JS, state(i).to_msg(), T0 + i * DT)
    data = path.read_bytes()
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) > 10
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 20)[0]
    cuts = random.Random(0).sample(range(9, len(data)), 40)
    cuts += [8, chunks[0].chunk_start_offset + chunks[0].chunk_length, summary_start - 1, summary_start]
    cut_path = tmp_path / "cut.mcap"
    for cut in cuts:
        cut_path.write_bytes(data[:cut])
        done = [c.message_end_time for c in chunks if c.chunk_start_offset + c.chunk_length <= cut]
        expected = [T0 + i * DT for i in range(300) if done and T0 + i * DT <= max(done)]
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            assert message_times(cut_path) == expected, cut
        truncated = any(issubclass(w.category, BagTruncatedWarning) for w in caught)
        assert truncated == (cut < summary_start), cut
    cut_path.write_bytes(data[: len(data) // 2])
    with pytest.warns(BagTruncatedWarning):
        n = len(message_times(cut_path))
    with pytest.warns(BagTruncatedWarning):
        assert BagReader(cut_path).topics() == {"/race/state": (JS, n)} and 0 < n < 300


def test_bad_files_raise_bag_error(tmp_path, race):
    with pytest.raises(BagError, match="no such"):
        BagReader(tmp_path / "missing.mcap")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(np.random.default_rng(1).bytes(5000))
    with pytest.raises(BagError, match="not an MCAP"):
        BagReader(junk)
    junk.write_bytes(b"")
    with pytest.raises(BagError, match="not an MCAP"):
        BagReader(junk)

    path = tmp_path / "plain.mcap"
    write_race(path, ticks=5, compression="none")
    data = bytearray(path.read_bytes())
    with open(path, "rb") as f:
        first = make_reader(f).get_summary().chunk_indexes[0]
    bad = tmp_path / "bad_chunk.mcap"
    flipped = data.copy()
    flipped[first.chunk_start_offset + first.chunk_length - 3] ^= 0xFF  # inside a message payload
    bad.write_bytes(flipped)
    with pytest.raises(BagError, match="crc"):
        list(BagReader(bad))
    meta_at = data.find(b"serialized_metadata")  # outside chunks: only the data-section CRC sees it
    flipped = data.copy()
    flipped[meta_at + 40] ^= 0x01
    bad.write_bytes(flipped)
    with pytest.raises(BagError, match="data section"):
        list(BagReader(bad))


def test_writer_misuse(tmp_path):
    path = tmp_path / "w.mcap"
    with BagWriter(path) as bag:
        with pytest.raises(BagError, match="not sensor_msgs/msg/Imu"):
            bag.write("/x", "sensor_msgs/msg/Imu", W.JointState(), 0)
        with pytest.raises(BagError, match="to_msg"):
            bag.write("/ego/control", JS, W.Control(0, 0.0, 0.0), 0)
        bag.write("/ego/control", JS, W.Control(0, 0.0, 0.0).to_msg(), 0)
        with pytest.raises(BagError, match="recorded as"):
            bag.write("/ego/control", "std_msgs/msg/String", W.String(), 1)
        with pytest.raises(BagError, match="topic"):
            bag.write("no_slash", JS, W.JointState(), 1)
    with pytest.raises(BagError, match="after close"):
        bag.write("/ego/control", JS, W.JointState(), 2)
    bag.close()  # idempotent
    with pytest.raises(BagError, match="exists"):
        BagWriter(path)
    assert [m.topic for m in BagReader(path)] == ["/ego/control"]


@pytest.mark.parametrize("flush_s, per_chunk", [(1.0, 101), (0.1, 11)])
def test_open_writer_file_is_readable_within_flush_window(tmp_path, flush_s, per_chunk):
    """Without close(), the file on disk already holds every chunk that spans flush_s of log
    time (10 ms ticks: a chunk closes with its (flush_s / 10 ms + 1)-th message)."""
    path = tmp_path / "live.mcap"
    bag = BagWriter(path, chunk_flush_s=flush_s)
    last = 0
    for i in range(350):  # 3.5 s of log time
        last = T0 + i * DT
        bag.write("/ego/control", JS, W.Control(last, 0.0, 0.0).to_msg(), last)
    copy = tmp_path / "snapshot.mcap"
    shutil.copy(path, copy)
    with pytest.warns(BagTruncatedWarning):
        times = message_times(copy)
    assert times == [T0 + i * DT for i in range(350 // per_chunk * per_chunk)]
    assert last - times[-1] <= flush_s * 1e9
    bag.close()
    assert len(message_times(path)) == 350


CHILD = textwrap.dedent("""
    import sys, time
    from nnod_msgs_py.bag import BagWriter
    from nnod_msgs_py.wrappers import Control
    bag = BagWriter(sys.argv[1], chunk_flush_s=1.0)
    i = 0
    while True:
        t = 1_000_000_000 + i * 10_000_000
        bag.write("/ego/control", "sensor_msgs/msg/JointState", Control(t, 0.01 * i, 0.0).to_msg(), t)
        print(i, flush=True)
        i += 1
        time.sleep(0.001)
""")


@pytest.mark.timeout(60)
def test_sigkilled_writer_leaves_readable_file(tmp_path):
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True)
    line = None
    try:
        for line in child.stdout:
            if int(line) >= 320:  # 3.2 s of log time written
                break
        assert line is not None and int(line) >= 320, "writer process died early"
        os.kill(child.pid, signal.SIGKILL)
        rest = child.stdout.read().split()
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == -signal.SIGKILL
    last_written = T0 + int(rest[-1] if rest else line) * DT
    with pytest.warns(BagTruncatedWarning):
        got = [(m.log_time_ns, W.Control.from_msg(m.msg).a) for m in BagReader(path)]
    times = [t for t, _ in got]
    assert times == [T0 + i * DT for i in range(len(times))]  # a clean prefix
    assert last_written - times[-1] <= 1_000_000_000
    assert got[-1][1] == pytest.approx(0.01 * (len(got) - 1))

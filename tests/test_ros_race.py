"""A full ROS race through nnod-race: real nodes in separate processes over real DDS.

A 20 s (sim time) lockstep race, game ego against game rival, run twice with the same seed:
both exit 0 and print the summary, and the two /race/state streams are bit-identical.
"""
from __future__ import annotations

import json
import pathlib
import subprocess
import time
import sys

import numpy as np
import pytest

from rosutil import BIN, Listener, ros_env, run, script, stamp_ns

def _states(listener: Listener) -> dict[int, tuple]:
    """{stamp_ns: (names, positions)} of every /race/state seen; re-sent states must match."""
    out: dict[int, tuple] = {}
    for m in listener.get("/race/state"):
        stamp = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        value = (tuple(m.name), np.asarray(m.position, np.float64).tobytes())
        assert out.setdefault(stamp, value) == value, f"two different states with stamp {stamp}"
    return out


def _race(tmp_path, i: int, extra=()) -> tuple[dict, dict, str]:
    from sensor_msgs.msg import JointState

    from nnod_msgs_py.topics import qos_profile

    qos = qos_profile("race_state")
    qos.depth = 1000  # never drop on the reader side
    with Listener({"/race/state": (JointState, qos)}, name=f"test_race_{i}") as lis:
        cmd = [script("nnod-race"), "--lockstep", "--duration", "20", "--seed", "3",
               "--work-dir", str(tmp_path / f"run{i}"), "--log-dir", str(tmp_path / f"logs{i}"), *extra]
        rc, out = run(cmd, timeout=180, log_dir=tmp_path, name=f"nnod-race-{i}")
        states = _states(lis)
    assert rc == 0, out[-4000:]
    lines = [l for l in out.splitlines() if l.startswith("RESULT ")]
    assert lines, out[-4000:]
    return json.loads(lines[-1][len("RESULT "):]), states, out


def test_lockstep_race_is_deterministic(tmp_path):
    record = (BIN / "nnod-record").exists()  # once the recorder lands, compare the bags too
    results = []
    for i in range(2):
        extra = ["--record", str(tmp_path / f"race{i}.mcap")] if record else []
        results.append(_race(tmp_path, i, extra))
    (s0, st0, out0), (s1, st1, _) = results
    assert "nnod-race result" in out0 and "safe:" in out0 and "end leading distance" in out0
    assert s0["sim_time_s"] == pytest.approx(20.0) and s0["ticks"] == 200
    for key in ("safe", "overtook", "leading_distance_m", "lap_time_s"):
        assert key in s0
    assert s0["rejected_controls"] == {"ego": 0, "rival": 0} and s0["stale_events"] == 0
    # Every tick 0 .. 20 s was seen, and the two runs agree to the bit.
    assert sorted(st0) == [k * 10**8 for k in range(201)]
    assert st0.keys() == st1.keys()
    diff = [k for k in st0 if st0[k] != st1[k]]
    assert not diff, f"{len(diff)} states differ, first at {min(diff) / 1e9} s"
    assert s0["leading_distance_m"] == s1["leading_distance_m"]
    if record:
        # Both bags hold every tick, agree with each other and with the live stream, and an
        # independent reader (rosbags) sees every topic with the expected count and ordered stamps.
        from nnod_msgs_py.bag import BagReader

        bags = []
        for i in range(2):
            by_stamp = {}
            for m in BagReader(tmp_path / f"race{i}.mcap").messages(topics="/race/state"):
                by_stamp[stamp_ns(m.msg)] = np.asarray(m.msg.position).tobytes()
            bags.append(by_stamp)
        assert sorted(bags[0]) == sorted(bags[1]) == [k * 10**8 for k in range(201)], [len(b) for b in bags]
        assert all(bags[0][k] == bags[1][k] == st0[k][1] for k in bags[0])
        _check_bag_with_rosbags(tmp_path / "race0.mcap")
        # Replaying the race bag reproduces the /race/state stream.
        from sensor_msgs.msg import JointState

        from nnod_msgs_py.topics import qos_profile

        qos = qos_profile("race_state")
        qos.depth = 1000
        with Listener({"/race/state": (JointState, qos)}, name="test_replay") as lis:
            rc, out = run([script("nnod-replay"), str(tmp_path / "race0.mcap"), "--rate", "4", "--topics",
                           "/race/state", "/clock", "--wait-for", "/race/state"],
                          timeout=120, log_dir=tmp_path, name="nnod-replay")
            deadline = time.monotonic() + 5
            while len(_states(lis)) < 201 and time.monotonic() < deadline:
                time.sleep(0.05)
            replayed = _states(lis)
        assert rc == 0, out[-3000:]
        assert replayed == st0


def _check_bag_with_rosbags(path):
    from rosbags.highlevel import AnyReader

    expected = {"/clock", "/race/state", "/race/events", "/diagnostics"}
    for car in ("ego", "rival"):
        expected |= {f"/{car}/odom", f"/{car}/control", f"/{car}/opinion", f"/{car}/cost_weights", f"/{car}/plan"}
    with AnyReader([pathlib.Path(path)]) as reader:
        topics = {c.topic for c in reader.connections}
        assert expected <= topics, expected - topics
        stamps, log_times = {}, {}
        for conn, t, raw in reader.messages():
            log_times.setdefault(conn.topic, []).append(t)
            if conn.topic in ("/clock", "/race/state") or conn.topic.endswith(("/control", "/odom", "/opinion")):
                msg = reader.deserialize(raw, conn.msgtype)
                st = msg.clock if conn.topic == "/clock" else msg.header.stamp
                stamps.setdefault(conn.topic, set()).add(st.sec * 10**9 + st.nanosec)
    for topic, ts in log_times.items():
        assert all(a <= b for a, b in zip(ts, ts[1:])), f"{topic}: log times go back"
    for topic, st in stamps.items():  # one message per tick (re-sent duplicates carry the same stamp)
        assert abs(len(st) - 201) <= 1, (topic, len(st))
    for car in ("ego", "rival"):
        assert abs(len(log_times[f"/{car}/plan"]) - 201) <= 1, len(log_times[f"/{car}/plan"])


@pytest.mark.parametrize("name", ["nnod-sim", "nnod-planner", "nnod-race"])
def test_entry_point_help(name):
    out = subprocess.run([script(name), "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith(f"usage: {name}")


def test_planner_refuses_bad_checkpoints(tmp_path):
    out = subprocess.run([script("nnod-planner"), "--agent", "ego", "--policy", "mlp_ig",
                          "--ros-args", "-p", f"checkpoint:={tmp_path}"], capture_output=True, text=True,
                         timeout=120, env=ros_env())
    assert out.returncode == 2, out.stderr[-2000:]
    assert "checkpoint file missing" in out.stderr
    out = subprocess.run([script("nnod-planner"), "--agent", "ego", "--policy", "e2e_bc",
                          "--ros-args", "-p", "checkpoint:=prior"], capture_output=True, text=True,
                         timeout=120, env=ros_env())
    assert out.returncode == 2 and "neural_nod only" in out.stderr


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-v"]))

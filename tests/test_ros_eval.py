"""Learned policies and nnod-eval --ros through real ROS nodes in separate processes over real DDS
(split from test_ros_race.py so that the ROS phase's two workers share its longest tests)."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from rosutil import ros_env, run, script


def test_learned_policies_race_over_ros(tmp_path):
    """The shipped Neural NOD as ego against the shipped E2E-BC rival, as ROS nodes: the race
    runs, and the bag has the ego's opinions and its per-step NOD parameters (finite, labelled)."""
    from rosbags.highlevel import AnyReader

    bag = tmp_path / "learned.mcap"
    cmd = [script("nnod-race"), "--ego", "neural_nod", "--rival", "e2e_bc", "--lockstep", "--duration", "3",
           "--seed", "5", "--record", str(bag), "--work-dir", str(tmp_path / "run"), "--log-dir", str(tmp_path / "logs")]
    rc, out = run(cmd, timeout=400, log_dir=tmp_path, name="nnod-race-learned")
    assert rc == 0, out[-4000:]
    res = json.loads([l for l in out.splitlines() if l.startswith("RESULT ")][-1][len("RESULT "):])
    assert res["ticks"] == 30 and res["stale_events"] == 0
    seen = {}
    with AnyReader([bag]) as reader:
        for conn, _, raw in reader.messages():
            if conn.topic in ("/ego/nod_params", "/ego/opinion", "/rival/control"):
                seen.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    assert {"/ego/nod_params", "/ego/opinion", "/rival/control"} <= seen.keys(), seen.keys()
    nod = seen["/ego/nod_params"]
    assert len(nod) >= 29 and "lam" in nod[0].name and all(np.isfinite(m.position).all() for m in nod)
    lam = [m.position[list(m.name).index("lam")] for m in nod]
    assert len(set(np.round(lam, 9))) > 1, "NOD parameters should follow the state (h_eta)"
    assert list(seen["/ego/opinion"][0].name)[:4] == ["ego/overtake", "ego/follow", "ego/inside", "ego/outside"]


def test_eval_ros_matches_headless(tmp_path):
    """nnod-eval --ros races the same trials through the ROS nodes: the outcomes match the
    batched headless evaluation (lockstep, same starts, weights and speed scales)."""
    common = ["--setting", "id", "--methods", "game", "--trials", "2", "--duration", "4", "--seed", "3",
              "--batch", "2", "--no-progress"]
    reports = {}
    for mode in ("headless", "ros"):
        path = tmp_path / f"{mode}.json"
        cmd = [script("nnod-eval"), *common, "--json", str(path)] + (["--ros"] if mode == "ros" else [])
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=900, env=ros_env())
        assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]
        reports[mode] = json.loads(path.read_text())["methods"]["game"]["trials"]
    for h, r in zip(reports["headless"], reports["ros"]):
        for key in ("safe", "overtook", "collided", "off_track", "overtakes"):
            assert h[key] == r[key], (key, h, r)
        assert abs(h["leading_distance"] - r["leading_distance"]) < 0.05, (h, r)


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-v"]))

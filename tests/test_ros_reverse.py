"""Reverse gear end to end (issue #13, no way forward): real nnod-race nodes over real DDS.

The ego starts at rest on Thunderhill 1 m from the left edge, pointed 1.4 rad at it (creeping
forward would leave the track), the rival 300 m ahead. In a lockstep race the ego planner
asks for reverse gear on /ego/control (the optional `reverse` joint), the sim backs the car
up (negative speed in /race/state), and then the ego drives on, on the track (in ROS the
control answers the previous tick's state, so the manoeuvre takes longer than headless). The recorded
bag, read with rosbags, holds those reverse controls.
"""
from __future__ import annotations

import json
import pathlib

import numpy as np
import yaml

from rosutil import run, script


def test_planner_backs_a_car_facing_the_edge_out_over_ros(tmp_path):
    import jax.numpy as jnp
    from rosbags.highlevel import AnyReader

    from race_sim import track as trk

    track = trk.load_track("thunderhill")
    s = jnp.array([500.0, 800.0])
    e = jnp.array([float(track.w_left[500]) - 1.0, 0.0])
    xy = trk.to_xy(track, s, e)
    psi = trk.lookup(track, s).heading + jnp.array([1.4, 0.0])
    q0 = np.concatenate([np.asarray(xy), np.asarray(psi)[:, None], np.array([[0.0], [10.0]])], 1)
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"/nnod_sim": {"ros__parameters": {
        "initial_state": q0.reshape(-1).tolist()}}}))
    bag = tmp_path / "reverse.mcap"
    cmd = [script("nnod-race"), "--lockstep", "--duration", "15", "--track", "thunderhill",
           "--params", str(params), "--record", str(bag),
           "--work-dir", str(tmp_path / "run"), "--log-dir", str(tmp_path / "logs")]
    rc, out = run(cmd, timeout=300, log_dir=tmp_path, name="nnod-race-reverse")
    assert rc == 0, out[-4000:]
    result = json.loads([l for l in out.splitlines() if l.startswith("RESULT ")][-1][len("RESULT "):])
    assert result["safe"], result

    reverse_controls, v_ego, progress = 0, [], []
    with AnyReader([pathlib.Path(bag)]) as reader:
        for conn, _, raw in reader.messages():
            if conn.topic == "/ego/control":
                msg = reader.deserialize(raw, conn.msgtype)
                if list(msg.name) == ["accel", "steer", "reverse"]:
                    assert list(msg.position)[2] == 1.0 and msg.position[0] <= 0.0
                    reverse_controls += 1
                else:
                    assert list(msg.name) == ["accel", "steer"]
            elif conn.topic == "/race/state":
                msg = reader.deserialize(raw, conn.msgtype)
                vals = dict(zip(msg.name, msg.position))
                v_ego.append(vals["ego/v"])
                progress.append(vals["ego/progress"])
    assert reverse_controls >= 5, reverse_controls
    assert min(v_ego) < -0.1, "the sim never backed the ego up"
    # it drives on: ahead of where it started (past the metres it backed) and at speed
    assert progress[-1] > 0.0 and progress[-1] > min(progress) + 5.0 and v_ego[-1] > 3.0, (progress[-1], v_ego[-1])
    stalls = result.get("planners", {}).get("ego", {}).get("stalls", 0)
    assert stalls > 0, result.get("planners")  # counted on /diagnostics

"""The simulator's endurance respawn and its /race/reset service (a real nnod-sim process).

The sim starts from an explicit `initial_state` with the ego 15 m ahead of the rival and no
planners (both cars brake once the startup timeout has passed, as stale cars do):
1. respawn_rival_ahead: the rival, passed by more than respawn_pass, is respawned respawn_gap
   m ahead of the ego, flagged RESPAWNED in /race/state, and a `respawn` event is published.
2. /race/reset (std_srvs/Trigger) puts every car back on its initial pose and publishes a
   `respawn` event with reason "reset".
"""
from __future__ import annotations

import contextlib

import numpy as np
import yaml

from rosutil import Listener, NodeProcess, script


def test_respawn_and_reset(tmp_path):
    import jax.numpy as jnp
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from nnod_msgs_py.topics import qos_profile, service_name
    from nnod_msgs_py.wrappers import CarStatus, RaceEvent, RaceState
    from race_sim import track as trk
    from race_sim.runner import grid_start

    track = trk.load_track("default")
    q0 = np.asarray(grid_start(track, 200.0, jnp.array([15.0, 0.0]), jnp.zeros(2), jnp.array([14.0, 14.0])))
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"/nnod_sim": {"ros__parameters": {
        "cars": ["ego", "rival"], "track": "default", "lockstep": False, "rate_factor": 2.0,
        "startup_timeout": 1.0, "initial_state": q0.reshape(-1).tolist(), "respawn_rival_ahead": True,
        "respawn_pass": 10.0, "respawn_gap": 30.0, "respawn_speed": 5.0}}}))
    deep = qos_profile("race_state")
    deep.depth = 1000
    topics = {"/race/state": (JointState, deep), "/race/events": (String, qos_profile("events"))}
    with contextlib.ExitStack() as stack:
        lis = stack.enter_context(Listener(topics, name="test_respawn"))
        sim = stack.enter_context(NodeProcess("nnod_sim", [script("nnod-sim"), "--ros-args", "--params-file",
                                                           str(params)], tmp_path))

        def events(reason):
            evs = [RaceEvent.from_msg(m) for m in lis.get("/race/events")]
            return [e for e in evs if e.type == "respawn" and e.detail.get("reason") == reason]

        passed = lis.wait_for(lambda: events("passed"), 120, "a respawn of the passed rival", alive=(sim,))
        assert passed[0].cars == ("rival",)
        # The sim publishes a tick's events before its state, on another topic: the state that
        # flags the respawn may arrive after the event (a race seen once in a plain-clone proof).
        flagged_states = lambda: [s for s in (RaceState.from_msg(m) for m in lis.get("/race/state"))
                                  if int(s.status[1]) & int(CarStatus.RESPAWNED)]
        flagged = lis.wait_for(flagged_states, 10, "a /race/state flagging the respawned rival", alive=(sim,))
        first = RaceState.from_msg(lis.get("/race/state")[0])
        np.testing.assert_allclose(first.x, q0, atol=1e-9)  # the sim started from initial_state
        s_ego, _ = trk.frenet(track, jnp.asarray(flagged[0].x[:, :2]))
        gap = float(trk.wrap_ds(track, s_ego[1] - s_ego[0]))
        assert 25.0 < gap < 35.0, gap  # 30 m ahead of the ego (less what it moved in one tick)
        assert abs(flagged[0].x[1, 3] - 5.0) < 1.0  # at respawn_speed

        client = lis.node.create_client(Trigger, service_name("reset"))
        assert client.wait_for_service(timeout_sec=10.0), "no /race/reset service"
        n_before = len(lis.get("/race/state"))
        fut = client.call_async(Trigger.Request())
        lis.wait_for(fut.done, 10, "the reset service's answer", alive=(sim,))
        assert fut.result().success
        lis.wait_for(lambda: events("reset"), 10, "a respawn event with reason reset", alive=(sim,))
        after = [RaceState.from_msg(m) for m in lis.get("/race/state")[n_before:]]
        back = [s for s in after if np.allclose(s.x[:, :2], q0[:, :2], atol=0.5)]
        assert back, "no /race/state back at the initial poses after the reset"
        assert sim.alive

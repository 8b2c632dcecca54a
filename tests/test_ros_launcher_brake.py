"""nnod-race --on-node-death brake (the default, issue #12): the ego planner is SIGKILLed mid-race
under the launcher; the sim keeps running, the ego makes its minimal-risk stop (brakes to a
standstill inside the track, no collision), the race ends once it has stopped, and the
summary and the exit code (3) say so. No child process is left running. Real processes over
real DDS (this test run's ROS_DOMAIN_ID)."""
from __future__ import annotations

import json

from rosutil import Listener, NodeProcess, assert_exited, kill_launcher_child, script, stamp_ns

STARTUP_S = 200.0


def test_dead_ego_planner_brakes_to_a_safe_stop(tmp_path):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from nnod_msgs_py.topics import qos_profile
    from nnod_msgs_py.wrappers import CarStatus, RaceEvent, RaceState
    from race_sim import track as trk

    deep = qos_profile("race_state")
    deep.depth = 1000
    topics = {"/race/state": (JointState, deep), "/race/events": (String, qos_profile("events"))}
    with Listener(topics, name="test_launcher_brake") as lis, \
            NodeProcess("nnod-race", [script("nnod-race"), "--duration", "0", "--seed", "1",
                                      "--timeout", "600", "--stop-timeout", "60",
                                      "--log-dir", str(tmp_path / "logs")], tmp_path) as race:
        lis.wait_for(lambda: any(stamp_ns(m) >= 2 * 10**9 for m in lis.get("/race/state")), STARTUP_S + 60,
                     "the race to run for 2 s", alive=(race,))
        states = lambda: [RaceState.from_msg(m) for m in lis.get("/race/state")]
        at_kill = states()[-1]
        assert at_kill.x[0, 3] > 3.0, "the ego should be driving when its planner dies"
        pids, rc = kill_launcher_child(race, "ego_planner", 180, 4000)
        out = race.output()
        seen = states()
        events = [RaceEvent.from_msg(m) for m in lis.get("/race/events")]
    assert rc == 3, out[-4000:]
    assert "child ego_planner died" in out and "minimal-risk stop" in out
    result = json.loads(out.split("RESULT ", 1)[1].splitlines()[0])
    assert result["ended"] == "planner_died" and result["dead_nodes"] == ["ego_planner"], result
    stop = result["stopped"]["ego"]
    assert stop["safe"] is True and stop["stopped_s"] > stop["died_s"], stop
    assert "ended early: ego's planner died" in out and "braked to a stop" in out
    # The sim kept running after the death and the ego came to a standstill on the track.
    after = [s for s in seen if s.stamp_ns > at_kill.stamp_ns]
    assert after and after[-1].stamp_ns / 1e9 >= stop["stopped_s"] - 0.2
    final = after[-1]
    assert final.x[0, 3] < 0.05
    assert int(final.status[0]) & int(CarStatus.STALE_CONTROL)
    assert not any(int(s.status[0]) & (int(CarStatus.COLLIDED) | int(CarStatus.OFF_TRACK)) for s in after)
    track = trk.load_track("default")
    tp = trk.lookup(track, final.s[0])
    assert -float(tp.w_right) + 1.0 < final.e[0] < float(tp.w_left) - 1.0, final.e[0]
    assert not [e for e in events if e.type in ("collision", "off_track") and "ego" in e.cars]
    assert [e for e in events if e.type == "stale_control" and e.cars == ("ego",)]
    assert [e for e in events if e.type == "node_died" and e.detail.get("node") == "ego_planner"]
    assert_exited(pids)

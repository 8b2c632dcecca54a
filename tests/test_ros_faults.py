"""Fault injection on a real-time ROS race (sim + two game planners in separate processes).

1. Malformed controls (wrong names, wrong length, NaN, inf, a stamp from the future, empty) on
   /ego/control are rejected, logged and counted in the sim's /diagnostics; nothing crashes.
2. Killing the ego planner mid-race: the sim goes on, reports a stale_control event for the
   ego, and the ego brakes to a stop inside the track while the rival keeps driving.
3. A planner fed NaN and malformed /race/state messages answers each with the bounded
   minimal-risk control and reports the fallback (diagnostics and a planner_fallback event).
"""
from __future__ import annotations

import contextlib
import math
import signal
import time

import pytest
import yaml

from rosutil import Listener, NodeProcess, assert_exited, kill_launcher_child, script, stamp_ns

STARTUP_S = 200.0  # cold JAX caches: the planners compile for up to a minute each on 2 cores


@pytest.fixture(scope="module")
def track():
    from race_sim import track as trk

    return trk.load_track("default")


def test_faults(tmp_path, track):
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from nnod_msgs_py.topics import qos_profile
    from nnod_msgs_py.wrappers import CarStatus, PlannerDiagnostics, RaceEvent, RaceState, stamp_from_ns
    from race_sim import track as trk

    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({
        "/**": {"ros__parameters": {"cars": ["ego", "rival"], "lockstep": False, "track": "default"}},
        "/nnod_sim": {"ros__parameters": {"seed": 3, "duration": 0.0, "control_timeout": 0.5,
                                          "startup_timeout": STARTUP_S}},
    }))
    ros = ["--ros-args", "--params-file", str(params)]
    deep = qos_profile("race_state")
    deep.depth = 1000
    topics = {"/race/state": (JointState, deep), "/race/events": (String, qos_profile("events")),
              "/diagnostics": (DiagnosticArray, deep), "/rival/control": (JointState, deep)}
    with contextlib.ExitStack() as stack:
        lis = stack.enter_context(Listener(topics, name="test_faults"))
        start = lambda name, cmd: stack.enter_context(NodeProcess(name, cmd, tmp_path))
        ego = start("ego_planner", [script("nnod-planner"), "--agent", "ego", *ros])
        sim = start("nnod_sim", [script("nnod-sim"), *ros])
        # The rival's solve is the ego's compiled program: start it once that is in the cache.
        lis.wait_for(lambda: "compiled in" in ego.output(), STARTUP_S, "the ego planner to compile", alive=(ego, sim))
        rival = start("rival_planner", [script("nnod-planner"), "--agent", "rival", *ros])
        procs = (sim, ego, rival)

        def states():
            return [RaceState.from_msg(m) for m in lis.get("/race/state")]

        def latest():
            st = lis.get("/race/state")
            return stamp_ns(st[-1]) if st else -1

        def events(type_):
            out = []
            for m in lis.get("/race/events"):
                e = RaceEvent.from_msg(m)
                if e.type == type_:
                    out.append(e)
            return out

        lis.wait_for(lambda: latest() >= 10**9, STARTUP_S + 30, "the race to run for 1 s", alive=procs)

        # 1. Malformed controls on /ego/control.
        pub = lis.publisher("/ego/control", JointState, qos_profile("control"))
        lis.wait_for(lambda: pub.get_subscription_count() >= 1, 10, "the sim to see our publisher")
        now = latest()
        bad = [(["a", "b"], [0.0, 0.0]), (["accel", "steer"], [0.0, 0.0, 0.0]),
               (["accel", "steer", "x"], [0.0, 0.0, 0.0]), (["accel"], [0.0]), ([], []),
               (["accel", "steer"], [math.nan, 0.0]), (["accel", "steer"], [0.0, math.inf]),
               (["accel", "steer"], [-1e300 * 1e10, 0.0])]
        for names, pos in bad:
            m = JointState(name=names, position=pos)
            m.header.stamp = stamp_from_ns(now)
            pub.publish(m)
        future = JointState(name=["accel", "steer"], position=[10.0, 0.25])
        future.header.stamp = stamp_from_ns(now + 100 * 10**9)
        pub.publish(future)
        n_bad = len(bad) + 1
        lis.wait_for(lambda: int(lis.sim_diagnostics().get("rejected_controls/ego", 0)) >= n_bad, 30,
                     f"{n_bad} rejected controls in the sim's diagnostics", alive=procs)
        assert int(lis.sim_diagnostics()["rejected_controls/rival"]) == 0
        assert all(p.alive for p in procs)
        assert "rejected control" in sim.output()
        assert not events("stale_control"), "a live planner's car went stale"

        # 2. Kill the ego planner.
        t_kill = latest()
        ego.kill(signal.SIGKILL)
        ego.wait(10)
        stale = lis.wait_for(lambda: [e for e in events("stale_control") if e.cars == ("ego",)], 20,
                             "a stale_control event for the ego", alive=(sim, rival))
        assert stale[0].stamp_ns > t_kill

        def stopped():
            after = [s for s in states() if s.stamp_ns > stale[0].stamp_ns]
            return len(after) > 20 and all(s.x[0, 3] < 1e-6 for s in after[-10:])

        lis.wait_for(stopped, 30, "the ego to brake to a stop", alive=(sim, rival))
        final = states()[-1]
        assert final.stamp_ns > stale[0].stamp_ns + 10**9  # the sim goes on
        assert int(final.status[0]) & int(CarStatus.STALE_CONTROL)
        assert not int(final.status[0]) & int(CarStatus.OFF_TRACK)
        tp = trk.lookup(track, final.s[0])
        half_w = 1.0  # the whole car inside: centre at least half a width from the edges
        assert -float(tp.w_right) + half_w < final.e[0] < float(tp.w_left) - half_w, final.e[0]
        assert final.x[1, 3] > 5.0, "the rival keeps racing"
        assert not [e for e in events("off_track") if "ego" in e.cars]
        assert sim.alive and rival.alive

        # 3. NaN and malformed states to the (still running) rival planner: a stamp far ahead, so
        #    that it answers them; then it ignores the sim's (older) states, so this comes last.
        spub = lis.publisher("/race/state", JointState, qos_profile("race_state"))
        lis.wait_for(lambda: spub.get_subscription_count() >= 2, 10, "subscribers of our state publisher")
        t_nan = (latest() // 10**8 + 1000) * 10**8
        m = final.to_msg()
        m.position = [math.nan] * len(m.position)
        m.header.stamp = stamp_from_ns(t_nan)
        broken = JointState(name=["ego/x", "rival/v"], position=[1.0])  # a broken layout
        broken.header.stamp = stamp_from_ns(t_nan + 10**8)
        for t, msg in ((t_nan, m), (t_nan + 10**8, broken)):  # one by one: a planner solves the newest
            # Re-sent every 0.5 s until answered (a re-sent stamp is answered once): after the
            # far-future NaN state the sim's next state reads as a new race, and a state pending
            # in the same drain of the planner's queue is dropped with the old race (seen under
            # load: the broken state went unanswered).
            sent = [-1.0]

            def answered(t=t, msg=msg):
                if time.monotonic() - sent[0] > 0.5:
                    spub.publish(msg)
                    sent[0] = time.monotonic()
                return [c for c in lis.get("/rival/control") if stamp_ns(c) == t]

            ans = lis.wait_for(answered, 20, f"the rival's answer to the state at {t / 1e9} s", alive=(rival,))
            a, delta = ans[0].position
            assert math.isfinite(a) and math.isfinite(delta) and a < 0 and abs(delta) <= 0.25
        diags = lis.wait_for(lambda: [PlannerDiagnostics.from_msg(m, agent="rival") for m in lis.get("/diagnostics")
                                      if any(s.name == "nnod_planner/rival" for s in m.status)
                                      and stamp_ns(m) == t_nan], 10, "the rival's diagnostics")
        assert diags[0].fallback_used
        # The event of the NaN state's cycle (stamped with it): under load the rival may also
        # have fallen back earlier on a missed deadline, a different event.
        fb = lis.wait_for(lambda: [e for e in events("planner_fallback") if e.cars == ("rival",)
                                   and e.stamp_ns == t_nan], 10, "a planner_fallback event for the NaN state")
        assert fb[0].detail["reason"] == "non_finite_state"
        assert rival.alive and sim.alive


def test_launcher_ends_the_race_when_a_child_dies(tmp_path):
    """nnod-race --on-node-death stop: a planner that dies mid-race is named, the rest is shut
    down, exit code 1, and no child process is left running."""
    from sensor_msgs.msg import JointState

    from nnod_msgs_py.topics import qos_profile

    with Listener({"/race/state": (JointState, qos_profile("race_state"))}, name="test_launcher") as lis, \
            NodeProcess("nnod-race", [script("nnod-race"), "--duration", "0", "--seed", "1",
                                      "--on-node-death", "stop",
                                      "--log-dir", str(tmp_path / "logs")], tmp_path) as race:
        lis.wait_for(lambda: any(stamp_ns(m) >= 5 * 10**8 for m in lis.get("/race/state")), STARTUP_S + 30,
                     "the race to run", alive=(race,))
        pids, rc = kill_launcher_child(race, "rival_planner", 60, 3000)
        out = race.output()
    assert rc == 1, out[-3000:]
    assert "child rival_planner died" in out
    assert_exited(pids)

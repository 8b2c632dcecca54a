"""Plausibility gates of the planner node over real DDS (issue #12).

A real nnod-planner process (game policy, lockstep: no deadline) is fed /race/state messages
by this test. Each bad state (the ego or the rival at v = -50 m/s, x = 1e30, the ego 500 m off
the track, psi = inf, a duplicated name, a missing name, a third car) is:
  * answered with a bounded braking control and reported as a fallback with its reason;
  * counted on /diagnostics (rejected.<reason>) and logged by the node;
  * forgotten: the valid states after it get exactly the controls a fresh planner gives them
    (before the gate, one state at v = -50 m/s left a warm start that commanded full throttle).
A new race (sim time going back) starts each case, so the reference is a fresh planner.
"""
from __future__ import annotations

import contextlib
import math

import numpy as np
import pytest

from rosutil import Listener, NodeProcess, script, stamp_ns

STARTUP_S = 200.0
CARS = ("ego", "rival")


@pytest.fixture(scope="module")
def track():
    from race_sim import track as trk

    return trk.load_track("default")


def _states(track, n, s0=400.0):
    """n plausible joint states (RaceState) 2 m apart, ego 15 m behind the rival."""
    from race_sim.runner import grid_start

    out = []
    for k in range(n):
        s = np.array([s0 + 2.0 * k, s0 + 15.0 + 2.0 * k])
        q = np.asarray(grid_start(track, 0.0, s, np.array([0.5, -0.5]), np.array([20.0, 18.0])))
        out.append(q)
    return out


def _msg(stamp_ns, q, track):
    from race_sim import track as trk
    from nnod_msgs_py.wrappers import RaceState

    s, e = (np.asarray(a) for a in trk.frenet(track, np.where(np.isfinite(q[:, :2]), q[:, :2], 0.0)))
    st = RaceState(stamp_ns, CARS, np.where(np.isfinite(q), q, 0.0), s, e, s, np.zeros(2))
    m = st.to_msg()
    m.position = [float(v) for v in np.column_stack([q, s, e, s, np.zeros(2)]).ravel()]
    return m


def _bad_cases(track, q):
    """(name, message builder(stamp) , expected reason)."""
    xy = np.asarray(track.xy)
    far = xy[:, 0].max() + 500.0 + float(max(np.max(track.w_left), np.max(track.w_right)))

    def state(mod):
        def build(stamp):
            b = q.copy()
            mod(b)
            return _msg(stamp, b, track)
        return build

    def names(mod):
        def build(stamp):
            m = _msg(stamp, q, track)
            n, p = list(m.name), list(m.position)
            mod(n, p)
            m.name, m.position = n, p
            return m
        return build

    def set_(i, k, v):
        return lambda b: b.__setitem__((i, k), v)

    return [
        ("ego_v_-50", state(set_(0, 3, -50.0)), "implausible_speed"),
        ("rival_v_-50", state(set_(1, 3, -50.0)), "implausible_speed"),
        ("x_1e30", state(set_(0, 0, 1e30)), "off_map"),
        ("ego_500m_off", state(lambda b: b.__setitem__((0, slice(0, 2)), [far, xy[:, 1].mean()])), "off_map"),
        ("psi_inf", state(set_(1, 2, math.inf)), "non_finite_state"),
        ("duplicated_name", names(lambda n, p: (n.append("ego/v"), p.append(-3.0))), "malformed_state"),
        ("missing_name", names(lambda n, p: (n.pop(3), p.pop(3))), "malformed_state"),
        ("third_car", names(lambda n, p: (n.extend(f"ghost/{f}" for f in ("x", "y", "psi", "v", "s", "e", "progress", "status")),
                                          p.extend([0.0] * 8))), "malformed_state"),
    ]


def test_bad_states_are_rejected_counted_logged_and_forgotten(tmp_path, track):
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    from nnod_msgs_py.topics import qos_profile
    from nnod_msgs_py.wrappers import PlannerDiagnostics

    deep = qos_profile("control")
    deep.depth = 1000
    topics = {"/ego/control": (JointState, deep), "/diagnostics": (DiagnosticArray, deep)}
    ros = ["--ros-args", "-p", "lockstep:=true", "-p", "use_sim_time:=false", "-p", "track:=default"]
    with contextlib.ExitStack() as stack:
        lis = stack.enter_context(Listener(topics, name="test_state_gate"))
        ego = stack.enter_context(NodeProcess("ego_planner", [script("nnod-planner"), "--agent", "ego", *ros],
                                              tmp_path))
        lis.wait_for(lambda: "subscribing to /race/state" in ego.output(), STARTUP_S,
                     "the planner to compile", alive=(ego,))
        pub = lis.publisher("/race/state", JointState, qos_profile("race_state"))
        lis.wait_for(lambda: pub.get_subscription_count() >= 1, 20, "the planner to subscribe", alive=(ego,))

        def answer(msg):
            """Publish one state and wait for the control stamped with it."""
            t = stamp_ns(msg)
            pub.publish(msg)
            got = lis.wait_for(lambda: [c for c in lis.get("/ego/control") if stamp_ns(c) == t], 30,
                               f"the answer to the state at {t / 1e9} s", alive=(ego,))
            return np.array(got[0].position)

        def diag(t):
            return lis.wait_for(lambda: [PlannerDiagnostics.from_msg(m, agent="ego") for m in lis.get("/diagnostics")
                                         if stamp_ns(m) == t], 10, f"diagnostics at {t / 1e9} s")[0]

        qs = _states(track, 8)
        warm, valid = qs[:3], qs[3:]
        # The reference: a fresh planner on the valid states (the first states it ever sees).
        ref = [answer(_msg((5 + k) * 10**8, q, track)) for k, q in enumerate(valid)]
        cases = _bad_cases(track, warm[-1])
        for c, (name, build, reason) in enumerate(cases):
            base = (1000 - 50 * c) * 10**9   # each case a new race: sim time goes back
            for k, q in enumerate(warm):
                u = answer(_msg(base + (1 + k) * 10**8, q, track))
            t_bad = base + 4 * 10**8
            u = answer(build(t_bad))
            d = diag(t_bad)
            assert d.fallback_used, name
            assert np.all(np.isfinite(u)) and u[0] < 0 and abs(u[1]) <= 0.25, (name, u)
            assert d.counts.get(f"rejected.{reason}", 0) >= 1, (name, d.counts)
            after = [answer(_msg(base + (5 + k) * 10**8, q, track)) for k, q in enumerate(valid)]
            np.testing.assert_array_equal(np.array(after), np.array(ref), err_msg=name)
        final = diag(base + 9 * 10**8)
        want = {}
        for _, _, reason in cases:
            want[reason] = want.get(reason, 0) + 1
        for reason, n in want.items():
            assert final.counts[f"rejected.{reason}"] == n, (reason, final.counts)
            assert f"rejected /race/state ({reason})" in ego.output(), reason
        assert final.counts["rejected"] == len(cases)
        n_sent = len(valid) + len(cases) * (len(warm) + 1 + len(valid))
        assert final.counts["received"] == n_sent, final.counts
        assert final.counts["answered"] == n_sent - len(cases), final.counts
        assert ego.alive


def test_diagnostics_counts_round_trip():
    from nnod_msgs_py.wrappers import MessageError, PlannerDiagnostics

    d = PlannerDiagnostics(7, "ego", 1.0, 3, True, False, 0, "game",
                           {"rejected": 2, "rejected.off_map": 2, "received": 9})
    back = PlannerDiagnostics.from_msg(d.to_msg())
    assert back.counts == {"rejected": 2, "rejected.off_map": 2, "received": 9}
    assert PlannerDiagnostics.from_msg(PlannerDiagnostics(7, "ego", 1.0, 3, True, False, 0, "g").to_msg()).counts == {}
    with pytest.raises(MessageError, match="counts"):
        PlannerDiagnostics(7, "ego", 1.0, 3, True, False, 0, "game", {"bad key": 1})
    with pytest.raises(MessageError, match="counts"):
        PlannerDiagnostics(7, "ego", 1.0, 3, True, False, 0, "game", {"rejected": -1})

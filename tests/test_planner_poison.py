"""A physically impossible state must not hijack the planner (issue #12).

Each bad joint state (one car at |v| beyond the limits, a position far off the track map, an
implausible or non-finite heading, x = 1e30, ...) is rejected by the plausibility gate
(`policies.state_gate`) with its own reason and answered with the minimal-risk control, and the
rejection clears the warm start and opinions. Fuzz property: whatever the planner carried
before, for a bad state followed by valid ones, the controls on the valid ones are exactly
those of a fresh planner that never saw the bad state (before the gate, a single state with
v = -50 m/s left a warm start that commanded full throttle for the next 8 states).

Sequences run side by side through jit(vmap(step)) (PlannerCore.batch_fn).
"""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from race_sim import track as trk
from race_sim.runner import grid_start
from race_sim.vehicle import VehicleParams

from nnod_planner.planner_core import PlannerCore
from nnod_planner.planner_step import Memory
from nnod_planner.planner_step import OFF_MAP, PSI_MAX, REASONS, V_TOL

VP = VehicleParams()
CARS = ("ego", "rival")
T = 6
STEPS = 5           # valid states after the bad one
B = 16              # sequences per hypothesis example


@pytest.fixture(scope="module")
def track():
    return trk.load_track("default")


@pytest.fixture(scope="module", params=["game", "neural_nod"])
def planner(request, track):
    core = PlannerCore(track, CARS, "ego", request.param, horizon=T, max_iter=4)
    return core, core.batch_fn()


def valid_run(track, s0, gap, steps=STEPS):
    """Plausible joint states [steps, 2, 4]: two cars on the track, ego behind, moving on."""
    L = float(track.length)
    out = []
    for k in range(steps):
        s = np.mod(s0 + k * 2.0 + np.array([0.0, gap]), L)
        out.append(np.asarray(grid_start(track, 0.0, s, np.array([0.5, -0.5]), np.array([20.0, 18.0]))))
    return np.stack(out)


def _car_off_map(track, q, car, dist):
    """q with `car` moved to a point at least `dist` m from every part of the track surface
    (beyond the bounding box of the centre line grown by the largest half-width)."""
    xy = np.asarray(track.xy)
    w = float(max(np.max(track.w_left), np.max(track.w_right)))
    out = q.copy()
    out[car, 0] = xy[:, 0].max() + w + dist
    out[car, 1] = xy[:, 1].mean()
    return out


def poison(track, q, kind, car, mag):
    """A bad copy of joint state q [2, 4] and the gate's expected reason."""
    out = q.copy()
    if kind == "speed_low":
        out[car, 3] = VP.v_min - V_TOL - mag
        return out, "implausible_speed"
    if kind == "speed_high":
        out[car, 3] = VP.v_max + V_TOL + mag
        return out, "implausible_speed"
    if kind == "off_map":
        return _car_off_map(track, q, car, OFF_MAP + mag), "off_map"
    if kind == "far_x":
        out[car, 0] = 1e30
        return out, "off_map"
    if kind == "heading":
        out[car, 2] = PSI_MAX * (1.0 + mag)
        return out, "implausible_heading"
    if kind == "nan_heading":
        out[car, 2] = np.nan
        return out, "non_finite_state"
    raise AssertionError(kind)


KINDS = ["speed_low", "speed_high", "off_map", "far_x", "heading", "nan_heading"]


def run(batch, core, mem, states):
    """Controls [steps, B, 2], reasons [steps, B] of batched sequences states [steps, B, 2, 4]."""
    us, reasons = [], []
    for q in states:
        u, mem, info = batch(core.track, core.args, mem, q, np.zeros(q.shape[0]))
        us.append(np.asarray(u))
        reasons.append(np.asarray(info.reason))
    return np.stack(us), np.stack(reasons)


def fresh(core, n):
    m = core.init_memory()
    return Memory(np.broadcast_to(np.asarray(m.U), (n,) + m.U.shape).copy(),
                  np.broadcast_to(np.asarray(m.z), (n,) + m.z.shape).copy(), np.ones(n, bool))


def test_the_issue_states_are_rejected(planner, track):
    """v = -50 m/s (ego or rival), x = 1e30, the ego 500 m off the track: each is rejected."""
    core, _ = planner
    q = valid_run(track, 300.0, 15.0, 1)[0]
    cases = [(poison(track, q, "speed_low", 0, 45.0 - V_TOL)[0], "implausible_speed"),
             (poison(track, q, "speed_low", 1, 45.0 - V_TOL)[0], "implausible_speed"),
             (poison(track, q, "far_x", 0, 0)[0], "off_map"),
             (_car_off_map(track, q, 0, 500.0), "off_map")]
    for bad, want in cases:
        core.reset()
        u, info = core.step(q, 0.0)
        assert not info["fallback"], REASONS[int(info["reason"])]
        u, info = core.step(bad, 0.1)
        assert info["fallback"] and REASONS[int(info["reason"])] == want, REASONS[int(info["reason"])]
        assert np.all(np.isfinite(u)) and VP.a_min <= u[0] <= VP.a_max and abs(u[1]) <= VP.delta_max
        assert bool(core.mem.cold), "a rejected state must clear the warm start"


def test_poisoned_state_leaves_no_trace(planner, track):
    core, batch = planner

    @settings(max_examples=8, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(st.lists(st.tuples(st.sampled_from(KINDS), st.integers(0, 1),
                              st.floats(0.01, 1e6), st.floats(0.0, 1.0), st.floats(8.0, 40.0),
                              st.integers(0, 2)), min_size=B, max_size=B))
    def prop(cases):
        seqs, bads, wants, warm = [], [], [], []
        for kind, car, mag, s_frac, gap, prior in cases:
            v = valid_run(track, s_frac * float(track.length), gap, STEPS + 1)
            bad, want = poison(track, v[0], kind, car, mag)
            seqs.append(v[1:])
            bads.append(bad)
            wants.append(REASONS.index(want))
            warm.append(prior)
        seqs = np.stack(seqs, 1)                  # [STEPS, B, 2, 4]
        bads = np.stack(bads)[None]               # [1, B, 2, 4]
        # What the planner carried before the bad state: fresh (0), a warm start from a
        # plausible run (1), or garbage (2).
        mem = fresh(core, B)
        w = np.asarray(warm)
        U = np.asarray(mem.U).copy()
        U[w == 2] = np.random.default_rng(len(cases)).normal(0.0, 30.0, U[w == 2].shape)
        z = np.asarray(mem.z).copy()
        z[w == 2] *= 7.0
        mem = Memory(U, z, w == 0)
        if (w == 1).any():  # advance a warm memory over two valid states
            for q in seqs[:2]:
                _, m2, _ = batch(core.track, core.args, mem, q, np.zeros(B))
                keep = (w == 1)
                mem = Memory(np.where(keep[:, None, None, None], m2.U, mem.U),
                             np.where(keep[:, None, None], m2.z, mem.z), np.where(keep, m2.cold, mem.cold))
        u_bad, r_bad = run(batch, core, mem, bads)
        np.testing.assert_array_equal(r_bad[0], wants)
        # the same compiled step on the memory the bad state left, then on a fresh one
        _, m_after, _ = batch(core.track, core.args, mem, bads[0], np.zeros(B))
        u_after, r_after = run(batch, core, m_after, seqs)
        u_ref, r_ref = run(batch, core, fresh(core, B), seqs)
        assert np.all(r_ref == 0), r_ref
        np.testing.assert_array_equal(u_after, u_ref)

    prop()

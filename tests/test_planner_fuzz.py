"""Fuzz of the planner's per-cycle pure step (planner_core.PlannerCore, no ROS): for random,
extreme and non-finite joint states and warm starts, every control is finite and within the
actuator limits of vehicle.clip_controls (|a| box, |delta| <= delta_max and
|v^2 tan(delta) / L| <= a_lat_max), and the memory carried to the next cycle stays finite.

Over 10^4 states per planner: hypothesis batches (max_examples x BATCH) plus N_BATCH vectorised
states, all through jit(vmap(step)) in batches of BATCH (one compiled program per planner). A small
horizon and few iterations keep it fast.
"""
from __future__ import annotations

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from race_sim import track as trk
from race_sim.vehicle import VehicleParams

from nnod_planner.defaults import PLAN_DT
from nnod_planner.planner_core import PlannerConfigError, PlannerCore, check_policy
from nnod_planner.planner_step import Memory
from nnod_planner.planner_step import V_TOL

VP = VehicleParams()
CARS = ("ego", "rival")
T = max(2, round(0.4 / PLAN_DT))  # plan steps: 0.4 s of plan at the default step (4 at 0.1 s, 2 at 0.2 s)
BATCH = 64
EXAMPLES = 60
N_BATCH = 97 * BATCH  # with EXAMPLES x BATCH = 3840: 10^4 states per planner
SPECIAL = [np.nan, np.inf, -np.inf, 0.0, -0.0, 1e300, -1e300, 1e154, -1e154, 1e9, -1e9, 5e-324,
           -5e-324, 40.0, -40.0, 1e-3, 3.5e3]
ELEMS = st.one_of(st.sampled_from(SPECIAL), st.floats(-5e3, 5e3),
                  st.floats(allow_nan=True, allow_infinity=True, width=64))


@pytest.fixture(scope="module")
def track():
    return trk.load_track("default")


@pytest.fixture(scope="module", params=[0, 1], ids=["ego", "rival"])
def planner(request, track):
    core = PlannerCore(track, CARS, CARS[request.param], "game", horizon=T, max_iter=3)
    return core, core.batch_fn()


def near_track(track, r):
    """Joint states near the track from uniforms r [..., N, 4]: any s, |e| < 10 m, heading
    error within +-1 rad, speed in [-5, 60] m/s (beyond the limits on purpose)."""
    L = float(track.length)
    s, e = r[..., 0] * L, (r[..., 1] - 0.5) * 20.0
    xy = np.asarray(trk.to_xy(track, s, e))
    psi = np.asarray(trk.lookup(track, s).heading) + (r[..., 2] - 0.5) * 2.0
    v = -5.0 + 65.0 * r[..., 3]
    return np.concatenate([xy, psi[..., None], v[..., None]], -1)


def check(core, u, mem, q):
    """Every control finite and within every limit; the next memory finite."""
    u = np.asarray(u)
    assert u.shape == (q.shape[0], 2)
    assert np.all(np.isfinite(u)), q[~np.all(np.isfinite(u), -1)][:3]
    a, d = u[:, 0], u[:, 1]
    assert np.all((a >= VP.a_min) & (a <= VP.a_max)), a[(a < VP.a_min) | (a > VP.a_max)]
    assert np.all(np.abs(d) <= VP.delta_max)
    v = q[:, core.car, 3]
    fin = np.isfinite(v)
    with np.errstate(over="ignore", invalid="ignore"):
        lat = np.where(d == 0.0, 0.0, v**2 * np.tan(d) / VP.wheelbase)
    bad = fin & ~(np.abs(lat) <= VP.a_lat_max * (1 + 1e-9) + 1e-12)
    assert not bad.any(), list(zip(v[bad][:3], d[bad][:3], lat[bad][:3]))
    assert np.all(np.isfinite(np.asarray(mem.U))) and np.all(np.isfinite(np.asarray(mem.z)))


def in_batches(batch, core, U, cold, q, t):
    """batch() over the states in chunks of BATCH (the hypothesis test's compiled shape), the
    outputs concatenated."""
    outs = [batch(core.track, core.args, memories(core, U[k:k + BATCH], cold[k:k + BATCH]), q[k:k + BATCH], t[k:k + BATCH])
            for k in range(0, q.shape[0], BATCH)]
    return jax.tree_util.tree_map(lambda *a: np.concatenate([np.asarray(x) for x in a]), *outs)


def memories(core, U, cold):
    """A batch of Memory from warm starts U [B, T, N, 2] and cold flags [B]."""
    B = U.shape[0]
    z = np.broadcast_to(core.theta, (B,) + core.theta.shape)
    return Memory(U, z, cold)


@st.composite
def batches(draw, track):
    r = draw(hnp.arrays(np.float64, (BATCH, len(CARS), 4), elements=st.floats(0.0, 1.0)))
    corrupt = draw(hnp.arrays(np.bool_, (BATCH, len(CARS), 4), elements=st.booleans()))
    values = draw(hnp.arrays(np.float64, (BATCH, len(CARS), 4), elements=ELEMS))
    keep = draw(hnp.arrays(np.bool_, (BATCH,), elements=st.booleans()))  # some rows untouched
    q = np.where(corrupt & ~keep[:, None, None], values, near_track(track, r))
    U = draw(hnp.arrays(np.float64, (BATCH, T, len(CARS), 2), elements=st.one_of(st.floats(-20, 20), ELEMS)))
    cold = draw(hnp.arrays(np.bool_, (BATCH,), elements=st.booleans()))
    t = draw(hnp.arrays(np.float64, (BATCH,), elements=st.one_of(st.floats(0, 1e4), ELEMS)))
    return q, U, cold, t


def test_fuzz_hypothesis(planner, track):
    core, batch = planner

    @settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(batches(track))
    def prop(data):
        q, U, cold, t = data
        u, mem, info = batch(core.track, core.args, memories(core, U, cold), q, t)
        check(core, u, mem, q)
        # Non-finite own or rival states always fall back to the minimal-risk control.
        assert np.all(np.asarray(info.fallback)[~np.all(np.isfinite(q), axis=(1, 2))])

    prop()


def test_fuzz_vectorised(planner, track):
    core, batch = planner
    rng = np.random.default_rng(2024 + core.car)
    q = near_track(track, rng.uniform(size=(N_BATCH, len(CARS), 4)))
    mask = rng.uniform(size=q.shape) < 0.05
    q = np.where(mask, rng.choice(np.asarray(SPECIAL), size=q.shape), q)
    U = rng.normal(0.0, 5.0, size=(N_BATCH, T, len(CARS), 2))
    U = np.where(rng.uniform(size=U.shape) < 0.02, rng.choice(np.asarray(SPECIAL), size=U.shape), U)
    cold = rng.uniform(size=N_BATCH) < 0.5
    t = rng.uniform(0, 100, size=N_BATCH)
    u, mem, info = in_batches(batch, core, U, cold, q, t)
    check(core, u, mem, q)
    ok = np.all(np.isfinite(q), axis=(1, 2))
    assert np.all(np.asarray(info.fallback)[~ok])
    # Speeds beyond the plausibility gate are rejected (minimal-risk control) ...
    v = np.where(np.isfinite(q[..., 3]), q[..., 3], 0.0)
    plausible = ok & np.all((v >= VP.v_min - V_TOL) & (v <= VP.v_max + V_TOL), axis=1)
    assert np.all(np.asarray(info.fallback)[ok & ~plausible])
    # ... and most plausible states near the track get a real (not fallback) plan.
    assert np.mean(~np.asarray(info.fallback)[plausible]) > 0.5


@pytest.mark.parametrize("plan_dt", [0.1, 0.2])
def test_host_step_sequence(track, plan_dt):
    """The node's host path: a few cycles through good, garbage and good states again (plans of
    0.1 s steps, and of 0.2 s steps replanned every 0.1 s)."""
    core = PlannerCore(track, CARS, "ego", "game", horizon=T, max_iter=3, plan_dt=plan_dt)
    assert core.game.dt == plan_dt
    rng = np.random.default_rng(0)
    good = near_track(track, np.clip(rng.uniform(size=(len(CARS), 4)) * [1, 0.2, 0.2, 0.3] + [0, 0.4, 0.4, 0.3], 0, 1))
    for q in (good, np.full((2, 4), np.nan), good * 1e300, np.where([[1, 1, 1, 1], [0, 1, 1, 1]], good, np.inf), good):
        u, info = core.step(q, 1.0)
        check(core, u[None], core.mem, q[None])
    assert not info["fallback"]


@pytest.mark.parametrize("policy", ["idle", "neural_nod", "mlp_ig", "e2e_bc"])
def test_other_policies_are_bounded(track, policy):
    """Idle and the shipped learned policies: every control finite and within limits."""
    core = PlannerCore(track, CARS, "rival", policy, horizon=T, max_iter=3)
    batch = core.batch_fn()
    rng = np.random.default_rng(1)
    q = near_track(track, rng.uniform(size=(512, 2, 4)))
    q = np.where(rng.uniform(size=q.shape) < 0.1, rng.choice(np.asarray(SPECIAL), size=q.shape), q)
    U = np.zeros((512, T, 2, 2))
    u, mem, _ = batch(core.track, core.args, memories(core, U, np.ones(512, bool)), q, np.zeros(512))
    check(core, u, mem, q)


def test_replay_policy_tracks_and_brakes_outside(track):
    """Replay: inside the recording it steers toward it; outside it brakes."""
    from race_sim.runner import grid_start

    rec_t = np.arange(0, 5.0, 0.1)
    s = 100.0 + 15.0 * rec_t
    xy = np.asarray(trk.to_xy(track, s, np.zeros_like(s)))
    psi = np.asarray(trk.lookup(track, s).heading)
    rec_q = np.concatenate([xy, psi[:, None], np.full((len(s), 1), 15.0)], 1)
    core = PlannerCore(track, CARS, "ego", "replay", horizon=T, replay=(rec_t, rec_q))
    q = np.asarray(grid_start(track, 100.0, np.array([0.0, 30.0]), np.array([1.0, 0.0]), np.array([12.0, 12.0])))
    u, info = core.step(q, 0.0)
    assert u[0] > 0 and u[1] < 0  # below the recorded speed; 1 m left of it: steer right
    u, info = core.step(q, 10.0)
    assert u[0] < 0 and info["fallback"]


def test_policy_errors(track, tmp_path):
    with pytest.raises(PlannerConfigError, match="neural_nod only"):
        check_policy("mlp_ig", "prior")
    with pytest.raises(PlannerConfigError, match="takes no checkpoint"):
        check_policy("game", "/tmp/model")
    with pytest.raises(PlannerConfigError, match="checkpoint file missing"):
        PlannerCore(track, CARS, "ego", "e2e_bc", checkpoint=str(tmp_path))
    with pytest.raises(PlannerConfigError, match="is a mlp_ig checkpoint, not neural_nod"):
        from nnod_planner.learning.learned_policy import default_checkpoint
        PlannerCore(track, CARS, "ego", "neural_nod", checkpoint=str(default_checkpoint("mlp_ig")))
    with pytest.raises(PlannerConfigError):
        check_policy("nonsense")
    for bad in (0.05, 1.5, float("nan")):
        with pytest.raises(PlannerConfigError, match="plan_dt"):
            PlannerCore(track, CARS, "ego", "game", plan_dt=bad)
    for bad in (-1.0, 11.0, float("nan")):
        with pytest.raises(PlannerConfigError, match="contact_guard"):
            PlannerCore(track, CARS, "ego", "game", contact_guard=bad)
    for bad in (-1, 101):
        with pytest.raises(PlannerConfigError, match="stall_stop"):
            PlannerCore(track, CARS, "ego", "game", stall_stop=bad)

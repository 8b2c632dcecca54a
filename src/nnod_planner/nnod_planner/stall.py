"""No silent stalls: a planner that would leave its car standing on a free track moves it.

A receding-horizon game can settle into "stay stopped": from rest, a plan whose first
controls brake (accelerating "later") or whose speed stays near zero is applied one step at
a time and never moves the car; at rest the Gauss-Newton model is degenerate too (the
steering does nothing at zero speed). `check` flags that case: the car is below
STALL_SPEED, its plan does not speed it up in the next step or stays below STALL_SPEED for
the next second, its target speed here is not below 2 STALL_SPEED (a car told to stop may
stop), and no other car is in the way (within BLOCK_AHEAD metres ahead and
BLOCK_LATERAL metres to either side, and either closer than BLOCK_CLOSE or itself slower
than BLOCK_SPEED). The car then gets the creep manoeuvre instead: accelerate at CREEP_ACCEL
and steer by pure pursuit of the racing line LOOKAHEAD metres ahead (within the actuator
limits). Before it is used, the manoeuvre is rolled out for CHECK_STEPS steps; if that
rollout would take the car's centre farther beyond a track edge than it is now (by
EDGE_TOL), there is no way forward at low speed (the car cannot reverse), and the planner
brakes and reports it.
Shapes: q [N, 4] joint physical state, plan [N, T+1, 4], u [2].
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from race_sim import track as trk
from race_sim.vehicle import VehicleParams, clip_controls, step

STALL_SPEED = 1.0  # m/s
PLAN_LOOK = 10  # plan steps (1 s) that must all stay below STALL_SPEED
BLOCK_AHEAD = 25.0  # m
BLOCK_LATERAL = 3.5  # m
BLOCK_CLOSE = 10.0  # m: a car this close ahead blocks whatever its speed
BLOCK_SPEED = 2.0  # m/s: a car farther ahead (within BLOCK_AHEAD) blocks if slower than this
EDGE_TOL = 0.1  # m
CREEP_ACCEL = 2.0  # m/s^2
LOOKAHEAD = 8.0  # m
CHECK_STEPS = 30  # 3 s


def creep_control(track: trk.Track, qc, vp: VehicleParams = VehicleParams()):
    """Creep manoeuvre of one car qc [4]: CREEP_ACCEL and pure pursuit of the racing line
    LOOKAHEAD m ahead. -> u [2] within the actuator limits."""
    s, _ = trk.frenet(track, qc[:2])
    s_t = s + LOOKAHEAD
    goal = trk.to_xy(track, s_t, trk.lookup(track, s_t).e_race)
    d = goal - qc[:2]
    c, sn = jnp.cos(qc[2]), jnp.sin(qc[2])
    lx, ly = c * d[0] + sn * d[1], -sn * d[0] + c * d[1]
    curv = 2.0 * ly / jnp.maximum(lx * lx + ly * ly, 1.0)
    u = jnp.stack([jnp.asarray(CREEP_ACCEL, qc.dtype), jnp.arctan(vp.wheelbase * curv)])
    return clip_controls(qc, u, vp)


def _beyond_edge(track, xy):
    """How far (m) a point is beyond the nearer track edge (<= 0 on the track)."""
    s, e = trk.frenet(track, xy)
    tp = trk.lookup(track, s)
    return jnp.maximum(e - tp.w_left, -tp.w_right - e)


def _creep_stays_on_track(track, qc, dt, vp):
    """Whether the creep manoeuvre never takes the car's centre farther beyond an edge than
    it is now (a car already over an edge may creep back)."""
    start = jnp.maximum(_beyond_edge(track, qc[:2]), 0.0) + EDGE_TOL

    def body(x, _):
        xn = step(x, creep_control(track, x, vp), dt, vp)
        return xn, _beyond_edge(track, xn[:2]) <= start

    _, ok = jax.lax.scan(body, qc, None, length=CHECK_STEPS)
    return jnp.all(ok)


def check(track: trk.Track, q, car, plan, dt: float, vp: VehicleParams = VehicleParams(), v_scale=1.0):
    """Whether car `car` is stalled on a free track (module docstring), whether the creep
    manoeuvre is possible, and its control. v_scale (scalar or [N]) scales the track's v_ref
    into each car's target: a car whose target here is below 2 STALL_SPEED is meant to stop.
    The creep rollout (CHECK_STEPS steps with a Frenet query each) runs only for a stalled car
    (lax.cond: it is off the planner's hot path; under vmap both branches run); can_creep is
    False for a car that is not stalled.
    -> (stalled [], can_creep [], u [2])."""
    qs = jnp.where(jnp.isfinite(q), q, 0.0)
    qc = qs[car]
    s, e = trk.frenet(track, qs[:, :2])
    target = jnp.broadcast_to(jnp.asarray(v_scale, qs.dtype), (q.shape[0],))[car] * trk.lookup(track, s[car]).v_ref
    ahead = trk.wrap_ds(track, s - s[car])
    others = jnp.arange(q.shape[0]) != car
    near = (ahead > -1.0) & (ahead < BLOCK_AHEAD) & (jnp.abs(e - e[car]) < BLOCK_LATERAL)
    in_the_way = (ahead < BLOCK_CLOSE) | (jnp.abs(qs[:, 3]) < BLOCK_SPEED)  # close, or itself slow
    blocked = jnp.any(others & near & in_the_way)
    v_plan = jnp.nan_to_num(plan[car, : PLAN_LOOK + 1, 3], nan=0.0)
    not_going = jnp.all(v_plan < STALL_SPEED) | (v_plan[1] <= qc[3])
    stalled = (jnp.abs(qc[3]) < STALL_SPEED) & not_going & ~blocked & (target > 2 * STALL_SPEED)
    can_creep = jax.lax.cond(stalled, lambda: _creep_stays_on_track(track, qc, dt, vp), lambda: jnp.array(False))
    return stalled, can_creep, creep_control(track, qc, vp)

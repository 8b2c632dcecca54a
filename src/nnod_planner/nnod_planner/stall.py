"""No silent stalls: a planner that would leave its car standing on a free track moves it.

A receding-horizon game can settle into "stay stopped": from rest, a plan whose first
controls brake (accelerating "later") or whose speed stays near zero is applied one step at
a time and never moves the car; at rest the Gauss-Newton model is degenerate too (the
steering does nothing at zero speed). `check` flags that case: the car is below
STALL_SPEED and its plan does not speed it up in the next step or stays below STALL_SPEED for
the next second (or the car is below CREEP_EXIT and its plan has it below STALL_SPEED a second
from now), its target speed here is not below 2 STALL_SPEED (a car told to stop may
stop), and no other car is in the way (within BLOCK_AHEAD metres ahead and
BLOCK_LATERAL metres to either side, and either closer than BLOCK_CLOSE or itself slower
than BLOCK_SPEED). The car then gets the creep manoeuvre instead: accelerate at CREEP_ACCEL
and steer by pure pursuit of the racing line LOOKAHEAD metres ahead (within the actuator
limits). Before it is used, the manoeuvre is rolled out for CHECK_STEPS steps; if that
rollout would take the car's centre farther beyond a track edge than it is now (by
EDGE_TOL), creeping is no way forward. The car then backs up instead: reverse gear (the
explicit request of vehicle.step), backing at up to REVERSE_SPEED with the wheels turned to
the side the car points to (in reverse that swings the nose back along the track); a car
rolling backwards is always in this manoeuvre, so the check decides every tick. Backing is
used if its own REVERSE_STEPS-step rollout stays on the track by the same rule and no car is
within BLOCK_BEHIND metres behind (and BLOCK_LATERAL to either side); every tick the creep is
tried first, so the car backs up only until creeping forward is safe, with BACK_MARGIN to
spare and its heading within ALIGNED of the track's (for a car still rolling backwards). Only
when neither is possible does the planner brake and report `no_way_forward`.
Shapes: q [N, 4] joint physical state, plan [N, T+1, 4], u [2].
"""
from __future__ import annotations

from typing import NamedTuple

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
CREEP_EXIT = 3.0  # m/s: below it, a plan that has the car below STALL_SPEED PLAN_LOOK steps on is a stall
LOOKAHEAD = 8.0  # m
CHECK_STEPS = 30  # 3 s
REVERSE_SPEED = 1.5  # m/s backing speed
REVERSE_ACCEL = 1.0  # m/s^2
REVERSE_STEPS = 15  # 1.5 s rollout of the backing manoeuvre
BLOCK_BEHIND = 10.0  # m: a car this close behind forbids backing
STEER_GAIN = 0.2  # rad of heading error at which backing uses full lock
BACK_MARGIN = 0.5  # m: hysteresis from backing to creeping (see `check`)
ALIGNED = 0.5  # rad: a backing car backs on until its heading is this close to the track's


class Recovery(NamedTuple):
    """`check`'s verdict for one car (each []): stalled on a free track; creeping forward is
    safe (u_creep); else backing up is safe (u_reverse, in reverse gear)."""

    stalled: jax.Array
    can_creep: jax.Array
    can_reverse: jax.Array
    u_creep: jax.Array  # [2]
    u_reverse: jax.Array  # [2]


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


def reverse_control(track: trk.Track, qc, dt: float, vp: VehicleParams = VehicleParams()):
    """Backing manoeuvre of one car qc [4] (to be applied in reverse gear): accelerate
    backwards at REVERSE_ACCEL up to REVERSE_SPEED, steering to the side the car points to
    (relative to the centre line), full lock at STEER_GAIN rad of heading error. -> u [2]
    within the actuator limits."""
    _, _, dpsi = trk.frenet_pose(track, qc[:2], qc[2])
    a = jnp.maximum(-REVERSE_ACCEL, (-REVERSE_SPEED - qc[3]) / dt)
    delta = vp.delta_max * jnp.clip(dpsi / STEER_GAIN, -1.0, 1.0)
    return clip_controls(qc, jnp.stack([a.astype(qc.dtype), delta]), vp)


def _beyond_edge(track, xy):
    """How far (m) a point is beyond the nearer track edge (<= 0 on the track)."""
    s, e = trk.frenet(track, xy)
    tp = trk.lookup(track, s)
    return jnp.maximum(e - tp.w_left, -tp.w_right - e)


def _stays_on_track(track, qc, dt, vp, control, steps, reverse, margin=0.0):
    """Whether `control(x)` applied for `steps` steps (in reverse gear if `reverse`) never
    takes the car's centre farther beyond an edge than it is now, less `margin` m (a car
    already over an edge may come back)."""
    start = jnp.maximum(_beyond_edge(track, qc[:2]), 0.0) + EDGE_TOL - margin

    def body(x, _):
        xn = step(x, control(x), dt, vp, reverse=jnp.asarray(reverse))
        return xn, _beyond_edge(track, xn[:2]) <= start

    _, ok = jax.lax.scan(body, qc, None, length=steps)
    return jnp.all(ok)


def check(track: trk.Track, q, car, plan, dt: float, vp: VehicleParams = VehicleParams(),
          v_scale=1.0) -> Recovery:
    """Whether car `car` is stalled on a free track (module docstring), and whether creeping
    forward or else backing up gets it going, with their controls. v_scale (scalar or [N])
    scales the track's v_ref into each car's target: a car whose target here is below
    2 STALL_SPEED is meant to stop. The rollouts (a Frenet query per step) run only for a
    stalled car (lax.cond: off the planner's hot path; under vmap both branches run);
    can_creep and can_reverse are False for a car that is not stalled."""
    qs = jnp.where(jnp.isfinite(q), q, 0.0)
    qc = qs[car]
    s, e = trk.frenet(track, qs[:, :2])
    target = jnp.broadcast_to(jnp.asarray(v_scale, qs.dtype), (q.shape[0],))[car] * trk.lookup(track, s[car]).v_ref
    ahead = trk.wrap_ds(track, s - s[car])
    others = jnp.arange(q.shape[0]) != car
    near = (ahead > -1.0) & (ahead < BLOCK_AHEAD) & (jnp.abs(e - e[car]) < BLOCK_LATERAL)
    in_the_way = (ahead < BLOCK_CLOSE) | (jnp.abs(qs[:, 3]) < BLOCK_SPEED)  # close, or itself slow
    blocked = jnp.any(others & near & in_the_way)
    behind = others & (ahead < 1.0) & (ahead > -BLOCK_BEHIND) & (jnp.abs(e - e[car]) < BLOCK_LATERAL)
    v_plan = jnp.nan_to_num(plan[car, : PLAN_LOOK + 1, 3], nan=0.0)
    not_going = jnp.all(v_plan < STALL_SPEED) | (v_plan[1] <= qc[3])
    # A car still crawling (below CREEP_EXIT) whose plan has it stopped a second on is stalling too:
    # without this the creep would hand over at STALL_SPEED to a plan that brakes it again. A
    # car rolling backwards is always in the manoeuvre (only the manoeuvre reverses).
    stopping = (jnp.abs(qc[3]) < CREEP_EXIT) & (v_plan[PLAN_LOOK] < STALL_SPEED)
    backing = qc[3] < 0.0
    stalled = (((jnp.abs(qc[3]) < STALL_SPEED) & not_going) | stopping | backing) & ~blocked \
        & (target > 2 * STALL_SPEED)

    def rollouts():
        # A car that is backing up goes on backing until creeping keeps BACK_MARGIN clear of the
        # edge and its heading is within ALIGNED of the track's (or backing is no longer safe):
        # without that hysteresis it flips between the two at the boundary, or creeps off at an
        # angle the game cannot turn out of.
        margin = jnp.where(backing, BACK_MARGIN, 0.0)
        creep = _stays_on_track(track, qc, dt, vp, lambda x: creep_control(track, x, vp), CHECK_STEPS, False, margin)
        back = _stays_on_track(track, qc, dt, vp, lambda x: reverse_control(track, x, dt, vp), REVERSE_STEPS, True)
        back = back & ~jnp.any(behind)
        _, _, dpsi = trk.frenet_pose(track, qc[:2], qc[2])
        creep = creep & ~(backing & back & (jnp.abs(dpsi) > ALIGNED))
        return creep, back & ~creep

    no = jnp.array(False)
    can_creep, can_reverse = jax.lax.cond(stalled, rollouts, lambda: (no, no))
    return Recovery(stalled, can_creep, can_reverse, creep_control(track, qc, vp), reverse_control(track, qc, dt, vp))

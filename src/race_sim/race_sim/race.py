"""Race bookkeeping for N cars on a track: one pure step, vmappable over many races.

RaceState (all arrays; car 0 is the ego):
  q [N, 4]        physical states (x, y, psi, v)
  progress [N]    arc length driven since the start (m, laps included)
  s [N]           arc length on the centre line (m, in [0, length))
  collided [N]    bool, ever in a footprint overlap with another car
  off_track [N]   bool, ever completely off the track (no wheel inside the limits)
  overtakes [N]   int, times the ego passed this car (ego's own entry is 0)
  t [] int        tick count
The track position of a car is s_init + progress (s_init: `start_positions`, each car within half
a lap of the ego); "ahead" compares those.
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import track as trk
from .bookkeeping import lap_fraction, rising  # noqa: F401 - re-exported (race_sim.race's bookkeeping API)
from .vehicle import VehicleParams, clip_controls, footprint, footprints_overlap, step

BRAKE = -6.0  # m/s^2 of the minimal-risk manoeuvre


@trk.host_jit(static_argnames=("vp",))
def minimal_risk_control(track: trk.Track, q: jax.Array, vp: VehicleParams = VehicleParams()) -> jax.Array:
    """Brake and hold the lane: steer along the centre line's curvature, correcting the heading
    error. q [4] (non-finite entries tolerated) -> u [2] within every limit."""
    qf = jnp.where(jnp.isfinite(q), q, 0.0)
    s, e, dpsi = trk.frenet_pose(track, qf[:2], qf[2])
    kappa = trk.lookup(track, s).kappa
    delta = jnp.arctan(vp.wheelbase * kappa) - 0.5 * dpsi
    return clip_controls(qf, jnp.stack([jnp.asarray(BRAKE, q.dtype), delta]), vp)


class RaceState(NamedTuple):
    q: jax.Array
    progress: jax.Array
    s: jax.Array
    s_init: jax.Array
    collided: jax.Array
    off_track: jax.Array
    overtakes: jax.Array
    t: jax.Array

    @property
    def position(self):
        """Track position s_init + progress [N] (m)."""
        return self.s_init + self.progress


class StepEvents(NamedTuple):
    """What happened in one step (each [N] bool unless noted)."""

    collision: jax.Array  # in overlap now
    off_track: jax.Array  # completely off now
    overtake: jax.Array  # the ego just passed this car
    lap: jax.Array  # crossed the start/finish line forwards


def start_positions(s, length):
    """Track positions at a race's start of cars at arc lengths s [..., N] (m, in [0, length)):
    each car within half a lap of the ego (car 0), so that a start across the start/finish
    line keeps who is ahead (a rival 30 m ahead of an ego at s = length - 1e-9 is at
    length + 30 m, not at 30 m). Equal to s, bit for bit, where no car is more than half a lap
    from the ego. Works on numpy and JAX arrays."""
    d = s - s[..., :1]
    half = 0.5 * length
    return s + length * ((d < -half) * 1.0 - (d > half) * 1.0)


@trk.host_jit
def init_race(track: trk.Track, q0: jax.Array) -> RaceState:
    """Race state at t = 0 from physical states q0 [N, 4]; track positions from
    `start_positions`."""
    s, _ = trk.frenet(track, q0[:, :2])
    N = q0.shape[0]
    z = jnp.zeros((N,), bool)
    return RaceState(q0, jnp.zeros((N,), q0.dtype), s, start_positions(s, track.length), z, z,
                     jnp.zeros((N,), jnp.int32), jnp.array(0))


def wheels_outside(track: trk.Track, q: jax.Array, vp: VehicleParams = VehicleParams()) -> jax.Array:
    """Whether each of a car's four corners is beyond the track limits. q [..., 4] -> [..., 4]."""
    corners = footprint(q, vp)
    s, e = trk.frenet(track, corners)
    tp = trk.lookup(track, s)
    return (e > tp.w_left) | (e < -tp.w_right)


def collisions(q: jax.Array, vp: VehicleParams = VehicleParams()) -> jax.Array:
    """[N] bool: car overlaps any other car. q [N, 4]."""
    N = q.shape[0]
    qa = jnp.broadcast_to(q[:, None], (N, N, 4))
    qb = jnp.broadcast_to(q[None, :], (N, N, 4))
    ov = footprints_overlap(qa, qb, vp) & ~jnp.eye(N, dtype=bool)
    return ov.any(1)


def race_step(track: trk.Track, state: RaceState, u: jax.Array, dt: float,
              vp: VehicleParams = VehicleParams(), reverse: jax.Array | None = None):
    """Advance every car by one step with controls u [N, 2] (clipped to the actuator limits),
    the cars whose reverse [N] is set in reverse gear (vehicle.step). Returns (new RaceState,
    StepEvents)."""
    u = clip_controls(state.q, u, vp)
    q = step(state.q, u, dt, vp, reverse=reverse)
    s, _ = trk.frenet(track, q[:, :2])
    ds = trk.wrap_ds(track, s - state.s)
    progress = state.progress + ds
    lap = (s < 0.25 * track.length) & (state.s > 0.75 * track.length)
    pos_old = state.s_init + state.progress
    pos = state.s_init + progress
    ahead_old = pos_old[0] > pos_old
    ahead = pos[0] > pos
    overtake = ahead & ~ahead_old & (jnp.arange(q.shape[0]) > 0)
    coll = collisions(q, vp)
    off = wheels_outside(track, q, vp).all(-1)
    new = RaceState(q, progress, s, state.s_init, state.collided | coll, state.off_track | off,
                    state.overtakes + overtake.astype(jnp.int32), state.t + 1)
    return new, StepEvents(coll, off, overtake, lap)


def drive(track: trk.Track, state: RaceState, u: jax.Array, dt: float, vp: VehicleParams = VehicleParams(),
          brake: jax.Array | None = None, reverse: jax.Array | None = None):
    """One race step as the runner and the sim take it: controls u [N, 2], the cars whose
    reverse [N] is set in reverse gear; the cars whose brake [N] is set use the minimal-risk
    control instead (forward gear). Returns (new RaceState, StepEvents, the applied controls
    [N, 2], clipped to the actuator limits)."""
    if brake is not None:
        u_mrc = jax.vmap(functools.partial(minimal_risk_control, vp=vp), in_axes=(None, 0))(track, state.q)
        u = jnp.where(brake[:, None], u_mrc, u.astype(state.q.dtype))
        if reverse is not None:
            reverse = reverse & ~brake
    new, ev = race_step(track, state, u, dt, vp, reverse)
    return new, ev, clip_controls(state.q, u, vp)


class RaceOutcome(NamedTuple):
    """The paper's per-race outcomes (for the ego against rival 1, and any rival)."""

    safe: jax.Array  # [] bool: the ego never collided and never left the track
    overtook: jax.Array  # [] bool: safe, started behind rival 1 and leads it at the end
    leading_distance: jax.Array  # [] m: ego minus rival-1 track position at the end
    collided: jax.Array  # [] bool
    off_track: jax.Array  # [] bool
    overtakes: jax.Array  # [] int: passes of any rival


def outcome(first: RaceState, last: RaceState) -> RaceOutcome:
    """Outcomes of a race from its first and last states (definitions of the paper's SR, OR,
    AELD: an overtake counts when the ego, behind at the start, leads at the end, safely)."""
    safe = ~(last.collided[0] | last.off_track[0])
    lead_end = last.position[0] - last.position[1]
    behind_start = first.position[0] < first.position[1]
    return RaceOutcome(safe, safe & behind_start & (lead_end > 0), lead_end, last.collided[0],
                       last.off_track[0], last.overtakes[1:].sum())


# ------------------------------------------------------------------ respawn
# One source for where a passed rival respawns (the sim node, the endurance lap); the host-side
# bookkeeping (event edges, laps, lap time) is race_sim.bookkeeping.


@trk.host_jit
def place(track: trk.Track, s, e, v) -> jax.Array:
    """Cars at arc lengths s [n] (m, in [0, length)), lateral offsets e [n] (m, left +) and
    speeds v [n] (m/s), heading along the centre line. -> q [n, 4]."""
    xy = trk.to_xy(track, s, jnp.asarray(e))
    psi = trk.lookup(track, s).heading
    return jnp.concatenate([xy, psi[:, None], jnp.asarray(v)[:, None]], 1)


def respawn(track: trk.Track, state: RaceState, j, pos, speed) -> RaceState:
    """Car j placed at track position pos (m) on its racing line, heading along the centre
    line, at speed (m/s; < 0 keeps its speed). The same car, relocated: its bookkeeping stays
    continuous (position = pos, i.e. progress = pos - s_init; its overtake count is kept, so a
    race's overtakes count every pass), s is the frenet arc length of the new pose (as
    race_step computes it), and its collided / off-track flags are cleared."""
    s = jnp.mod(pos, track.length)
    e = trk.lookup(track, s).e_race
    v = jnp.where(speed < 0, state.q[j, 3], speed)
    qj = place(track, s[None], e[None], v[None])[0].astype(state.q.dtype)
    s_new, _ = trk.frenet(track, qj[None, :2])
    return state._replace(
        q=state.q.at[j].set(qj), s=state.s.at[j].set(s_new[0]),
        progress=state.progress.at[j].set(pos - state.s_init[j]),
        collided=state.collided.at[j].set(False), off_track=state.off_track.at[j].set(False))


def respawn_passed(track: trk.Track, state: RaceState, margin, gap, speed):
    """The endurance rule: every rival the ego leads by more than `margin` m respawns `gap` m
    ahead of the ego (`respawn`, at `speed`). Returns (state, respawned [N] bool)."""
    pos = state.position
    passed = (pos[0] - pos > margin) & (jnp.arange(pos.shape[0]) > 0)
    for j in range(1, pos.shape[0]):
        moved = respawn(track, state, j, pos[0] + gap, speed)
        state = jax.tree_util.tree_map(lambda a, b: jnp.where(passed[j], a, b), moved, state)
    return state, passed

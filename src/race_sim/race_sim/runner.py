"""Headless races: N cars with pure-JAX policies on one track, one `lax.scan` over ticks.

A policy is a pair of pure functions (vmappable over races):
  init(q0 [N, 4], track) -> memory             (any pytree, e.g. a warm-start plan)
  act(memory, state: RaceState, track) -> (u [2] this car's control, memory)
`run_race` is jitted with the policies static; vmap it over (q0, ...) for batched races.
"""
from __future__ import annotations

import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from . import track as trk
from .race import RaceOutcome, RaceState, StepEvents, init_race, outcome, race_step
from .vehicle import VehicleParams, clip_controls


class Policy(NamedTuple):
    init: Callable
    act: Callable


class RaceResult(NamedTuple):
    q: jax.Array  # [steps+1, N, 4] trajectories
    u: jax.Array  # [steps, N, 2] applied (clipped) controls
    position: jax.Array  # [steps+1, N] track positions s_init + progress (m)
    events: StepEvents  # each field [steps, N]
    outcome: RaceOutcome
    final: RaceState


@functools.partial(jax.jit, static_argnames=("policies", "steps", "dt", "vp"))
def run_race(track: trk.Track, q0: jax.Array, policies: tuple, steps: int, dt: float = 0.1,
             vp: VehicleParams = VehicleParams()) -> RaceResult:
    """Race N = len(policies) cars from q0 [N, 4] for `steps` ticks of dt seconds.
    Controls are clipped to the actuator limits before they act."""
    first = init_race(track, q0)
    mems = tuple(p.init(q0, track) for p in policies)

    def tick(carry, _):
        state, mems = carry
        outs = [p.act(m, state, track) for p, m in zip(policies, mems)]
        u = jnp.stack([o[0] for o in outs])
        new, ev = race_step(track, state, u, dt, vp)
        return (new, tuple(o[1] for o in outs)), (new.q, clip_controls(state.q, u, vp), new.position, ev)

    (last, _), (q, u, pos, ev) = jax.lax.scan(tick, (first, mems), None, length=steps)
    q = jnp.concatenate([q0[None], q], 0)
    pos = jnp.concatenate([first.position[None], pos], 0)
    return RaceResult(q, u, pos, ev, outcome(first, last), last)


def grid_start(track: trk.Track, s_ego, gaps, offsets, speeds) -> jax.Array:
    """Cars placed on the track: the ego at arc length s_ego (m), car k at s_ego + gaps[k]
    (gaps [N], gaps[0] = 0), lateral offsets [N] (m, left +), speeds [N] (m/s), heading along
    the centre line. -> q0 [N, 4]."""
    s = jnp.mod(s_ego + jnp.asarray(gaps), track.length)
    xy = trk.to_xy(track, s, jnp.asarray(offsets))
    psi = trk.lookup(track, s).heading
    return jnp.concatenate([xy, psi[:, None], jnp.asarray(speeds)[:, None]], 1)


def random_start(key, track: trk.Track, n_cars: int = 2, gap=(8.0, 20.0), offset=3.0,
                 speed=(12.0, 18.0)) -> jax.Array:
    """A randomised start: the ego anywhere on the lap, each rival ahead of the car before it by
    U[gap] m, lateral offsets U[-offset, offset] m (within the track), speeds U[speed] m/s.
    -> q0 [N, 4]."""
    k1, k2, k3, k4 = jax.random.split(key, 4)
    s_ego = jax.random.uniform(k1, (), minval=0.0, maxval=track.length)
    gaps = jnp.concatenate([jnp.zeros(1), jnp.cumsum(jax.random.uniform(k2, (n_cars - 1,), minval=gap[0], maxval=gap[1]))])
    s = jnp.mod(s_ego + gaps, track.length)
    tp = trk.lookup(track, s)
    lim_l = jnp.maximum(jnp.minimum(offset, tp.w_left - 2.0), 0.0)
    lim_r = jnp.maximum(jnp.minimum(offset, tp.w_right - 2.0), 0.0)
    e = -lim_r + (lim_l + lim_r) * jax.random.uniform(k3, (n_cars,))
    v = jax.random.uniform(k4, (n_cars,), minval=speed[0], maxval=speed[1])
    return grid_start(track, s_ego, gaps, e, v)

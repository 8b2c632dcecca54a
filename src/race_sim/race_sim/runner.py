"""Headless races: N cars with pure-JAX policies on one track, one `lax.scan` over ticks.

A policy (after optax's `init` / `update`) is a pair of pure functions, vmappable over races:
  init(params, q0 [N, 4], track) -> memory            any pytree, e.g. a warm-start plan
  act(params, memory, state: RaceState, track) -> (u, memory, info)
u is the control [2] of the policy's car, or [k, 2] of a block of k consecutive cars (a joint
planner such as the data-collection expert), or a `Command` (that control and a reverse-gear
request, vehicle.step); info is any pytree (e.g. a planner's StepInfo),
kept every tick. `params` are traced data (weights, network parameters, recordings); a policy
may also close over constants. `run_race` is the one race loop: evaluation, data collection,
figures, the indecision study and the endurance lap all call it; it is jitted with the policies
static, and vmaps over (q0, params) for batched races.
"""
from __future__ import annotations

import functools
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from . import track as trk
from .race import RaceOutcome, RaceState, StepEvents, drive, init_race, outcome, place
from .timing import DT
from .vehicle import VehicleParams


class Command(NamedTuple):
    """A control with an explicit reverse-gear request (vehicle.step): u [2] or [k, 2], reverse
    [] or [k] bool. A policy that returns a bare control drives in forward gear."""

    u: jax.Array
    reverse: jax.Array


def _command(out) -> tuple[jax.Array, jax.Array]:
    """(u [k, 2], reverse [k]) of a policy's control output (bare or a Command)."""
    if isinstance(out, Command):
        u = jnp.reshape(out.u, (-1, 2))
        return u, jnp.broadcast_to(jnp.asarray(out.reverse, bool).reshape(-1), (u.shape[0],))
    u = jnp.reshape(out, (-1, 2))
    return u, jnp.zeros((u.shape[0],), bool)


class Policy(NamedTuple):
    init: Callable  # (params, q0 [N, 4], track) -> memory
    act: Callable  # (params, memory, state: RaceState, track) -> (u [2] or [k, 2], memory, info)


class RaceResult(NamedTuple):
    q: jax.Array  # [steps+1, N, 4] trajectories
    u: jax.Array  # [steps, N, 2] applied (clipped) controls
    position: jax.Array  # [steps+1, N] track positions s_init + progress (m)
    events: StepEvents  # each field [steps, N]
    outcome: RaceOutcome
    final: RaceState
    states: RaceState = None  # each field with a leading [steps+1] axis (the first state included)
    info: Any = None  # tuple, per policy: its info with a leading [steps] axis
    memory: Any = None  # tuple, per policy: its memory after the last tick
    resets: jax.Array = None  # [steps, len(policies)] bool: the policy restarted after this tick (`between`)
    reverse: jax.Array = None  # [steps, N] bool: the car drove in reverse gear this tick


def closed(policy: Policy, params=None) -> Policy:
    """`policy` with its params fixed to `params`: the result ignores the params it is given
    (a car whose policy takes none in a race whose params are traced per car)."""
    return Policy(lambda _, q0, track: policy.init(params, q0, track),
                  lambda _, mem, state, track: policy.act(params, mem, state, track))


def idle_params(policies: tuple) -> tuple:
    """params for policies that read none (one None per policy)."""
    return (None,) * len(policies)


@functools.partial(jax.jit, static_argnames=("policies", "steps", "dt", "vp", "between"))
def run_race(track: trk.Track, q0: jax.Array, policies: tuple, steps: int, dt: float = DT,
             vp: VehicleParams = VehicleParams(), params: tuple | None = None, start: RaceState | None = None,
             memory: tuple | None = None, between: Callable | None = None) -> RaceResult:
    """Race the cars from q0 [N, 4] for `steps` ticks of dt seconds; policies[i] drives the
    next car (or block of cars) in order, with params[i] (None: a None each).

    Controls are clipped to the actuator limits before they act. `start` (a RaceState) and
    `memory` (the policies' memories, e.g. `RaceResult.memory` of an earlier call) continue a
    race instead of starting one from q0 (whose `first` state the outcome then compares with
    is `start`). `between(track, state) -> (state, reset [len(policies)] bool)` runs after every
    race step (e.g. `race.respawn_passed`); a policy whose reset is set starts again from its
    `init` on the new state."""
    params = idle_params(policies) if params is None else tuple(params)
    first = init_race(track, q0) if start is None else start
    mems = tuple(p.init(a, first.q, track) for p, a in zip(policies, params)) if memory is None else tuple(memory)

    def tick(carry, _):
        state, mems = carry
        outs = [p.act(a, m, state, track) for p, a, m in zip(policies, params, mems)]
        cmds = [_command(o[0]) for o in outs]
        u = jnp.concatenate([c[0] for c in cmds])
        rev = jnp.concatenate([c[1] for c in cmds])
        new, ev, applied = drive(track, state, u, dt, vp, reverse=rev)
        mems = tuple(o[1] for o in outs)
        reset = jnp.zeros(len(policies), bool)
        if between is not None:
            new, reset = between(track, new)
            mems = tuple(jax.tree_util.tree_map(lambda a, b: jnp.where(reset[i], a, b),
                                                p.init(a_, new.q, track), m)
                         for i, (p, a_, m) in enumerate(zip(policies, params, mems)))
        rec = (new, applied, ev, tuple(o[2] for o in outs), reset, rev)
        return (new, mems), rec

    (last, mems), (states, u, ev, info, resets, rev) = jax.lax.scan(tick, (first, mems), None, length=steps)
    states = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b], 0), first, states)
    return RaceResult(states.q, u, states.position, ev, outcome(first, last), last, states, info, mems, resets,
                      rev)


@trk.host_jit
def grid_start(track: trk.Track, s_ego, gaps, offsets, speeds) -> jax.Array:
    """Cars placed on the track: the ego at arc length s_ego (m), car k at s_ego + gaps[k]
    (gaps [N], gaps[0] = 0), lateral offsets [N] (m, left +), speeds [N] (m/s), heading along
    the centre line. -> q0 [N, 4]."""
    return place(track, jnp.mod(s_ego + jnp.asarray(gaps), track.length), offsets, speeds)


@trk.host_jit(static_argnames=("n_cars", "gap", "offset", "speed"))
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

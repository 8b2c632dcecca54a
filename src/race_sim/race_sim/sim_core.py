"""The simulator's core, ROS-free: its start poses and its jitted functions at sim_hz.

Import it after race_sim.jax_setup.configure_jax: it imports JAX.
"""
from __future__ import annotations

from typing import Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from . import track as trk
from .race import drive, init_race, outcome, respawn_passed
from .runner import grid_start, random_start


class SimCore(NamedTuple):
    """Jitted pure functions of the sim (numpy states in and out, one signature each)."""

    init: Callable  # (track, q0 [N, 4]) -> RaceState
    step: Callable  # (track, state, u [N, 2], brake [N] bool, reverse [N] bool) -> (state', StepEvents, e [N], u_applied [N, 2])
    respawn: Callable  # (track, state, margin, gap, speed) -> (state, respawned [N]): race.respawn_passed
    lateral: Callable  # (track, q [N, 4]) -> e [N], lateral offsets (m)
    outcome: Callable  # (first, last) -> race.RaceOutcome


def make_core(sim_hz: int) -> SimCore:
    """The sim's core at sim_hz: `step` is `race.drive` over 1 / sim_hz s (braking cars use the
    minimal-risk control; cars with reverse set are in reverse gear) plus the new lateral offsets."""
    dt = 1.0 / sim_hz

    @jax.jit
    def step(track, state, u, brake, reverse):
        new, ev, applied = drive(track, state, u, dt, brake=brake, reverse=reverse)
        _, e = trk.frenet(track, new.q[:, :2])
        return new, ev, e, applied

    return SimCore(jax.jit(init_race), step, jax.jit(respawn_passed),
                   jax.jit(lambda track, q: trk.frenet(track, q[:, :2])[1]), jax.jit(outcome))


def start_poses(track: trk.Track, n_cars: int, seed: int, grid: tuple, initial: Sequence[float] | None = None):
    """The cars' start states q0 [N, 4]: `initial` (N*4 finite floats x, y, psi, v per car,
    row-major) if given, else runner.random_start(PRNGKey(seed)) for seed >= 0, else the grid
    (s_ego, gap, offset, speed): runner.grid_start with every car `gap` m ahead of the one
    before, all at lateral offset `offset` and speed `speed`. Raises ValueError for a bad
    `initial`."""
    if initial is not None:
        q0 = np.asarray(initial, float)
        if q0.size != 4 * n_cars or not np.all(np.isfinite(q0)):
            raise ValueError(f"parameter initial_state: {4 * n_cars} finite values (x, y, psi, v of each "
                             f"car, row-major [N, 4]) expected, got {list(q0)}")
        return jnp.asarray(q0.reshape(n_cars, 4), jnp.result_type(float))
    if seed >= 0:  # jitted: eager JAX compiles every op separately (slow)
        return jax.jit(random_start, static_argnums=2)(jax.random.PRNGKey(seed), track, n_cars)
    s_ego, gap, offset, speed = (float(x) for x in grid)
    return jax.jit(grid_start)(track, s_ego, jnp.arange(n_cars) * gap, jnp.full(n_cars, offset),
                               jnp.full(n_cars, speed))

"""Pure-JAX driving policies built on the racing game (race_sim.runner.Policy interface).

Every policy guards its output: a non-finite or diverged solve is replaced in the same step by
the minimal-risk control (brake, hold the lane), and the applied control is always clipped to
the actuator limits.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from race_sim import track as trk
from race_sim.race import minimal_risk_control
from race_sim.runner import Policy
from race_sim.vehicle import VehicleParams, clip_controls

from . import nod as nodm
from .costs import CostParams, option_mask
from .ilq_game import shift_controls
from .racing_game import RacingGame, constant_nod

class GameMemory(NamedTuple):
    U: jax.Array  # [T, N, 2] warm start (previous plan shifted by one step)
    z: jax.Array  # [N, K] current opinions (or fixed weights)
    iterations: jax.Array  # [] int, of the last solve
    fallback: jax.Array  # [] bool, the last control was the minimal-risk one


def safe_first_control(game: RacingGame, track, q, sol, car: int):
    """The plan's first control for `car`, or the minimal-risk control if the plan is unusable.
    Returns (u [2], fallback bool)."""
    u = sol.U[0, car]
    ok = jnp.all(jnp.isfinite(sol.X)) & jnp.all(jnp.isfinite(sol.U))
    u = jnp.where(ok, u, minimal_risk_control(track, q[car], game.vehicle))
    return clip_controls(jnp.where(jnp.isfinite(q[car]), q[car], 0.0), u, game.vehicle), ~ok


def game_policy(game: RacingGame, car: int, theta: jax.Array, cost: CostParams = CostParams(),
                nod_params: nodm.NODParams | None = None) -> Policy:
    """Car `car` solves the joint game every tick and applies its own first control.

    theta [N, K]: the car's weights (opinion mode "fixed") or initial opinions (mode "nod", with
    constant NOD parameters `nod_params`). Warm start: the previous plan shifted by one step."""
    theta = jnp.asarray(theta)
    nod_T = None if nod_params is None else constant_nod(nod_params, game.horizon)

    def init(q0, track):
        return GameMemory(game.initial_controls(track, q0), theta.astype(q0.dtype), jnp.array(0), jnp.array(False))

    def act(mem: GameMemory, state, track):
        sol = game.solve(track, state.q, mem.z, mem.U, cost, nod_T)
        u, fb = safe_first_control(game, track, state.q, sol, car)
        _, z_plan = game.unpack(sol.X)
        z_next = z_plan[1] if game.opinion == "nod" else mem.z
        z_next = jnp.where(jnp.isfinite(z_next), z_next, mem.z)
        U_next = jnp.where(fb, game.initial_controls(track, jnp.where(jnp.isfinite(state.q), state.q, 0.0)),
                           shift_controls(sol.U))
        return u, GameMemory(U_next, jnp.where(option_mask(game.n_cars), z_next, 0.0), sol.iterations, fb)

    return Policy(init, act)


def constant_policy(u) -> Policy:
    """Applies the same control every tick (tests, idle cars)."""
    u = jnp.asarray(u)
    return Policy(lambda q0, track: (), lambda mem, state, track: (u.astype(state.q.dtype), mem))

"""The opinion-guided racing game: joint dynamics of N bicycles plus opinions, and its solve.

Game state x = (q^1..q^N [N*4], z [N*K]) where z are the opinion states that weight each
player's basis costs (costs.py). Opinion modes (static):
  "fixed": z is held constant along the plan (fixed-weight game; z = theta).
  "nod":   z evolves by the NOD step z_{t+1} = g(z_t; eta_t) along the horizon, with NOD
           parameters eta_t [T, ...] supplied per step (Neural NOD predicts them from the
           physical states of the warm-start plan, once per solve, and holds them over the
           ILQ iterations), so the cost weights change along the plan.
  "schedule": z_t = theta_t is given per step (MLP-IG's per-step weights): pass
           theta [T+1, N, K] as `nod` (and theta[0] as z); the step sets z_{t+1} = theta_{t+1}.
A solve is one jitted function (`RacingGame.solve`), compiled once per (game, shapes).
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from race_sim import track as trk
from race_sim.vehicle import VehicleParams, clip_box, joint_step

from . import nod as nodm
from .aot import aot_jit
from .costs import K_OPTIONS, CostParams, GameArgs, option_mask, racing_cost
from .ilq_game import GameSolution, solve_game


class RacingGame(NamedTuple):
    """Static description of a racing game (hashable: usable as a jit static argument)."""

    n_cars: int = 2
    horizon: int = 21  # control steps T; the plan has T+1 states
    dt: float = 0.1  # s
    opinion: str = "fixed"  # "fixed" | "nod" | "schedule"
    nod_method: str = "euler"
    max_iter: int = 15
    tol: float = 5e-3
    vehicle: VehicleParams = VehicleParams()

    @property
    def nx(self) -> int:
        return 4 * self.n_cars + self.n_cars * K_OPTIONS

    def dynamics(self, x, u, t, args: GameArgs):
        N = self.n_cars
        q = x[: 4 * N].reshape(N, 4)
        z = x[4 * N:].reshape(N, K_OPTIONS)
        q_next = joint_step(q, u, self.dt, self.vehicle, clip_speed=False)
        if self.opinion == "nod":
            eta = jax.tree_util.tree_map(lambda a: a[jnp.minimum(t, a.shape[0] - 1)], args.nod)
            z = nodm.nod_step(z, eta, option_mask(N), self.dt, self.nod_method)
        elif self.opinion == "schedule":
            theta = args.nod[jnp.minimum(t + 1, args.nod.shape[0] - 1)]
            z = jnp.where(option_mask(N), theta, 0.0).astype(z.dtype)
        return jnp.concatenate([q_next.reshape(-1), z.reshape(-1)])

    def project_u(self, x, u):
        # Box limits only. The lateral-acceleration limit stays a cost barrier: clipping it here
        # would hide from the solver that it must slow down to turn.
        return clip_box(u, self.vehicle)

    def pack(self, q, z):
        """Game state from physical states q [N, 4] and opinions z [N, K] -> [nx]."""
        return jnp.concatenate([q.reshape(-1), z.reshape(-1)]).astype(q.dtype)

    def unpack(self, X):
        """X [..., nx] -> (q [..., N, 4], z [..., N, K])."""
        N = self.n_cars
        return X[..., : 4 * N].reshape(X.shape[:-1] + (N, 4)), X[..., 4 * N:].reshape(X.shape[:-1] + (N, K_OPTIONS))

    def solve(self, track: trk.Track, q, z, U0, cost: CostParams = CostParams(), nod=None) -> GameSolution:
        """Solve from physical states q [N, 4], opinions z [N, K], warm start U0 [T, N, 2].
        nod: NODParams with leading axis [T] (opinion "nod"), weights theta [T+1, N, K]
        (opinion "schedule") or None."""
        return _solve(self, track, q, z, U0, cost, nod)

    def zero_controls(self, dtype=jnp.float64):
        return jnp.zeros((self.horizon, self.n_cars, 2), dtype)

    def initial_controls(self, track: trk.Track, q) -> jax.Array:
        """Cold-start controls [T, N, 2]: every car follows the centre line at constant speed
        (steering = curvature feed-forward with heading and offset feedback)."""
        return _initial_controls(self, track, q)


def _solve_impl(game: RacingGame, track, q, z, U0, cost, nod):
    z = jnp.where(option_mask(game.n_cars), z, 0.0)
    s0, _ = trk.frenet(track, q[:, :2])
    args = GameArgs(track=track, s0=s0, cost=cost, nod=nod)
    return solve_game(
        game.dynamics, racing_cost(game.n_cars, game.vehicle), game.pack(q, z), U0, args,
        project_u=game.project_u, max_iter=game.max_iter, tol=game.tol,
    )


_solve = aot_jit(_solve_impl, "racing_game.solve", static_argnums=(0,))


def _initial_controls_impl(game: RacingGame, track, q):
    L = game.vehicle.wheelbase

    def body(q, t):
        s, e, dpsi = trk.frenet_pose(track, q[:, :2], q[:, 2])
        kappa = trk.lookup(track, s).kappa
        u = clip_box(jnp.stack([jnp.zeros_like(s), jnp.arctan(L * kappa) - 0.5 * dpsi - 0.05 * e], -1), game.vehicle)
        return joint_step(q, u, game.dt, game.vehicle), u

    _, U = jax.lax.scan(body, q, jnp.arange(game.horizon))
    return U


_initial_controls = aot_jit(_initial_controls_impl, "racing_game.initial_controls", static_argnums=(0,))


def constant_nod(p: nodm.NODParams, horizon: int) -> nodm.NODParams:
    """NOD parameters held constant over the horizon: every leaf gets a leading axis [T]."""
    return jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (horizon,) + jnp.shape(a)), p)


def plan_arrays(game: RacingGame, sol: GameSolution):
    """Host-side views of a solution: states [N, T+1, 4], opinions [T+1, N, K], first control
    [N, 2] (numpy)."""
    q, z = game.unpack(sol.X)
    return np.asarray(jnp.moveaxis(q, 1, 0)), np.asarray(z), np.asarray(sol.U[0])

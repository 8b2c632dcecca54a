"""The opinion-guided racing game: joint dynamics of N bicycles plus opinions, and its solve.

Game state x = (q^1..q^N [N*4], z [N*K]) where z are the opinion states that weight each
player's basis costs (costs.py). Opinion modes (static):
  "fixed": z is held constant along the plan (fixed-weight game; z = theta).
  "nod":   z evolves by the NOD step z_{t+1} = g(z_t; eta_t) along the horizon, with NOD
           parameters eta_t [T, ...] supplied per step (Neural NOD predicts them from the
           physical states of the warm-start plan, once per solve, and holds them over the
           ILQ iterations), so the cost weights change along the plan.
  "schedule": z_t = theta_t is given per step (MLP-IG's per-step weights): pass
           theta [T+1, N, K] as `nod` (and theta[0] as z); z_{t+1} = theta_{t+1}.
Opinions are autonomous in every mode: no control or physical state moves them, so a solve
first rolls out the opinion trajectory Z [T+1, N, K] (`RacingGame.opinions`) and then plays
the ILQ game on the physical states alone (n = 4 N), every player's weights read from Z_t.
That is exact: in the joint (q, z) LQ game B's opinion rows and A's physical-from-opinion
block are zero, so the physical block of the value functions, the gains on q and the
feed-forward terms do not depend on the opinion block (tests/test_racing_game.py: the joint
solve's plans agree to 1e-9, bit for bit in practice), and the Riccati recursion is 8 x 8
instead of 16 x 16 for two cars. A solve is one jitted function (`RacingGame.solve`),
compiled once per (game, shapes).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from race_sim import track as trk
from race_sim.timing import DT
from race_sim.vehicle import VehicleParams, clip_box, step

from . import nod as nodm
from .aot import aot_jit
from .costs import K_OPTIONS, CostParams, GameArgs, opinion_weights, option_mask, racing_cost
from .defaults import HORIZON
from .ilq_game import GameSolution, ResidualCost, solve_game


PLAN_DT_MAX = 1.0  # s, the longest plan step
CONTACT_GUARD_MAX = 10.0  # s, the longest contact-guard window
COLD_SPEED = 0.6  # fraction of Track.v_ref the cold start tracks
COLD_GAIN = 1.0  # 1/s
COLD_ACCEL = 5.0  # m/s^2


def timing_problem(plan_dt: float = DT, contact_guard: float = 0.0) -> str | None:
    """Why a plan step `plan_dt` (s; RacingGame.dt) or a contact-guard window (s;
    RacingGame.contact_guard) is out of range, or None when both are fine."""
    if not (math.isfinite(plan_dt) and DT <= plan_dt <= PLAN_DT_MAX):
        return f"plan_dt wants seconds in [{DT}, {PLAN_DT_MAX:g}] (the control period or longer), got {plan_dt}"
    if not (math.isfinite(contact_guard) and 0.0 <= contact_guard <= CONTACT_GUARD_MAX):
        return f"contact_guard wants seconds in [0, {CONTACT_GUARD_MAX:g}] (0: off), got {contact_guard}"
    return None


class RacingGame(NamedTuple):
    """Static description of a racing game (hashable: usable as a jit static argument)."""

    n_cars: int = 2
    horizon: int = HORIZON  # control steps T; the plan has T+1 states
    dt: float = DT  # s, the control period
    opinion: str = "fixed"  # "fixed" | "nod" | "schedule"
    nod_method: str = "euler"
    max_iter: int = 15
    tol: float = 5e-3
    vehicle: VehicleParams = VehicleParams()
    weight_map: str = "identity"  # opinions -> weights: "identity" (the paper's z = theta) | "bounded"
    prox_circles: int = 2  # collision circles per car (costs.racing_cost; CostParams.prox_offset / prox_radius)
    contact_guard: float = 0.0  # s of plan checked for contact with a car ahead (planner_step.planned_contact); 0: off
    stall_stop: int = 0  # end a solve after this many rising short steps (ilq_game.solve_game); 0: off
    lane_toll: bool = False  # every car's cost less its lanes' unavoidable toll (costs.racing_cost's toll)

    @property
    def nx(self) -> int:
        return 4 * self.n_cars + self.n_cars * K_OPTIONS

    def physical_dynamics(self, q, u, t, args: GameArgs):
        """Joint bicycle step of the flat physical state q [N*4] under controls u [N, 2]."""
        N = self.n_cars
        return step(q.reshape(N, 4), u, self.dt, self.vehicle, clip_speed=False).reshape(-1)

    def opinions(self, z, nod=None):
        """Opinion trajectory Z [T+1, N, K] from z [N, K] (inactive slots zeroed): held for
        "fixed", the NOD rollout with per-step parameters nod [T] for "nod", z then
        theta[1:] [T, N, K] for "schedule" (nod = theta [T+1, N, K])."""
        mask = option_mask(self.n_cars)
        z = jnp.where(mask, z, 0.0)
        T = self.horizon
        if self.opinion == "nod":
            def body(zt, t):  # eta_t, the last one held if nod is shorter than the horizon
                eta = jax.tree_util.tree_map(lambda a: a[jnp.minimum(t, a.shape[0] - 1)], nod)
                zn = nodm.nod_step(zt, eta, mask, self.dt, self.nod_method)
                return zn, zn

            _, Z = jax.lax.scan(body, z, jnp.arange(T))
            return jnp.concatenate([z[None], Z], 0)
        if self.opinion == "schedule":
            th = jnp.asarray(nod)[jnp.minimum(jnp.arange(1, T + 1), jnp.shape(nod)[0] - 1)]
            return jnp.concatenate([z[None], jnp.where(mask, th, 0.0).astype(z.dtype)], 0)
        return jnp.broadcast_to(z, (T + 1,) + z.shape)

    def weights(self, Z):
        """Cost weights of opinions Z [..., N, K]: Z itself ("identity", the paper's "z is the
        weight") or the bounded, non-negative `costs.opinion_weights` ("bounded")."""
        if self.weight_map == "bounded":
            return opinion_weights(Z)
        if self.weight_map != "identity":
            raise ValueError(f"unknown weight_map {self.weight_map!r}; use 'identity' or 'bounded'")
        return Z

    def project_u(self, x, u):
        """Box limits, and the acceleration limited so that the speed stays in [v_min, v_max]
        (as the simulator does: a plan that reverses would be applied as "stay stopped").
        The lateral-acceleration limit stays a cost barrier: clipping it here would hide from
        the solver that it must slow down to turn. x [4N] physical states, u [N, 2]."""
        vp, v = self.vehicle, x[: 4 * self.n_cars].reshape(self.n_cars, 4)[:, 3]
        u = clip_box(u, vp)
        a = jnp.clip(u[:, 0], (vp.v_min - v) / self.dt, (vp.v_max - v) / self.dt)
        return jnp.stack([a, u[:, 1]], -1)

    def unpack(self, X):
        """X [..., nx] -> (q [..., N, 4], z [..., N, K])."""
        N = self.n_cars
        return X[..., : 4 * N].reshape(X.shape[:-1] + (N, 4)), X[..., 4 * N:].reshape(X.shape[:-1] + (N, K_OPTIONS))

    def solve(self, track: trk.Track, q, z, U0, cost: CostParams = CostParams(), nod=None) -> GameSolution:
        """Solve from physical states q [N, 4], opinions z [N, K], warm start U0 [T, N, 2].
        nod: NODParams with leading axis [T] or [1] (held; opinion "nod"), weights theta [T+1, N, K]
        (opinion "schedule") or None. The solution's X [T+1, nx] holds the physical states
        and the opinions; its gains P [T, N, 2, 4N] act on the physical states (the opinions
        follow Z whatever the controls)."""
        return _solve(self, track, q, z, U0, cost, nod)

    def zero_controls(self, dtype=jnp.float64):
        return jnp.zeros((self.horizon, self.n_cars, 2), dtype)

    def initial_controls(self, track: trk.Track, q) -> jax.Array:
        """Cold-start controls [T, N, 2]: every car follows the centre line (steering =
        curvature feed-forward with heading and offset feedback) and tracks COLD_SPEED times
        the track's feasible speed (gain COLD_GAIN 1/s, |a| <= COLD_ACCEL): a start that
        neither overspeeds into the next corner nor stays at rest."""
        return _initial_controls(self, track, q)


def planned_cost(n_cars: int, vp: VehicleParams = VehicleParams(), circles: int = 2,
                 toll: bool = False) -> ResidualCost:
    """The racing cost over physical states x [N*4], every player's option weights read
    from the opinion trajectory args.Z [T+1, N, K] at step t (module docstring); toll:
    costs.racing_cost's."""
    rc = racing_cost(n_cars, vp, circles, toll)
    nq = 4 * n_cars

    def weights(x, t, args: GameArgs):
        return rc.weights(jnp.concatenate([x[:nq], args.Z[t].reshape(-1)]), t, args)

    return ResidualCost(rc.residuals, weights, rc.kinds, n_res=nq)


def _solve_impl(game: RacingGame, track, q, z, U0, cost, nod):
    Z = game.opinions(z, nod)
    s0, _ = trk.frenet(track, q[:, :2])
    args = GameArgs(track=track, s0=s0, cost=cost, nod=nod, Z=game.weights(Z))
    sol = solve_game(
        game.physical_dynamics, planned_cost(game.n_cars, game.vehicle, game.prox_circles, game.lane_toll), q.reshape(-1), U0, args,
        project_u=game.project_u, max_iter=game.max_iter, tol=game.tol, stall_stop=game.stall_stop,
    )
    return sol._replace(X=jnp.concatenate([sol.X, Z.reshape(Z.shape[0], -1).astype(sol.X.dtype)], -1))


_solve = aot_jit(_solve_impl, "racing_game.solve", static_argnums=(0,))


def _initial_controls_impl(game: RacingGame, track, q):
    L = game.vehicle.wheelbase

    def body(q, t):
        s, e, dpsi = trk.frenet_pose(track, q[:, :2], q[:, 2])
        tp = trk.lookup(track, s)
        a = jnp.clip(COLD_GAIN * (COLD_SPEED * tp.v_ref - q[:, 3]), -COLD_ACCEL, COLD_ACCEL)
        u = clip_box(jnp.stack([a, jnp.arctan(L * tp.kappa) - 0.5 * dpsi - 0.05 * e], -1), game.vehicle)
        return step(q, u, game.dt, game.vehicle), u

    _, U = jax.lax.scan(body, q, jnp.arange(game.horizon))
    return U


_initial_controls = aot_jit(_initial_controls_impl, "racing_game.initial_controls", static_argnums=(0,))


def constant_nod(p: nodm.NODParams, horizon: int) -> nodm.NODParams:
    """NOD parameters held constant over the horizon: every leaf gets a leading axis [T]."""
    return jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (horizon,) + jnp.shape(a)), p)


"""The expert ego: the demonstrator the learned models imitate, and the ceiling of every table.

It races one game with the rival and knows the rival's weights (privileged: its policy params
are the rival's theta_r [N, K], `scenario.rival_theta`). Every tick it solves that game once per
option set (`ExpertConfig.options`: the ego's weights (overtake, follow, inside, outside); the
rival's row is its true one), all C solves one vmapped `RacingGame.solve`, warm-started from
their own previous plans, and scores each plan by what the race is scored on:
  J_c = -(ego's lead over the rival at the plan's end, m) + unsafe_cost * unsafe_c + option_cost_c
where a plan is unsafe if it brings the cars' collision circles within `safety_margin` m of
touching or takes the ego within `edge_margin` m of an edge. Scores are smoothed over ticks
(EMA `smoothing`) and the expert keeps its current option set unless another is better by
`hysteresis` m (one option per stretch of race, not a switch every tick).
Its applied control is the chosen plan's first one through `planner_step.safe_first_control`.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from race_sim import track as trk
from race_sim.runner import Policy
from race_sim.timing import DT

from ..costs import CostParams, collision_circles, option_mask
from ..ilq_game import shift_controls
from ..planner_step import safe_first_control
from ..racing_game import RacingGame

# Ego option sets: weights (overtake, follow, inside, outside). The lane weight 3 (x CostParams.lane
# = 60 against the racing line's contour 10) commits the ego to a side: on 30 dev races (seed 11)
# the expert passed in 19 with lane weight 1 (the options before 2026-12-18) and in 24 with 3, at
# SR 30/30 both (docs/results/experiments/expert_lanes.txt). Every weight lies inside the learners' weight
# map (costs.OPINION_WMAX), so a learned opinion can express every option.
EXPERT_OPTIONS = (
    ("race", (2.0, 0.0, 0.0, 0.0)),
    ("overtake_inside", (3.0, 0.0, 3.0, 0.0)),
    ("overtake_outside", (3.0, 0.0, 0.0, 3.0)),
    ("follow", (0.0, 2.0, 0.0, 0.0)),
)
# m-equivalents added to an option's score: leaving the racing line for a lane has to buy at
# least this much lead (more than the hysteresis, so that the expert returns to the racing line
# once a pass is done).
EXPERT_OPTION_COST = (0.0, 3.0, 3.0, 0.0)


class ExpertConfig(NamedTuple):
    options: tuple = EXPERT_OPTIONS
    option_cost: tuple = EXPERT_OPTION_COST
    safety_margin: float = 1.0  # m added to the collision distance a plan must keep
    edge_margin: float = 1.0  # m a plan must keep from an edge
    unsafe_cost: float = 1000.0  # m-equivalents added to an unsafe plan's score
    smoothing: float = 0.5  # EMA factor of the scores over ticks
    hysteresis: float = 2.0  # m by which another option must be better to switch

    def thetas(self, theta_r):
        """[C, N, K] the game weights of every option set (rival rows from theta_r)."""
        ego = jnp.asarray([w for _, w in self.options], theta_r.dtype)
        th = jnp.broadcast_to(theta_r, (ego.shape[0],) + theta_r.shape)
        return th.at[:, 0, :4].set(ego)


class ExpertInfo(NamedTuple):
    """What the expert reports each tick (its `act` info)."""

    option: jax.Array  # [] int, index into ExpertConfig.options
    theta: jax.Array  # [N, K] weights of the chosen game
    J: jax.Array  # [C] smoothed scores
    unsafe: jax.Array  # [C] bool
    fallback: jax.Array  # [] bool, the minimal-risk control was applied
    iterations: jax.Array  # [] int, ILQ iterations of the chosen solve
    plan: jax.Array  # [N, T+1, 4]


def plan_score(track, X, q_dim: int, cost: CostParams, cfg: ExpertConfig, circles: int = 2):
    """Score of one plan X [T+1, nx] (module docstring) -> (J [], unsafe [] bool)."""
    q = X[:, :q_dim].reshape(X.shape[0], -1, 4)
    s, e = trk.frenet(track, q[:, :, :2].reshape(-1, 2))
    s, e = s.reshape(q.shape[:2]), e.reshape(q.shape[:2])
    tp = trk.lookup(track, s[:, 0])
    off = jnp.any((e[:, 0] > tp.w_left - cfg.edge_margin) | (e[:, 0] < -(tp.w_right - cfg.edge_margin)))
    c0 = jax.vmap(lambda x: collision_circles(x, cost, circles))(q[:, 0])  # [T+1, circles, 2]
    d_safe = 2 * cost.prox_radius + cfg.safety_margin
    close = jnp.zeros((), bool)
    for j in range(1, q.shape[1]):
        cj = jax.vmap(lambda x: collision_circles(x, cost, circles))(q[:, j])
        d = jnp.sqrt(jnp.sum((c0[:, :, None] - cj[:, None]) ** 2, -1))
        close = close | jnp.any(d < d_safe)
    lead = trk.wrap_ds(track, s[-1, 0] - s[-1, 1])  # over rival 1, as the race is scored
    unsafe = off | close
    return -lead + cfg.unsafe_cost * unsafe, unsafe


def expert_policy(game: RacingGame, cost: CostParams = CostParams(), cfg: ExpertConfig = ExpertConfig()) -> Policy:
    """The expert as a race_sim.runner.Policy of car 0; params = theta_r [N, K] (the rival's
    true weights). memory (U [C, T, N, 2], option [] int, J [C]); info an ExpertInfo."""
    game = game._replace(opinion="fixed")
    C = len(cfg.options)
    mask = option_mask(game.n_cars)
    nq = 4 * game.n_cars

    def init(params, q0, track):
        U = game.initial_controls(track, q0)
        return jnp.broadcast_to(U, (C,) + U.shape), jnp.array(0), jnp.full((C,), jnp.inf, q0.dtype)

    def act(theta_r, mem, state, track):
        U, cur, J_prev = mem
        q = state.q
        qs = jnp.where(jnp.isfinite(q), q, 0.0)
        thetas = jnp.where(mask, cfg.thetas(jnp.asarray(theta_r, q.dtype)), 0.0)
        sols = jax.vmap(lambda th, U0: game.solve(track, q, th, U0, cost))(thetas, U)
        J_now, unsafe = jax.vmap(lambda X: plan_score(track, X, nq, cost, cfg, game.prox_circles))(sols.X)
        ok = jax.vmap(lambda X, Uc: jnp.all(jnp.isfinite(X)) & jnp.all(jnp.isfinite(Uc)))(sols.X, sols.U)
        J_now = jnp.where(ok, J_now + jnp.asarray(cfg.option_cost, J_now.dtype), jnp.inf)
        a = cfg.smoothing
        J = jnp.where(jnp.isfinite(J_prev) & jnp.isfinite(J_now), a * J_prev + (1 - a) * J_now, J_now)
        best = jnp.argmin(J)
        switch = ~jnp.isfinite(J[cur]) | (J[best] < J[cur] - cfg.hysteresis)
        new = jnp.where(switch, best, cur)
        sol = jax.tree_util.tree_map(lambda x: x[new], sols)
        u, fb = safe_first_control(game, track, q, sol, 0)
        cold = game.initial_controls(track, qs)
        shift = lambda Uc: shift_controls(Uc, DT / game.dt)  # one control period of plan steps
        U_next = jnp.where(ok[:, None, None, None], jax.vmap(shift)(sols.U), cold[None])
        qp, _ = game.unpack(sol.X)
        info = ExpertInfo(new, thetas[new], J, unsafe, fb, sol.iterations, jnp.moveaxis(qp, 1, 0))
        return u, (U_next, new, J), info

    return Policy(init, act)


def option_search_policy(game: RacingGame, rival_model, cost: CostParams = CostParams(),
                         cfg: ExpertConfig = ExpertConfig()) -> Policy:
    """The expert's option search without its privileged knowledge, as a Policy of car 0 that
    reads no params: the rival rows of every option game come from `rival_model(track, q)` ->
    theta [N, K] at the current state q [N, 4] (only rows 1: are used) instead of the rival's
    true weights. With a model that returns the truth it is the expert, bit for bit. It solves
    len(cfg.options) games per tick, as the expert does (docs/results/experiments/block_profile/)."""
    ex = expert_policy(game, cost, cfg)

    def init(_, q0, track):
        return ex.init(None, q0, track)

    def act(_, mem, state, track):
        qs = jnp.where(jnp.isfinite(state.q), state.q, 0.0)
        return ex.act(rival_model(track, qs), mem, state, track)

    return Policy(init, act)

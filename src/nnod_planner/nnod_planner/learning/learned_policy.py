"""Run-time policies of the trained models: what the planner node and nnod-eval drive with.

Each model becomes a pure planner step with the signature of `planner_step.game_step`,
`(track, args, mem, q, t) -> (u [2], Memory, StepInfo)`, with the network parameters traced
in `args.model` (so one compiled step serves every checkpoint of a kind):

  neural_nod  z_0 = h_z0(x) when the memory is cold (race start, reset, respawn, after a
              fallback), then the opinions carried from the previous plan's z_1;
              eta_t = h_eta(x_t) on the states of the warm-start plan (the previous plan
              shifted, rolled out from the current state), held over the ILQ iterations;
              with `guard`, each eta_t passes the Theorem-1 guard (`nod.break_indecision`),
              so z = 0 stays unstable and the ego cannot hesitate. The game runs in opinion
              mode "nod": the opinions are the cost weights and evolve along the plan.
  mlp_ig      theta_t = h(x_t) on the same warm-start plan, opinion mode "schedule".
  e2e_bc      u = h(x)[car], no game.
Every output goes through the guards of `planner_step.game_step` (minimal-risk control on a
non-finite state or solution or a diverged plan) and is clipped to the actuator limits.
"""
from __future__ import annotations

import functools
from pathlib import Path

import jax
import jax.numpy as jnp

from race_sim.race import minimal_risk_control
from race_sim.runner import Policy
from race_sim.vehicle import clip_controls, step

from .. import nod as nodm
from ..costs import K_OPTIONS, CostParams, option_mask
from ..planner_step import Memory, StepArgs, StepInfo, game_step, state_gate
from ..racing_game import RacingGame
from .networks import MODEL_KINDS, Predictor

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
OPINION_MODE = {"neural_nod": "nod", "mlp_ig": "schedule", "e2e_bc": "fixed"}


def default_checkpoint(kind: str) -> Path:
    """The shipped checkpoint folder of a model kind (`nnod_planner/models/<kind>`)."""
    if kind not in MODEL_KINDS:
        raise ValueError(f"unknown model kind {kind!r}; known: {', '.join(MODEL_KINDS)}")
    return MODELS_DIR / kind


def runtime_game(game: RacingGame, kind: str) -> RacingGame:
    """The planner's game with the opinion mode a model kind needs."""
    return game._replace(opinion=OPINION_MODE[kind])


def plan_states(game: RacingGame, q, U):
    """Joint states [T+1, N, 4] of controls U [T, N, 2] applied from q [N, 4]."""

    def body(x, u):
        xn = step(x, u, game.dt, game.vehicle)
        return xn, xn

    _, Q = jax.lax.scan(body, q, U)
    return jnp.concatenate([q[None], Q], 0)


def learned_step(game: RacingGame, pred: Predictor, guard: bool, track, args: StepArgs, mem: Memory, q, t):
    """One cycle of a learned policy (module docstring); `game` in the kind's opinion mode,
    args.model the network parameters. Returns (u [2], Memory, StepInfo)."""
    params = args.model
    qs = jnp.where(jnp.isfinite(q), q, 0.0)
    if pred.kind == "e2e_bc":
        u = pred.control(params, track, qs)[args.car]
        gate = state_gate(track, q, game.vehicle)
        ok = (gate == 0) & jnp.all(jnp.isfinite(u))
        u = jnp.where(ok, u, minimal_risk_control(track, qs[args.car], game.vehicle))
        u = clip_controls(qs[args.car], u, game.vehicle)
        N, T = game.n_cars, game.horizon
        plan = jnp.full((N, T + 1, 4), jnp.nan, q.dtype)
        reason = jnp.where(gate == 0, jnp.where(ok, 0, 2), gate)
        info = StepInfo(plan, mem.z, jnp.array(0), jnp.array(True), ~ok, reason)
        return u, mem._replace(cold=~ok), info

    U = jnp.where(mem.cold, game.initial_controls(track, qs), mem.U)
    Q = plan_states(game, qs, U)
    mask = option_mask(game.n_cars)
    if pred.kind == "neural_nod":
        z0 = pred.z0(params, track, qs)
        eta = pred.eta(params, track, Q[:-1])
        if guard:
            eta = jax.vmap(functools.partial(nodm.break_indecision, opt_mask=mask))(eta)
        mem = mem._replace(z=jnp.where(mem.cold, z0, mem.z))
        u, mem, info = game_step(game, track, args._replace(nod=eta, z0=z0), mem, q, t)
        return u, mem, info._replace(nod=jax.tree_util.tree_map(lambda a: a[0], eta))
    theta = pred.theta(params, track, Q)  # mlp_ig
    mem = mem._replace(z=theta[0])
    return game_step(game, track, args._replace(nod=theta, z0=theta[0]), mem, q, t)


def load_model(kind: str, path: str | Path | None = None, dtype=jnp.float64):
    """(Predictor, params cast to dtype, checkpoint path) of a checkpoint (None = the shipped
    default). Raises learning.train.CheckpointError for a missing, corrupt or mismatched one."""
    from .train import load_checkpoint

    ck = load_checkpoint(default_checkpoint(kind) if path in (None, "") else path, kind)
    params = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), ck.params)
    return ck.predictor(), params, ck.path


def initial_memory(game: RacingGame, dtype) -> Memory:
    return Memory(game.zero_controls(dtype), jnp.zeros((game.n_cars, K_OPTIONS), dtype), jnp.array(True))


def learned_policy(kind: str, path: str | Path | None, game: RacingGame, car: int,
                   cost: CostParams = CostParams(), guard: bool = True, margin: float = 2.0) -> Policy:
    """A race_sim.runner.Policy of car `car` driven by a checkpoint (None = shipped default);
    its network parameters are closed over (params None), or traced when params are given;
    info is the step's StepInfo."""
    g = runtime_game(game, kind)
    pred, ck_params, _ = load_model(kind, path)
    step = functools.partial(learned_step, g, pred, guard)

    def init(params, q0, track):
        return initial_memory(g, q0.dtype)

    def act(params, mem, state, track):
        dt = state.q.dtype
        model = ck_params if params is None else params
        args = StepArgs(jnp.asarray(car), jax.tree_util.tree_map(lambda a: jnp.asarray(a, dt), cost), None,
                        jnp.zeros((g.n_cars, K_OPTIONS), dt), jnp.asarray(margin, dt),
                        jax.tree_util.tree_map(lambda a: a.astype(dt), model))
        return step(track, args, mem, state.q, 0.0)

    return Policy(init, act)

"""Run-time policies of the trained models: what the planner node and nnod-eval drive with.

Each model becomes a pure planner step with the signature of `planner_step.game_step`,
`(track, args, mem, q, t) -> (u [2], Memory, StepInfo)`, with the network parameters traced
in `args.model` (so one compiled step serves every checkpoint of a kind):

  neural_nod  the opinion process (`opinion_eta`, `opinion_unroll`; training runs the same
              functions): z_0 = h_z0(x) when the memory is cold (race start, reset, respawn,
              after a fallback), then the opinions carried from tick to tick,
              z_{k+1} = g(z_k; eta_k) with eta_k = h_eta(x_k) of the current state (through
              the Theorem-1 guard with `guard`). The game runs in opinion mode "nod" with the
              bounded weight map: along the plan the opinions evolve with eta_k held, and
              every weight is `costs.opinion_weights` of its opinion.
  mlp_ig      theta_k = h(x_k) of the current state, a fixed-weight game (weights bounded by
              the same map).
  e2e_bc      u = h(x)[car], no game.
Every output goes through the guards of `planner_step.game_step` (minimal-risk control on a
non-finite state or solution or a diverged plan) and is clipped to the actuator limits.
"""
from __future__ import annotations

import functools
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp

from race_sim.race import minimal_risk_control
from race_sim.runner import Policy
from race_sim.timing import DT
from race_sim.vehicle import clip_controls

from .. import nod as nodm
from .. import nod_guard
from ..costs import K_OPTIONS, CostParams, option_mask
from ..planner_step import Memory, StepArgs, StepInfo, command, game_step, state_gate
from ..racing_game import RacingGame
from .networks import MODEL_KINDS, Predictor

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
OPINION_MODE = {"neural_nod": "nod", "mlp_ig": "fixed", "e2e_bc": "fixed"}


def default_checkpoint(kind: str) -> Path:
    """The shipped checkpoint folder of a model kind (`nnod_planner/models/<kind>`)."""
    if kind not in MODEL_KINDS:
        raise ValueError(f"unknown model kind {kind!r}; known: {', '.join(MODEL_KINDS)}")
    return MODELS_DIR / kind


def runtime_game(game: RacingGame, kind: str) -> RacingGame:
    """The planner's game with the opinion mode (and the bounded weight map) a kind needs."""
    return game._replace(opinion=OPINION_MODE[kind], weight_map="bounded" if kind == "neural_nod" else "identity")


def opinion_eta(pred: Predictor, params, track, q, guard: bool = True):
    """eta_k = h_eta(x_k) of joint state q [N, 4] (no leading axes), through the Theorem-1
    guard (`nod_guard.break_indecision`) with `guard`: the NOD parameters of tick k."""
    eta = pred.eta(params, track, q)
    return nod_guard.break_indecision(eta, option_mask(pred.n_cars)) if guard else eta


def opinion_unroll(pred: Predictor, game: RacingGame, params, track, Q, guard: bool = True, z_start=None):
    """The carried opinions of a race: Q [S+1, N, 4] states tick by tick -> Z [S+1, N, K],
    Z[0] = h_z0(Q[0]) (or z_start), Z[k+1] = g(Z[k]; opinion_eta(Q[k])) (the NOD step of the
    game, `nod.nod_step`): what the run-time policy carries when no fallback intervenes."""
    mask = option_mask(pred.n_cars)
    z0 = pred.z0(params, track, Q[0]) if z_start is None else z_start

    def body(z, q):
        zn = nodm.nod_step(z, opinion_eta(pred, params, track, q, guard), mask, DT, game.nod_method)
        return zn, zn

    _, Z = jax.lax.scan(body, z0, Q[:-1])
    return jnp.concatenate([z0[None], Z], 0)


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

    if pred.kind == "neural_nod":
        z0 = pred.z0(params, track, qs)
        eta = opinion_eta(pred, params, track, qs, guard)
        mem = mem._replace(z=jnp.where(mem.cold, z0, mem.z))
        nod = jax.tree_util.tree_map(lambda a: a[None], eta)  # [1]: held along the plan
        u, mem, info = game_step(game, track, args._replace(nod=nod, z0=z0), mem, q, t)
        return u, mem, info._replace(nod=eta)
    theta = pred.theta(params, track, qs)  # mlp_ig
    mem = mem._replace(z=theta)
    return game_step(game, track, args._replace(nod=None, z0=theta), mem, q, t)


def load_model(kind: str, path: str | Path | None = None, dtype=jnp.float64, plan_dt: float | None = None):
    """(Predictor, params cast to dtype, checkpoint path) of a checkpoint (None = the shipped
    default). Raises learning.checkpoint.CheckpointError for a missing, corrupt or mismatched one.
    With `plan_dt` (s, the game it will plan in), warns if the checkpoint was trained with
    another plan step (it still runs: not the process that was trained)."""
    from .checkpoint import load_checkpoint

    ck = load_checkpoint(default_checkpoint(kind) if path in (None, "") else path, kind)
    trained = (ck.config.get("game") or {}).get("dt", DT)
    if plan_dt is not None and kind != "e2e_bc" and abs(trained - plan_dt) > 1e-9:
        warnings.warn(f"{ck.path} was trained with plan steps of {trained} s and now plans with {plan_dt} s",
                      stacklevel=2)
    params = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), ck.params)
    return ck.predictor(), params, ck.path


def initial_memory(game: RacingGame, dtype) -> Memory:
    return Memory(game.zero_controls(dtype), jnp.zeros((game.n_cars, K_OPTIONS), dtype), jnp.array(True))


def model_policy(pred: Predictor, params, game: RacingGame, car: int, cost: CostParams = CostParams(),
                 guard: bool = True, margin: float = 2.0) -> Policy:
    """A race_sim.runner.Policy of car `car` driven by model `pred`: its network parameters
    `params` are closed over (policy params None), or traced when the race gives params;
    info is the step's StepInfo."""
    g = runtime_game(game, pred.kind)
    step = functools.partial(learned_step, g, pred, guard)

    def init(_, q0, track):
        return initial_memory(g, q0.dtype)

    def act(traced, mem, state, track):
        dt = state.q.dtype
        model = params if traced is None else traced
        args = StepArgs(jnp.asarray(car), jax.tree_util.tree_map(lambda a: jnp.asarray(a, dt), cost), None,
                        jnp.zeros((g.n_cars, K_OPTIONS), dt), jnp.asarray(margin, dt),
                        jax.tree_util.tree_map(lambda a: a.astype(dt), model))
        u, mem, info = step(track, args, mem, state.q, 0.0)
        return command(u, info), mem, info

    return Policy(init, act)


def learned_policy(kind: str, path: str | Path | None, game: RacingGame, car: int,
                   cost: CostParams = CostParams(), guard: bool = True, margin: float = 2.0) -> Policy:
    """`model_policy` of a checkpoint (None = the shipped default)."""
    pred, params, _ = load_model(kind, path, plan_dt=game.dt)
    return model_policy(pred, params, game, car, cost, guard, margin)

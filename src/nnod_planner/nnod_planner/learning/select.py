"""Checkpoint selection on closed-loop validation races (not on the training loss).

Every candidate (the untrained prior `networks.prior_params`, the best-validation-loss
parameters, for E2E-BC the policy at the end of each DAgger phase, the last epoch's) drives
the ego in the same `races` seeded validation races (`evaluation.trials.draw_trials` with seed
VAL_SEED, which neither the datasets nor the evaluation use; the evaluation's rival), and the candidate with the highest SR + OR wins
(ties: the higher mean end-time leading distance, then the earlier candidate).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from race_sim.runner import run_race

from ..costs import CostParams
from ..evaluation.trials import draw_trials
from ..evaluation.metrics import race_metrics
from ..planner_step import game_policy
from ..racing_game import RacingGame
from .learned_policy import model_policy

VAL_SEED = 7


def score(metrics: dict) -> tuple:
    """The selection key of a candidate's metrics (higher is better)."""
    return (metrics["SR"] + metrics["OR"], metrics["AELD_mean"])


def closed_loop_table(pred, candidates: dict, track, cost: CostParams, races: int, duration: float,
                      seed: int = VAL_SEED, batch: int = 10, game: RacingGame = RacingGame()) -> dict:
    """{name: SR / OR / AELD metrics (`evaluation.metrics.race_metrics`)} of every candidate
    {name: params} of model `pred` as the ego; one compiled race serves them all (the network
    parameters are traced)."""
    q0s, thetas, _ = draw_trials(seed, races, track, "id", game.n_cars)
    dt = jnp.result_type(float)
    q0s, thetas = q0s.astype(dt), thetas.astype(dt)
    steps = int(round(duration / game.dt))
    policies = (model_policy(pred, None, game, 0, cost), game_policy(game, 1, None, cost))

    @jax.jit
    def run(params, q0, th):
        return jax.vmap(lambda q, t: run_race(track, q, policies, steps, params=(params, t)).outcome)(q0, th)

    table = {}
    for name, params in candidates.items():
        params = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dt), params)
        outs = [jax.tree_util.tree_map(np.asarray, run(params, q0s[i:i + batch], thetas[i:i + batch]))
                for i in range(0, races, batch)]
        res = {f: np.concatenate([getattr(o, f) for o in outs]) for f in outs[0]._fields}
        table[name] = race_metrics(res)
    return table


def select(table: dict) -> str:
    """The best candidate of a `closed_loop_table` by `score` (the first of equal ones)."""
    return max(table, key=lambda n: score(table[n]))


def summary(table: dict) -> dict:
    """JSON-ready selection table."""
    keep = ("SR", "OR", "AELD_mean", "n_collided", "n_off_track", "n_trials")
    return {n: {k: float(m[k]) if isinstance(m[k], (float, np.floating)) else m[k] for k in keep} for n, m in table.items()}

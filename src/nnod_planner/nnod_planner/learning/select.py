"""Checkpoint selection on closed-loop validation races (not on the training loss).

Every candidate (the untrained prior `networks.prior_params`, the best-validation-loss
parameters, for E2E-BC the policy at the end of each DAgger phase, the last epoch's) drives
in the same `races` seeded validation races (`evaluation.trials.draw_trials` with seed
VAL_SEED, which neither the datasets nor the evaluation use).

Role "ego" (the default): the candidate drives the ego against the evaluation's rival (the
fixed-weight game with the drawn weights); the highest SR + OR wins (ties: the higher mean
end-time leading distance, then the earlier candidate).

Role "rival" (E2E-BC as the bc_rival setting's rival): the candidate drives car 1 against the
fixed-weight game ego (`evaluation.methods.ego_weights`, not a method under test), and is scored
by how often it races like the rival it clones: `rival_ok` is the fraction of races in which it
neither collides nor leaves the track and covers at least RIVAL_PACE of the distance the data's
game rival (drawn weights) covers from the same start; ties by the mean of that distance ratio
(`pace`), then the earlier candidate. A parked or crashing clone scores low.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from race_sim.runner import run_race
from race_sim.timing import DT

from ..costs import CostParams
from ..evaluation.methods import ego_weights
from ..evaluation.metrics import race_metrics
from ..evaluation.trials import draw_trials
from ..planner_step import game_policy
from ..racing_game import RacingGame
from .learned_policy import model_policy

VAL_SEED = 7
ROLES = ("ego", "rival")
RIVAL_PACE = 0.8  # role "rival": the distance a clean race needs, as a fraction of the game rival's


def score(metrics: dict) -> tuple:
    """The selection key of a candidate's metrics (higher is better); the role is read from
    the metrics (a rival-role table has `rival_ok`)."""
    if "rival_ok" in metrics:
        return (metrics["rival_ok"], metrics["pace"])
    return (metrics["SR"] + metrics["OR"], metrics["AELD_mean"])


def rival_metrics(final, ref_progress) -> dict:
    """Role-"rival" metrics of races with final states `final` (a RaceState, fields [n, N]) whose
    reference races (the game rival from the same starts) moved car 1 by ref_progress [n] m."""
    progress = np.asarray(final.progress)[:, 1]
    collided, off = np.asarray(final.collided)[:, 1], np.asarray(final.off_track)[:, 1]
    pace = progress / np.maximum(np.asarray(ref_progress), 1.0)
    ok = ~collided & ~off & (pace >= RIVAL_PACE)
    return {"rival_ok": float(ok.mean()), "pace": float(pace.mean()), "n_collided": int(collided.sum()),
            "n_off_track": int(off.sum()), "n_trials": int(progress.size)}


def closed_loop_table(pred, candidates: dict, track, cost: CostParams, races: int, duration: float,
                      seed: int = VAL_SEED, batch: int = 10, game: RacingGame = RacingGame(),
                      role: str = "ego") -> dict:
    """{name: metrics} of every candidate {name: params} of model `pred` in `role` (module
    docstring): SR / OR / AELD (`evaluation.metrics.race_metrics`) as the ego, `rival_metrics`
    as the rival. One compiled race serves every candidate (the network parameters are traced)."""
    if role not in ROLES:
        raise ValueError(f"unknown selection role {role!r}; known: {', '.join(ROLES)}")
    q0s, thetas, _ = draw_trials(seed, races, track, "id", game.n_cars)
    dt = jnp.result_type(float)
    q0s, thetas = q0s.astype(dt), thetas.astype(dt)
    steps = int(round(duration / DT))  # control ticks (plan steps may be longer)
    if role == "ego":
        policies = (model_policy(pred, None, game, 0, cost), game_policy(game, 1, None, cost))
        order = lambda params, t: (params, t)  # noqa: E731
        result = lambda r: r.outcome  # noqa: E731
    else:
        ego = game_policy(game._replace(opinion="fixed"), 0, ego_weights(game.n_cars), cost)
        policies = (ego, model_policy(pred, None, game, 1, cost))
        order = lambda params, t: (None, params)  # noqa: E731
        result = lambda r: r.final  # noqa: E731

    def batches(run, params):
        outs = [jax.tree_util.tree_map(np.asarray, run(params, q0s[i:i + batch], thetas[i:i + batch]))
                for i in range(0, races, batch)]
        return jax.tree_util.tree_map(lambda *a: np.concatenate(a), *outs)

    @jax.jit
    def run(params, q0, th):
        return jax.vmap(lambda q, t: result(run_race(track, q, policies, steps, params=order(params, t))))(q0, th)

    if role == "rival":  # the reference: the data's game rival from the same starts
        ref_pols = (ego, game_policy(game, 1, None, cost))
        ref = batches(jax.jit(lambda _, q0, th: jax.vmap(lambda q, t: run_race(
            track, q, ref_pols, steps, params=(None, t)).final.progress[1])(q0, th)), None)
    table = {}
    for name, params in candidates.items():
        res = batches(run, jax.tree_util.tree_map(lambda a: jnp.asarray(a, dt), params))
        table[name] = race_metrics(res._asdict()) if role == "ego" else rival_metrics(res, ref)
    return table


def select(table: dict) -> str:
    """The best candidate of a `closed_loop_table` by `score` (the first of equal ones)."""
    return max(table, key=lambda n: score(table[n]))


def describe(metrics: dict) -> str:
    """A candidate's metrics in a few words (training's log line)."""
    if "rival_ok" in metrics:
        return f"rival ok {metrics['rival_ok']:.2f} pace {metrics['pace']:.2f}"
    return f"SR {metrics['SR']:.2f} OR {metrics['OR']:.2f}"


def summary(table: dict) -> dict:
    """JSON-ready selection table."""
    keep = ("SR", "OR", "AELD_mean", "rival_ok", "pace", "n_collided", "n_off_track", "n_trials")
    return {n: {k: float(m[k]) if isinstance(m[k], (float, np.floating)) else m[k] for k in keep if k in m}
            for n, m in table.items()}

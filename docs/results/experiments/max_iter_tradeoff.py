"""Planner speed against driving quality when the ILQ solve is capped at fewer iterations.

The shipped planner caps each receding solve at 15 iterations (RacingGame.max_iter) and most
interactive solves reach the cap (solver_trials.py). A receding-horizon planner warm-starts
every solve from the last plan, so a few iterations per tick may drive as well. For each cap:
  timing   200 receding solves of the benchmark's moving start (bench_planner.receding's
           loop: opinion game, float64, Thunderhill), median / p99 ms, in one process, so the
           ratios to the 15-iteration cap are comparable whatever the machine's load;
  quality  20 paired in-distribution races of 20 s (trial seed 7, the validation races' seed,
           not the evaluation's 0),
           the fixed-weight game ego with that cap against the unchanged rival (cap 15);
           SR, OR, mean end leading distance, and the races whose outcome differs from cap 15;
  lap      a solo Thunderhill lap at speed scale 0.7 (lap time, off-tracks, stalls).
Run: python docs/results/experiments/max_iter_tradeoff.py [--caps 3,5,15] [--json OUT]
"""
from __future__ import annotations

import argparse
import json

import numpy as np


def receding_ms(track, max_iter: int, steps: int = 200):
    """bench_planner.receding (opinion game, float64, the moving start) with this cap."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "benchmarks"))
    from bench_planner import receding

    times, iters, _ = receding(track, "nod", True, steps, "moving", max_iter)
    return {"median_ms": round(float(np.median(times)), 2), "p99_ms": round(float(np.percentile(times, 99)), 2),
            "iterations_median": float(np.median(iters))}


def races(max_iter: int, trials: int, seed: int):
    import jax.numpy as jnp

    from nnod_planner.costs import CostParams
    from nnod_planner.defaults import EGO_V_SCALE, RIVAL_V_SCALE
    from nnod_planner.evaluation.methods import ego_weights
    from nnod_planner.evaluation.trials import draw_trials, evaluate
    from nnod_planner.planner_step import game_policy
    from nnod_planner.racing_game import RacingGame
    from race_sim import track as trk
    from race_sim.runner import closed

    track = trk.load_track("default")
    q0s, thetas, _ = draw_trials(seed, trials, track, "id")
    cost = CostParams(v_scale=jnp.array([EGO_V_SCALE, RIVAL_V_SCALE]))
    g = RacingGame(n_cars=2)
    ego = closed(game_policy(g._replace(opinion="fixed", max_iter=max_iter), 0, ego_weights(2), cost))
    rival = game_policy(g, 1, None, cost)
    res, _ = evaluate((ego, rival), track, q0s, thetas, 200, 10, progress=False)
    return {k: np.asarray(v) for k, v in res.items()}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--caps", default="3,5,8,15")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--json", default="docs/results/experiments/max_iter_tradeoff.json")
    a = ap.parse_args(argv)
    from race_sim.jax_setup import configure_jax

    configure_jax()
    from race_sim import track as trk

    caps = [int(c) for c in a.caps.split(",")]
    th = trk.load_track("thunderhill")
    out = {"caps": caps, "protocol": __doc__.strip().splitlines()[0], "rows": {}}
    base = None
    for c in sorted(caps, reverse=True):  # 15 first: the reference of the paired comparison
        row = {"timing": receding_ms(th, c)}
        r = races(c, a.trials, a.seed)
        if base is None:
            base = r
        row["races"] = {"SR": float(r["safe"].mean()), "OR": float(r["overtook"].mean()),
                        "AELD_m": round(float(r["leading_distance"].mean()), 2),
                        "outcome_differs_from_cap15": int(np.sum((r["safe"] != base["safe"]) |
                                                                 (r["overtook"] != base["overtook"])))}
        summ = _lap(th, c)
        row["lap"] = {k: summ[k] for k in ("finished", "lap_time_s", "ratio_to_limit", "off_tracks", "stalls")}
        out["rows"][str(c)] = row
        print(c, json.dumps(row), flush=True)
    base_ms = out["rows"][str(max(caps))]["timing"]["median_ms"]
    for c in caps:
        out["rows"][str(c)]["timing"]["ratio_to_cap15_median"] = round(out["rows"][str(c)]["timing"]["median_ms"] / base_ms, 3)
    with open(a.json, "w") as f:
        json.dump(out, f, indent=1)


def _lap(track, cap):
    """nnod-lap's solo game lap (evaluation.lap: start, step budget, analysis) with the cap."""
    import jax.numpy as jnp

    from nnod_planner.costs import CostParams, default_weights
    from nnod_planner.evaluation.lap import analyse, limit_profile, start_state
    from nnod_planner.evaluation.methods import ego_weights
    from nnod_planner.planner_step import game_policy
    from nnod_planner.racing_game import RacingGame
    from race_sim.runner import run_race

    q0 = start_state(track, 0, 10.0, False)
    g = RacingGame(n_cars=1, opinion="fixed", max_iter=cap)
    ego = game_policy(g, 0, ego_weights(1), CostParams(v_scale=jnp.array([0.7])))
    steps = int(np.ceil((1.3 * limit_profile(track, 0.7)[2][-1] + 20.0) / g.dt))
    return analyse(track, run_race(track, q0, (ego,), steps), 0.7, 1, g.dt)


if __name__ == "__main__":
    main()

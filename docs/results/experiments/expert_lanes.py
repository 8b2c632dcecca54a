"""The expert's lane weight (2026-12-18): option-set variants of learning/expert.py raced on 30
dev scenarios (seed 11: not the data (0, 1), not the evaluation (0), not the validation races (7)),
20 s, the id rival. Writes expert_lanes.json; expert_lanes.txt has the table.

  .venv/bin/python docs/results/experiments/expert_lanes.py 11 30 old,nocost,old_plus_lane2,old_plus_lane3,old_plus_lane3_nocost,lane3
"""
import json
import pathlib
import sys
import time

from race_sim.jax_setup import configure

configure()
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from nnod_planner.costs import CostParams  # noqa: E402
from nnod_planner.evaluation.trials import draw_trials, evaluate  # noqa: E402
from nnod_planner.learning.expert import ExpertConfig, expert_policy  # noqa: E402
from nnod_planner.planner_step import game_policy  # noqa: E402
from nnod_planner.racing_game import RacingGame  # noqa: E402
from race_sim import track as trk  # noqa: E402

RACE, FOLLOW = ("race", (2.0, 0.0, 0.0, 0.0)), ("follow", (0.0, 2.0, 0.0, 0.0))


def lanes(w):
    return (f"in{w:g}", (3.0, 0.0, w, 0.0)), (f"out{w:g}", (3.0, 0.0, 0.0, w))


OLD = (RACE,) + lanes(1.0) + (FOLLOW,)  # the options before 2026-12-18
COST = (0.0, 3.0, 3.0, 0.0)
VARIANTS = {
    "old": ExpertConfig(options=OLD, option_cost=COST),
    "nocost": ExpertConfig(options=OLD, option_cost=(0.0,) * 4),
    "old_plus_lane2": ExpertConfig(options=OLD + lanes(2.0), option_cost=COST + (3.0, 3.0)),
    "old_plus_lane3": ExpertConfig(options=OLD + lanes(3.0), option_cost=COST + (3.0, 3.0)),
    "old_plus_lane3_nocost": ExpertConfig(options=OLD + lanes(3.0), option_cost=(0.0,) * 6),
    "lane3": ExpertConfig(options=(RACE,) + lanes(3.0) + (FOLLOW,), option_cost=COST),  # adopted
}

if __name__ == "__main__":
    seed, n, names = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3].split(",")
    track = trk.load_track("default")
    cost = CostParams(v_scale=jnp.array([0.7, 0.55]))
    game = RacingGame(n_cars=2, horizon=21)
    rival = game_policy(game, 1, None, cost)
    q0s, thetas, blocks = draw_trials(seed, n, track, "id", 2)
    out_path = pathlib.Path(__file__).with_suffix(".json")
    out = json.loads(out_path.read_text()) if out_path.exists() else {}
    for name in names:
        t0 = time.time()
        res, _ = evaluate((expert_policy(game, cost, VARIANTS[name]), rival), track, q0s.astype(jnp.float64),
                          thetas.astype(jnp.float64), 200, 10, desc=name, progress=False)
        out[name] = {k: np.asarray(v).tolist() for k, v in res.items()}
        print(name, "SR", np.mean(out[name]["safe"]), "OR", np.mean(out[name]["overtook"]),
              "AELD", np.mean(out[name]["leading_distance"]), f"{time.time() - t0:.0f} s", flush=True)
        out_path.write_text(json.dumps(dict(out, blocks=np.asarray(blocks).tolist())))

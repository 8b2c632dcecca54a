"""Does an ego pass more when it models the rival as blocking less? (2026-12-19)

The learners' rival rows are far below the truth (nn_lane_commit / weight_nll: the rival's
block weight is drawn U[0, 30] per race; Neural NOD predicts 1.4-9, MLP-IG 0.03-0.7, neither
correlates with it), and the learners pass more often than the fixed-weight game, which
assumes 30. Here the fixed-weight game (overtake 2, inside 1) races 30 dev scenarios (seed
11: not the data (0, 1), not the evaluation (0), not the validation races (7)), 20 s, the id
rival, with the rival's block weight in the ego's model set to each value in argv.
The value "true" gives the ego the rival's own row (its drawn block weight and lane
preference: both cars then play the rival's game, the ego with overtake weight 2).
Writes assumed_block.json; the table in assumed_block.txt (resumable: values already raced
are kept).

  .venv/bin/python docs/results/experiments/assumed_block.py 11 30 30,15,3,0.3,true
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
from nnod_planner.evaluation.methods import ego_weights  # noqa: E402
from nnod_planner.evaluation.trials import draw_trials, evaluate  # noqa: E402
from nnod_planner.planner_step import game_policy  # noqa: E402
from nnod_planner.racing_game import RacingGame  # noqa: E402
from race_sim import track as trk  # noqa: E402
from race_sim.runner import Policy, closed  # noqa: E402

if __name__ == "__main__":
    seed, n, blocks_m = int(sys.argv[1]), int(sys.argv[2]), [b if b == "true" else float(b) for b in sys.argv[3].split(",")]
    track = trk.load_track("default")
    cost = CostParams(v_scale=jnp.array([0.7, 0.55]))
    game = RacingGame(n_cars=2, horizon=21)
    rival = game_policy(game, 1, None, cost)
    q0s, thetas, blocks = draw_trials(seed, n, track, "id", 2)
    here = pathlib.Path(__file__)
    out_path = here.with_suffix(".json")
    out = json.loads(out_path.read_text()) if out_path.exists() else {}
    lines = [f"fixed-weight game ego, rival block weight in its model varied; {n} dev races (seed {seed}), 20 s, id rival"]
    def key(b):
        return b if b == "true" else f"{b:g}"

    for b in blocks_m:
        if key(b) in out:  # resumable: a value already raced is kept
            r = out[key(b)]
            lines.append(f"  assumed block {key(b):>5s}: SR {np.mean(r['safe']):.2f} OR {np.mean(r['overtook']):.2f} "
                         f"AELD {np.mean(r['leading_distance']):6.1f} m")
            continue
        t0 = time.time()
        if b == "true":  # the trial's rival game (params = theta_r), the ego's overtake weight 2
            inner = game_policy(game._replace(opinion="fixed"), 0, None, cost)
            ego_row = lambda p: p.at[0, 0].set(ego_weights(2)[0, 0])
            ego = Policy(lambda p, q0, tr: inner.init(ego_row(p), q0, tr),  # params: the trial's theta_r
                         lambda p, m, s, tr: inner.act(ego_row(p), m, s, tr))
        else:
            th = ego_weights(2)
            th[1, 0] = b
            ego = closed(game_policy(game._replace(opinion="fixed"), 0, th, cost))
        res, _ = evaluate((ego, rival), track, q0s.astype(jnp.float64), thetas.astype(jnp.float64), 200, 10,
                          desc=str(b), progress=False)
        out[key(b)] = {k: np.asarray(v).tolist() for k, v in res.items()}
        r = out[key(b)]
        lines.append(f"  assumed block {key(b):>5s}: SR {np.mean(r['safe']):.2f} OR {np.mean(r['overtook']):.2f} "
                     f"AELD {np.mean(r['leading_distance']):6.1f} m ({time.time() - t0:.0f} s)")
        print(lines[-1], flush=True)
        out_path.write_text(json.dumps(dict(out, blocks=np.asarray(blocks).tolist())))
    here.with_suffix(".txt").write_text("\n".join(lines) + "\n")

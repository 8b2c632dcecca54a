"""When E2E-BC's collisions happen (stop 36): the shipped seeds' round-1 clones on the 20
closed-loop validation races of seed 7 (as select.closed_loop_table races them), the time of
each race's first collision and first off-track, and the start's gap and closing speed.
Usage: python e2e_bc_when.py RUN_DIR [RUN_DIR ...]"""
import json
import sys

from race_sim.jax_setup import configure

configure(float64=True)
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from nnod_planner.evaluation.trials import draw_trials  # noqa: E402
from nnod_planner.learning.checkpoint import load_checkpoint  # noqa: E402
from nnod_planner.learning.data.config import CollectConfig, cost_params, race_game  # noqa: E402
from nnod_planner.learning.learned_policy import model_policy  # noqa: E402
from nnod_planner.learning.select import VAL_SEED  # noqa: E402
from nnod_planner.planner_step import game_policy  # noqa: E402
from race_sim import track as trk  # noqa: E402
from race_sim.runner import run_race  # noqa: E402
from race_sim.track import load_track  # noqa: E402

ccfg = CollectConfig.from_json(json.load(open("bags/expert/manifest.json"))["config"])
track, cost, game = load_track(ccfg.track), cost_params(ccfg), race_game(ccfg)
q0s, thetas, _ = draw_trials(VAL_SEED, 20, track, "id", 2)
q0s, thetas = q0s.astype(jnp.float64), thetas.astype(jnp.float64)
s0, _ = jax.jit(lambda xy: trk.frenet(track, xy))(q0s[..., :2])
gap0 = np.asarray(trk.wrap_ds(track, s0[:, 1] - s0[:, 0]))
close0 = np.asarray(q0s[:, 0, 3] - q0s[:, 1, 3])
first = lambda ev: np.where(ev.any(0), ev.argmax(0) * 0.1, np.nan)  # noqa: E731
for run in sys.argv[1:]:
    ck = load_checkpoint(f"{run}/round1.msgpack", "e2e_bc")
    pols = (model_policy(ck.predictor(), None, game, 0, cost), game_policy(game, 1, None, cost))
    res = jax.jit(jax.vmap(lambda q, t, p: run_race(track, q, pols, 200, params=(p, t)).events,
                           in_axes=(0, 0, None)))(q0s, thetas, ck.params)
    col = first(np.asarray(res.collision)[:, :, 0].T)
    off = first(np.asarray(res.off_track)[:, :, 0].T)
    print(run)
    for i in range(20):
        print(f"  race {i:2d}: start gap {gap0[i]:5.1f} m, closing {close0[i]:5.1f} m/s, block {float(thetas[i][1, 0]):5.1f}: "
              f"collision at {col[i]:4.1f} s, off-track at {off[i]:4.1f} s")
    c = col[np.isfinite(col)]
    print(f"  collisions {c.size}, in the first 5 s {int((c < 5).sum())}, median time {np.median(c) if c.size else np.nan:.1f} s")

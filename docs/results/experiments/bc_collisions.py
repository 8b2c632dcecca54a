"""Where a trained E2E-BC ego collides (diagnosis for issue 11): the selection's 20 races of seed 7
(the evaluation's rival), each candidate of a run folder; for every race with a collision, the
geometry at the first contact tick and over the 2 s before it: gap ds = s_rival - s_ego (m),
lateral offsets e (m), speeds (m/s), and the ego's steering and acceleration. Also, over all
ticks with the ego 3-15 m behind, how far the ego's offset is from the rival's (|de|), to see
whether the policy aims at the rival (the mean of two passing sides) or picks a side.

usage: python docs/results/experiments/bc_collisions.py RUN_DIR [candidate ...]
"""
import sys

import jax
import jax.numpy as jnp
import numpy as np

from race_sim import jax_setup

jax_setup.configure()
from race_sim import track as trk  # noqa: E402
from race_sim.runner import run_race  # noqa: E402
from race_sim.track import load_track  # noqa: E402
from nnod_planner.costs import CostParams  # noqa: E402
from nnod_planner.evaluation.trials import draw_trials  # noqa: E402
from nnod_planner.learning.checkpoint import load_checkpoint  # noqa: E402
from nnod_planner.learning.learned_policy import model_policy  # noqa: E402
from nnod_planner.planner_step import game_policy  # noqa: E402
from nnod_planner.racing_game import RacingGame  # noqa: E402


def main(run_dir, names):
    track = load_track("default")
    game = RacingGame()
    cost = CostParams()
    q0s, thetas, _ = draw_trials(7, 20, track, "id", 2)
    for name in names:
        path = f"{run_dir}/{name}.msgpack" if name != "model" else run_dir
        ck = load_checkpoint(path, kind="e2e_bc")
        pred = ck.predictor()
        pol = (model_policy(pred, None, game, 0, cost), game_policy(game, 1, None, cost))
        run = jax.jit(jax.vmap(lambda q, t: run_race(track, q, pol, 200, params=(ck.params, t))))
        res = run(q0s, thetas)
        q = np.asarray(res.q)  # [B, T+1, N, 4]
        col = np.asarray(res.events.collision)[..., 0]  # [B, T]
        off = np.asarray(res.events.off_track)[..., 0]
        s, e = (np.asarray(a) for a in trk.frenet(track, jnp.asarray(q[..., :2])))
        ds = np.asarray(trk.wrap_ds(track, jnp.asarray(s[..., 1] - s[..., 0])))
        u = np.asarray(res.u)[:, :, 0]
        print(f"== {name}: collided {int(col.any(1).sum())} / 20, off track {int(off.any(1).sum())} / 20")
        for b in range(20):
            if not col[b].any():
                continue
            k = int(np.argmax(col[b]))
            ks = list(range(max(0, k - 20), k + 1, 5))
            print(f" race {b:2d}: contact at t = {k / 10:.1f} s; ds {ds[b, k]:+.1f} m, e ego/rival "
                  f"{e[b, k, 0]:+.2f}/{e[b, k, 1]:+.2f} m, v {q[b, k, 0, 3]:.1f}/{q[b, k, 1, 3]:.1f} m/s")
            print("   2 s before, every 0.5 s: ds " + " ".join(f"{ds[b, j]:+.1f}" for j in ks)
                  + " | de " + " ".join(f"{e[b, j, 0] - e[b, j, 1]:+.2f}" for j in ks)
                  + " | dv " + " ".join(f"{q[b, j, 0, 3] - q[b, j, 1, 3]:+.1f}" for j in ks)
                  + " | accel " + " ".join(f"{u[b, min(j, u.shape[1] - 1), 0]:+.1f}" for j in ks)
                  + " | steer " + " ".join(f"{u[b, min(j, u.shape[1] - 1), 1]:+.3f}" for j in ks))
        for b in range(20):
            if not off[b].any() or (col[b].any() and np.argmax(col[b]) < np.argmax(off[b])):
                continue
            k = int(np.argmax(off[b]))
            ks = list(range(max(0, k - 20), k + 1, 5))
            tp = trk.lookup(track, jnp.asarray(s[b, :, 0]))
            ff = np.arctan(2.9 * np.asarray(tp.kappa_race))  # the racing line's steering feed-forward
            print(f" race {b:2d}: off track at t = {k / 10:.1f} s (no contact before); v {q[b, k, 0, 3]:.1f} m/s, "
                  f"ds {ds[b, k]:+.1f} m; 2 s before, every 0.5 s: e " + " ".join(f"{e[b, j, 0]:+.2f}" for j in ks)
                  + " | steer - feed-forward " + " ".join(f"{u[b, min(j, u.shape[1] - 1), 1] - ff[j]:+.4f}" for j in ks)
                  + " | v " + " ".join(f"{q[b, j, 0, 3]:.1f}" for j in ks))
        close = (ds[:, :-1] > 3) & (ds[:, :-1] < 15)
        de = np.abs(e[:, :-1, 0] - e[:, :-1, 1])[close]
        dv = (q[:, :-1, 0, 3] - q[:, :-1, 1, 3])[close]
        print(f" ticks 3-15 m behind: {close.sum()}; |de| median {np.median(de):.2f} m, "
              f"share |de| < 1.5 m {np.mean(de < 1.5):.2f}; dv median {np.median(dv):+.2f} m/s")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:] or ["model"])

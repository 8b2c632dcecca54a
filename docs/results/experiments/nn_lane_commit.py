"""Why Neural NOD passes less often than its demonstrator (2026-12-19).

On the id trials (seed 0, 20 s) that only the expert passes, compare the ego's own lane and
overtake weights tick by tick:
  expert     the option set it chose (ExpertInfo.theta[0]),
  closed     each learner in its own race (Neural NOD: costs.opinion_weights of the carried z;
             MLP-IG: theta = h(x)),
  forced     each learner along the expert's race (teacher forcing: the same states the
             expert saw; Neural NOD's opinions carried with learned_policy.opinion_unroll).
Writes nn_lane_commit.json; prints the table in nn_lane_commit.txt.

  .venv/bin/python docs/results/experiments/nn_lane_commit.py [CHECKPOINT_DIR]
"""
import json
import pathlib
import sys

from race_sim.jax_setup import configure

configure()
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from nnod_planner.costs import CostParams, opinion_weights  # noqa: E402
from nnod_planner.evaluation.trials import draw_trials  # noqa: E402
from nnod_planner.learning.expert import expert_policy  # noqa: E402
from nnod_planner.learning.learned_policy import load_model, model_policy, opinion_unroll, runtime_game  # noqa: E402
from nnod_planner.planner_step import game_policy  # noqa: E402
from nnod_planner.racing_game import RacingGame  # noqa: E402
from race_sim import track as trk  # noqa: E402
from race_sim.runner import closed, run_race  # noqa: E402

HERE = pathlib.Path(__file__).parent
ROOT = HERE.parents[2]
STEPS = 200


def lane_stats(W, lead):
    """W [S, K] ego weights per tick, lead [S] ego lead (m): summary over the ticks the ego is
    behind within 20 m (where a pass is decided)."""
    sel = (lead < 0) & (lead > -20)
    if not np.any(sel):
        return None
    lane = np.maximum(W[sel, 2], W[sel, 3])
    return {"ticks": int(sel.sum()), "overtake": float(W[sel, 0].mean()), "follow": float(W[sel, 1].mean()),
            "lane_max": float(lane.mean()), "lane_ge_2": float(np.mean(lane >= 2.0)),
            "side_switches": int(np.sum(np.diff(np.sign(W[sel, 2] - W[sel, 3])) != 0))}


def main():
    ck = sys.argv[1] if len(sys.argv) > 1 else None
    res = json.loads((ROOT / "docs/results/eval_id_100.json").read_text())["methods"]
    ov = {m: np.asarray([t["overtook"] for t in res[m]["trials"]], bool) for m in ("expert", "neural_nod", "mlp_ig")}
    only_exp = np.flatnonzero(ov["expert"] & ~ov["neural_nod"])
    both = np.flatnonzero(ov["expert"] & ov["neural_nod"])
    track = trk.load_track("default")
    cost = CostParams(v_scale=jnp.array([0.7, 0.55]))
    game = RacingGame(n_cars=2, horizon=21)
    rival = game_policy(game, 1, None, cost)
    q0s, thetas, blocks = draw_trials(0, 100, track, "id", 2)
    q0s, thetas = q0s.astype(jnp.float64), thetas.astype(jnp.float64)
    models = {k: load_model(k, None if ck is None else pathlib.Path(ck) / k) for k in ("neural_nod", "mlp_ig")}
    pols = {"expert": expert_policy(game, cost)}
    for k, (pred, params, _) in models.items():
        pols[k] = closed(model_policy(pred, params, game, 0, cost))

    def race(pol):
        def one(q0, th):
            r = run_race(track, q0, (pol, rival), STEPS, params=(th, th))
            s, _ = trk.frenet(track, r.q[:, :, :2].reshape(-1, 2))
            s = s.reshape(r.q.shape[:2])
            return r.q, r.info[0], trk.wrap_ds(track, s[:, 0] - s[:, 1])
        return jax.jit(jax.vmap(one))

    def weights_of(kind, info):
        z = np.asarray(info.z if kind != "expert" else info.theta)
        return np.asarray(opinion_weights(jnp.asarray(z))) if kind == "neural_nod" else z

    pred_nn, par_nn, _ = models["neural_nod"]
    pred_mlp, par_mlp, _ = models["mlp_ig"]
    g_nn = runtime_game(game, "neural_nod")
    forced_nn = jax.jit(jax.vmap(lambda Q: opinion_weights(opinion_unroll(pred_nn, g_nn, par_nn, track, Q))))
    forced_mlp = jax.jit(jax.vmap(jax.vmap(lambda q: pred_mlp.theta(par_mlp, track, q))))
    out = {}
    for group, idx in (("only_expert", only_exp), ("both", both)):
        idx = idx[:12]
        rows = {}
        Qe = None
        for kind, pol in pols.items():
            Q, info, lead = jax.tree_util.tree_map(np.asarray, race(pol)(q0s[idx], thetas[idx]))
            W = weights_of(kind, info)[:, :, 0]  # [n, S, K]: the ego's row
            rows[kind] = [lane_stats(W[i], lead[i, :-1]) for i in range(len(idx))]
            if kind == "expert":
                Qe, lead_e = Q, lead
        Wf = {"neural_nod": np.asarray(forced_nn(jnp.asarray(Qe)))[:, :-1, 0],
              "mlp_ig": np.asarray(forced_mlp(jnp.asarray(Qe[:, :-1])))[:, :, 0]}
        for k, W in Wf.items():
            rows[k + "_forced"] = [lane_stats(W[i], lead_e[i, :-1]) for i in range(len(idx))]
        out[group] = {"trials": idx.tolist(), "rows": rows}
        print(f"== {group} ({len(idx)} trials): mean over trials of per-race means, ticks 0-20 m behind")
        for k, r in rows.items():
            r = [x for x in r if x is not None]
            print(f"  {k:20s} n={len(r):2d} overtake {np.mean([x['overtake'] for x in r]):5.2f} "
                  f"follow {np.mean([x['follow'] for x in r]):5.2f} lane_max {np.mean([x['lane_max'] for x in r]):5.2f} "
                  f"lane>=2 {np.mean([x['lane_ge_2'] for x in r]):5.2f} side switches {np.mean([x['side_switches'] for x in r]):5.1f}",
                  flush=True)
    (HERE / "nn_lane_commit.json").write_text(json.dumps(out))


if __name__ == "__main__":
    main()

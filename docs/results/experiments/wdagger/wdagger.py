"""DAgger for the weight clone (RULE.txt): the expert labels, with the weights of its chosen game,
the states the clone visits itself; the clone is refitted on the expert's ticks plus every round's.

Round 0 is block_profile/wclone.py's clone (REF0). Round r (1..ROUNDS) races the round r-1 clone
as the ego (learned_policy.model_policy, mlp_ig, with the evaluation's contact guard) against the dataset's rival in RACES scenarios
of the dataset's draw (keys fold_in(PRNGKey(0), 2_000_000 + 1000 r + i)), the expert shadowing
it; the states and labels are saved as OUT/round<r>.npz (a rerun reuses them), the refitted
clone as OUT/r<r>/mlp_ig.

  .venv/bin/python docs/results/experiments/wdagger/wdagger.py [ROUNDS] [RACES] [OUT]
"""
import json
import pathlib
import sys
import time

from race_sim.jax_setup import configure

configure()
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(pathlib.Path(__file__).parents[1] / "block_profile"))
from wclone import expert_ticks, fit  # noqa: E402
from nnod_planner.defaults import CONTACT_GUARD  # noqa: E402
from nnod_planner.learning.checkpoint import load_checkpoint, save_checkpoint  # noqa: E402
from nnod_planner.learning.data.bags import load_dataset  # noqa: E402
from nnod_planner.learning.data.config import CollectConfig, cost_params, race_game, race_track  # noqa: E402
from nnod_planner.learning.expert import expert_policy  # noqa: E402
from nnod_planner.learning.learned_policy import model_policy  # noqa: E402
from nnod_planner.learning.train import split_episodes  # noqa: E402
from nnod_planner.planner_step import game_policy  # noqa: E402
from nnod_planner.scenario import draw_scenario  # noqa: E402
from race_sim.runner import Policy, run_race  # noqa: E402

OFFSET = 2_000_000


def shadow(policy, expert):
    """Car 0 driven by `policy`; the expert computes its decision on the same states; info: the
    weights of the expert's chosen game [N, K]. params (policy params, theta_r)."""

    def init(params, q0, track):
        return policy.init(params[0], q0, track), expert.init(params[1], q0, track)

    def act(params, mem, state, track):
        u, m_p, _ = policy.act(params[0], mem[0], state, track)
        _, m_e, info = expert.act(params[1], mem[1], state, track)
        return u, (m_p, m_e), info.theta

    return Policy(init, act)


def labelled_states(pred, params, ccfg, round_, races, batch=10):
    """(X [M, N, 4], T [M, N, K], stats) of `races` races of the clone with the expert's labels."""
    track = race_track(ccfg.track)
    game, cost = race_game(ccfg), cost_params(ccfg)
    # the clone plans as in the evaluation (its contact guard); the expert as in the data
    ego = shadow(model_policy(pred, None, game._replace(contact_guard=CONTACT_GUARD), 0, cost),
                 expert_policy(game, cost, ccfg.expert))
    rival = game_policy(game, 1, None, cost)
    keys = jnp.stack([jax.random.fold_in(jax.random.PRNGKey(0), OFFSET + 1000 * round_ + i) for i in range(races)])
    sc = jax.vmap(lambda k: draw_scenario(k, track, 2, ccfg.block_range))(keys)
    P = jax.tree_util.tree_map(lambda a: jnp.asarray(a, float), params)

    @jax.jit
    def run(q0, th):
        def one(q, t):
            res = run_race(track, q, (ego, rival), ccfg.steps, params=((P, t), t))
            return res.q, res.info[0]
        return jax.vmap(one)(q0, th)

    X, T = [], []
    t0 = time.perf_counter()
    for i in range(0, races, batch):
        Q, TH = map(np.asarray, run(sc["q0"][i:i + batch], sc["theta_r"][i:i + batch]))
        x = Q[:, :-1].reshape(Q.shape[0], -1, 2, 4)
        ok = np.isfinite(x).all(axis=(2, 3)) & np.isfinite(TH).all(axis=(2, 3))
        X.append(x[ok]), T.append(TH[ok])
        print(f"round {round_}: races {i + batch}/{races} ({time.perf_counter() - t0:.0f} s)", flush=True)
    X, T = np.concatenate(X), np.concatenate(T)
    stats = dict(ticks=int(len(X)), inside_share=float(np.mean(T[:, 0, 2] > 0)),
                 outside_share=float(np.mean(T[:, 0, 3] > 0)), follow_share=float(np.mean(T[:, 0, 1] > 0)))
    return X, T, stats


def main():
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    races = int(sys.argv[2]) if len(sys.argv) > 2 else 50
    out = pathlib.Path(sys.argv[3] if len(sys.argv) > 3 else "runs/wdagger")
    ref0 = pathlib.Path("runs/wclone/mlp_ig")
    data = pathlib.Path("bags/expert")
    out.mkdir(parents=True, exist_ok=True)
    manifest, episodes = load_dataset(data)
    ccfg = CollectConfig.from_json(manifest["config"])
    track = race_track(ccfg.track)
    ck = load_checkpoint(ref0, "mlp_ig")
    pred = ck.predictor()
    tr_ids, va_ids = split_episodes(len(episodes), 0.2, 0)
    Xtr, Ttr = expert_ticks(data, manifest, episodes, tr_ids)
    Xva, Tva = expert_ticks(data, manifest, episodes, va_ids)
    side = {k: v for k, v in ck.config.items() if k not in ("sha256", "format", "version", "model", "params_file",
                                                             "selection", "summary")}
    params = ck.params
    log = []
    for r in range(1, rounds + 1):
        f = out / f"round{r}.npz"
        if f.is_file():
            z = np.load(f, allow_pickle=False)
            X, T, stats = z["X"], z["T"], json.loads(str(z["stats"]))
        else:
            X, T, stats = labelled_states(pred, params, ccfg, r, races)
            tmp = f.with_name(f.name + ".tmp.npz")
            np.savez(tmp, X=X, T=T, stats=json.dumps(stats))
            tmp.replace(f)
        print(f"round {r}: {stats}", flush=True)
        Xtr = jnp.concatenate([Xtr, jnp.asarray(X)])
        Ttr = jnp.concatenate([Ttr, jnp.asarray(T)])
        ck_dir = out / f"r{r}" / "mlp_ig"
        if (ck_dir / "model.json").is_file():
            params = load_checkpoint(ck_dir, "mlp_ig").params
            log.append(dict(round=r, **stats, resumed=True))
            continue
        best, best_val, hist = fit(pred, track, Xtr, Ttr, Xva, Tva)
        params = jax.device_get(best)
        save_checkpoint(ck_dir, "mlp_ig", params, dict(side, summary=dict(
            best_val=best_val, dagger_round=r, train_ticks=int(len(Xtr)),
            note="weight clone with DAgger (docs/results/experiments/wdagger/wdagger.py), not an inverse game")))
        log.append(dict(round=r, **stats, best_val=best_val, train_ticks=int(len(Xtr)), epochs=len(hist)))
        (out / "log.json").write_text(json.dumps(log, indent=1))


if __name__ == "__main__":
    main()

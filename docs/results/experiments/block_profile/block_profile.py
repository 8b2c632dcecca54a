"""Is the rival's block weight identifiable from the expert data by the inverse game? (stop 40)

Both learners predict a rival block weight near 0-2 where the truth averages 17
(../rival_block_carry10_pdt0.2.txt). This profiles the inverse game's loss over the rival's
block weight with every other weight at its true value: the ego row is the expert's recorded
option weights at the window's start (/ego/cost_weights), the rival row its drawn lane
preference (manifest), the block b on a grid and at its true value. The windows are training's
(10 plan steps of 0.2 s, horizon 21, stride 10 ticks); only "interacting" windows (the ego 0-20 m
behind the rival at the start) are scored, where blocking acts. The loss is split into its rival
entries and its ego entries.

  .venv/bin/python docs/results/experiments/block_profile/block_profile.py [RACES] [DATA] [interacting|all] [recorded|mlp_ig]

Writes block_profile[_all].json and .txt beside itself.
"""
import json
import pathlib
import sys

from race_sim.jax_setup import configure

configure()
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from nnod_msgs_py.bag import BagReader  # noqa: E402
from nnod_msgs_py.topics import topic_name  # noqa: E402
from nnod_msgs_py.wrappers import LabelledVector  # noqa: E402
from nnod_planner.costs import option_mask  # noqa: E402
from nnod_planner.learning.data.bags import load_dataset  # noqa: E402
from nnod_planner.learning.data.config import CollectConfig, cost_params  # noqa: E402
from nnod_planner.learning.data.windows import interacting, make_windows, pad_windows, ticks_per_step  # noqa: E402
from nnod_planner.learning.learned_policy import load_model  # noqa: E402
from nnod_planner.learning.inverse_game import (Sigma, Window, _filled, forward_solve, game_for,  # noqa: E402
                                                lq_policy_rollout, masked_gaussian)
from nnod_planner.learning.data.config import DT_NS  # noqa: E402
from race_sim.track import load_track  # noqa: E402

HERE = pathlib.Path(__file__).parent
GRID = (0.0, 2.0, 5.0, 10.0, 15.0, 20.0, 30.0, 45.0)


def recorded_weights(path, n_ticks):
    """theta [S, N, K] of the expert's chosen game per tick (NaN where not recorded)."""
    mask = option_mask(2)
    th = np.full((n_ticks,) + mask.shape, np.nan)
    for m in BagReader(path).messages(topics=[topic_name("cost_weights", "ego")]):
        lv = LabelledVector.from_msg(m.msg, m.topic)
        k = int(round(lv.stamp_ns / DT_NS))
        if 0 <= k < n_ticks:
            row = np.zeros(mask.shape)
            row[mask] = lv.values
            th[k] = row
    return th


def main():
    n_races = int(sys.argv[1]) if len(sys.argv) > 1 else 30
    data = pathlib.Path(sys.argv[2] if len(sys.argv) > 2 else "bags/expert")
    which = sys.argv[3] if len(sys.argv) > 3 else "interacting"
    weights = sys.argv[4] if len(sys.argv) > 4 else "recorded"  # or mlp_ig: the shipped MLP-IG's theta(x_0)
    tag = ("" if which == "interacting" else f"_{which}") + ("" if weights == "recorded" else f"_{weights}")
    manifest, episodes = load_dataset(data)
    ccfg = CollectConfig.from_json(manifest["config"])
    track, cost = load_track(ccfg.track), cost_params(ccfg)
    every = ticks_per_step(ccfg.plan_dt)
    game = game_for("mlp_ig", 2, 21, 15, 5e-3, ccfg.plan_dt)  # training's forward solve
    sigma = Sigma()
    races = sorted(manifest["races"].values(), key=lambda r: r["index"])[:n_races]
    w = make_windows(episodes, 10, 10, list(range(n_races)), every)
    keep = interacting(w, track, 2) if which == "interacting" else np.ones(len(w), bool)
    w = pad_windows(w.take(np.flatnonzero(keep)), 21)
    S = episodes[0].u.shape[0]
    thetas = {i: recorded_weights(data / r["bag"], S) for i, r in enumerate(races)}
    base = np.stack([thetas[e][s] for e, s in zip(w.episode, w.start)])  # [B, N, K]: ego row recorded
    true_b = np.array([races[e]["rival_block"] for e in w.episode])
    ok = np.isfinite(base).all(axis=(1, 2))
    print(f"{len(w)} {which} windows from {n_races} races ({int((~ok).sum())} without recorded weights dropped)")
    idx = np.flatnonzero(ok)
    wj = Window(*(jnp.asarray(a[idx]) for a in (w.x, w.mask_x, w.u, w.mask_u)))
    base, true_b, ep = base[idx], true_b[idx], w.episode[idx]
    rival_x = jnp.tile(jnp.arange(8) >= 4, 1)
    cols = list(GRID) + ["true"]
    if weights != "recorded":  # every weight the learner's own, the block on the grid / true / its own
        pred, par, _ = load_model(weights, None)
        base = np.asarray(jax.jit(jax.vmap(lambda q: pred.theta(par, track, q)))(
            jnp.asarray(w.x[idx, 0].reshape(-1, 2, 4))))
        own_b = base[:, 1, 0].copy()
        cols.append("own")
        print(f"{weights}: own block mean {own_b.mean():.2f}, ego row mean {base[:, 0, :4].mean(0).round(2).tolist()}")

    @jax.jit
    def losses(win, theta):
        Qf, U0 = _filled(game, track, win)
        sol = forward_solve(game, track, cost, Qf[0], theta, None, U0)
        Qp, Up = lq_policy_rollout(game, track, cost, sol, Qf[0], theta, None)
        riv = win._replace(mask_x=win.mask_x & rival_x, mask_u=win.mask_u.at[:, 0].set(False))
        ego = win._replace(mask_x=win.mask_x & ~rival_x, mask_u=win.mask_u.at[:, 1].set(False))
        (sa, na), (sr, nr), (se, ne) = (masked_gaussian(Qp, Up, v, sigma) for v in (win, riv, ego))
        return jnp.stack([sa, sr, se]), jnp.stack([na, nr, ne])

    batched = jax.jit(jax.vmap(losses))
    L = np.zeros((len(cols), len(idx), 3))
    n_obs = None
    for j, b in enumerate(cols):
        th = base.copy()
        th[:, 1, 0] = true_b if b == "true" else (own_b if b == "own" else b)
        s, n = batched(wj, jnp.asarray(th))
        L[j], n_obs = np.asarray(s), np.asarray(n)
        print(f"block {b}: mean NLL all {L[j, :, 0].sum() / n_obs[:, 0].sum():.4f}  "
              f"rival {L[j, :, 1].sum() / n_obs[:, 1].sum():.4f}  ego {L[j, :, 2].sum() / n_obs[:, 2].sum():.4f}",
              flush=True)
    # per race: the grid block that minimises the summed loss of its windows
    lines = [f"Inverse-game loss over the rival's block weight, every other weight {'true' if weights == 'recorded' else weights + ' (shipped) of x_0'} ({len(idx)} {which} "
             f"windows of the first {n_races} races of {data}; training's windows and forward solve)",
             "block     NLL all  rival    ego"]
    for j, b in enumerate(cols):
        lines.append(f"{str(b):8s}  {L[j, :, 0].sum() / n_obs[:, 0].sum():.4f}  "
                     f"{L[j, :, 1].sum() / n_obs[:, 1].sum():.4f}  {L[j, :, 2].sum() / n_obs[:, 2].sum():.4f}")
    out = {"grid": cols, "windows": len(idx), "races": n_races, "per_race": {}}
    best_all, best_riv, truth = [], [], []
    for e in np.unique(ep):
        sel = ep == e
        tot = L[:len(GRID), sel].sum(axis=1)  # [G, 3]
        best_all.append(GRID[int(np.argmin(tot[:, 0]))])
        best_riv.append(GRID[int(np.argmin(tot[:, 1]))])
        truth.append(float(races[e]["rival_block"]))
        out["per_race"][int(e)] = {"true": truth[-1], "windows": int(sel.sum()), "loss_all": tot[:, 0].tolist(),
                                   "loss_rival": tot[:, 1].tolist(), "loss_ego": tot[:, 2].tolist()}
    ba, br, tr = map(np.asarray, (best_all, best_riv, truth))
    lines.append(f"per race ({len(tr)} with {which} windows), the grid block minimising the loss: all entries "
                 f"mean {ba.mean():.1f}, correlation with the truth {np.corrcoef(ba, tr)[0, 1]:+.2f}; rival entries "
                 f"mean {br.mean():.1f}, correlation {np.corrcoef(br, tr)[0, 1]:+.2f}; truth mean {tr.mean():.1f}")
    print("\n".join(lines))
    out["lines"] = lines
    (HERE / f"block_profile{tag}.json").write_text(json.dumps(out))
    (HERE / f"block_profile{tag}.txt").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()

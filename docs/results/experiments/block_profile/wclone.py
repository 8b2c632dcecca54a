"""Weight cloning (stop 40, RULE_wclone.txt): MLP-IG's network regressed on the expert's recorded
cost weights instead of trained through the inverse game.

Every tick of the training races gives (x_t, theta_t): theta_t [N, K] is /ego/cost_weights, the
weights of the expert's chosen game (its option's ego row, the rival's true row). The network,
features and normalisation are those of REF (an inverse-game MLP-IG checkpoint on the same data);
the loss is the squared error of the active weights, scaled 1 for the ego's and the rival's lane
slots and 10 for the rival's block; AdamW 1e-3, weight decay 1e-4, batch 256, early stopping
(patience 5) on the validation races (the 80/20 split of nnod-train, seed 0). Writes an mlp_ig
checkpoint to OUT/mlp_ig.

  .venv/bin/python docs/results/experiments/block_profile/wclone.py [REF] [OUT] [SEED]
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
import optax  # noqa: E402

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from block_profile import recorded_weights  # noqa: E402
from nnod_planner.costs import option_mask  # noqa: E402
from nnod_planner.learning.checkpoint import load_checkpoint, save_checkpoint  # noqa: E402
from nnod_planner.learning.data.bags import load_dataset  # noqa: E402
from nnod_planner.learning.train import split_episodes  # noqa: E402
from race_sim.track import load_track  # noqa: E402

SCALE = np.array([[1.0, 1.0, 1.0, 1.0], [10.0, 1.0, 1.0, 1.0]])


def expert_ticks(data, manifest, episodes, ids):
    """(X [M, N, 4], T [M, N, K]): the states and recorded weights of every tick of races `ids`."""
    races = sorted(manifest["races"].values(), key=lambda r: r["index"])
    S = episodes[0].u.shape[0]
    X, T = [], []
    for i in ids:
        th = recorded_weights(data / races[i]["bag"], S)
        x = episodes[i].x[:-1].reshape(S, 2, 4)
        ok = np.isfinite(th).all(axis=(1, 2)) & np.isfinite(x).all(axis=(1, 2))
        X.append(x[ok]), T.append(th[ok])
    return jnp.asarray(np.concatenate(X)), jnp.asarray(np.concatenate(T))


def fit(pred, track, Xtr, Ttr, Xva, Tva, seed=0, epochs=60, patience=5):
    """The regression of the module docstring from a fresh init -> (best params, best val loss,
    history); X [M, N, 4] states, T [M, N, K] recorded weights."""
    mask = jnp.asarray(option_mask(2))
    scale = jnp.asarray(SCALE)

    def loss(params, X, T):
        th = jax.vmap(lambda q: pred.theta(params, track, q))(X)
        r = jnp.where(mask, (th - T) / scale, 0.0)
        return jnp.sum(r * r) / (X.shape[0] * jnp.sum(mask))

    params = pred.init(jax.random.PRNGKey(seed))
    tx = optax.adamw(1e-3, weight_decay=1e-4)
    opt = tx.init(params)

    @jax.jit
    def step(params, opt, X, T):
        v, g = jax.value_and_grad(loss)(params, X, T)
        upd, opt = tx.update(g, opt, params)
        return optax.apply_updates(params, upd), opt, v

    val = jax.jit(loss)
    rng = np.random.default_rng(seed)
    best, best_val, bad, hist = params, float(val(params, Xva, Tva)), 0, []
    print(f"epoch 0: val {best_val:.4f}", flush=True)
    t0 = time.perf_counter()
    for epoch in range(1, epochs + 1):
        perm = rng.permutation(len(Xtr))
        tl = []
        for k in range(0, len(perm) - 255, 256):
            b = perm[k:k + 256]
            params, opt, v = step(params, opt, Xtr[b], Ttr[b])
            tl.append(float(v))
        v = float(val(params, Xva, Tva))
        hist.append(dict(epoch=epoch, train=float(np.mean(tl)), val=v))
        print(f"epoch {epoch}: train {np.mean(tl):.4f} val {v:.4f} ({time.perf_counter() - t0:.0f} s)", flush=True)
        if v < best_val:
            best, best_val, bad = params, v, 0
        else:
            bad += 1
            if bad >= patience:
                break
    return best, best_val, hist


def main():
    ref = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "runs/carry/setmlp/mlp_ig")
    out = pathlib.Path(sys.argv[2] if len(sys.argv) > 2 else "runs/wclone")
    seed = int(sys.argv[3]) if len(sys.argv) > 3 else 0  # init and batch order
    data = pathlib.Path("bags/expert")
    manifest, episodes = load_dataset(data)
    ck = load_checkpoint(ref, "mlp_ig")
    pred = ck.predictor()
    track = load_track(manifest["config"]["track"])
    tr_ids, va_ids = split_episodes(len(episodes), 0.2, 0)
    Xtr, Ttr = expert_ticks(data, manifest, episodes, tr_ids)
    Xva, Tva = expert_ticks(data, manifest, episodes, va_ids)
    print(f"{len(Xtr)} training ticks, {len(Xva)} validation ticks", flush=True)
    best, best_val, hist = fit(pred, track, Xtr, Ttr, Xva, Tva, seed=seed)
    side = {k: v for k, v in ck.config.items() if k not in ("sha256", "format", "version", "model", "params_file",
                                                             "selection")}
    side["summary"] = dict(best_val=best_val, note="weight cloning (docs/results/experiments/block_profile/wclone.py): "
                                                   "regressed on the expert's recorded weights, not an inverse game")
    save_checkpoint(out / "mlp_ig", "mlp_ig", jax.device_get(best), side)
    (out / "wclone_history.json").write_text(json.dumps(hist, indent=1))
    # how the clone's weights look on the validation ticks (means), against the recorded ones
    th = np.asarray(jax.jit(jax.vmap(lambda q: pred.theta(best, track, q)))(Xva))
    print("validation mean weights, clone:   ego", th[:, 0, :4].mean(0).round(2).tolist(), "rival", th[:, 1, :3].mean(0).round(2).tolist())
    Tn = np.asarray(Tva)
    print("validation mean weights, expert:  ego", Tn[:, 0, :4].mean(0).round(2).tolist(), "rival", Tn[:, 1, :3].mean(0).round(2).tolist())
    b_c, b_t = th[:, 1, 0], Tn[:, 1, 0]
    print(f"rival block per tick: correlation clone vs truth {np.corrcoef(b_c, b_t)[0, 1]:+.2f}")
    lane = Tn[:, 0, 2] > 0
    print(f"ego inside weight, ticks on the inside option: clone mean {th[lane, 0, 2].mean():.2f}; "
          f"others {th[~lane, 0, 2].mean():.2f}")


if __name__ == "__main__":
    main()

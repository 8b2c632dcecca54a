"""The expert's decision learned as a classifier over its option sets (RULE.txt, option_clf).

  .venv/bin/python docs/results/experiments/clone_decides/option_clf.py fit IG_DIR OUT
  .venv/bin/python docs/results/experiments/clone_decides/option_clf.py eval IG_DIR OUT -- NNOD_EVAL_ARGS...

fit: 4 logits from MLP-IG's normalised features (IG_DIR's predictor), cross-entropy on the option
of every recorded tick of bags/expert; writes OUT/option_clf.msgpack and OUT/option_clf.json.
eval: registers the method option_clf (clone_decides.clone_snapped_policy with the most probable
option's weights; the rival row from IG_DIR's MLP-IG) and runs nnod-eval.
"""
import json
import pathlib
import sys

from race_sim.jax_setup import configure

configure()
import flax.linen as nn  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402
from flax import serialization  # noqa: E402

sys.path.insert(0, str(pathlib.Path(__file__).parent))
sys.path.insert(0, str(pathlib.Path(__file__).parents[1] / "block_profile"))
from clone_decides import clone_snapped_policy  # noqa: E402
from wclone import expert_ticks  # noqa: E402
from nnod_planner.evaluation import eval as nnod_eval  # noqa: E402
from nnod_planner.evaluation import methods  # noqa: E402
from nnod_planner.learning.data.bags import load_dataset  # noqa: E402
from nnod_planner.learning.expert import EXPERT_OPTIONS  # noqa: E402
from nnod_planner.learning.learned_policy import load_model  # noqa: E402
from nnod_planner.learning.train import split_episodes  # noqa: E402
from race_sim.track import load_track  # noqa: E402

W = np.array([w for _, w in EXPERT_OPTIONS])  # [C, 4]


class Classifier(nn.Module):
    @nn.compact
    def __call__(self, f):
        for _ in range(5):
            f = nn.relu(nn.Dense(256)(f))
        return nn.Dense(len(W))(f)


def fit(ig, out):
    out.mkdir(parents=True, exist_ok=True)
    data = pathlib.Path("bags/expert")
    manifest, episodes = load_dataset(data)
    track = load_track(manifest["config"]["track"])
    pred, _, _ = load_model("mlp_ig", ig)
    tr, va = split_episodes(len(episodes), 0.2, 0)

    def rows(ids):
        X, T = expert_ticks(data, manifest, episodes, ids)
        d = np.abs(np.asarray(T)[:, None, 0, :4] - W[None]).sum(-1)  # [M, C]
        ok = d.min(1) < 1e-6  # the recorded ego row is one option's
        F = np.asarray(jax.jit(jax.vmap(lambda q: pred._f(track, q)))(X))
        return jnp.asarray(F[ok]), jnp.asarray(d.argmin(1)[ok]), float(ok.mean())

    F, y, cov = rows(tr)
    Fv, yv, _ = rows(va)
    shares = np.bincount(np.asarray(y), minlength=len(W)) / len(y)
    print(f"{len(F)} training ticks ({cov:.3f} of them one option's), option shares {shares.round(3).tolist()}", flush=True)
    mod = Classifier()
    params = mod.init(jax.random.PRNGKey(0), F[:1])["params"]
    tx = optax.adamw(1e-3, weight_decay=1e-4)
    opt = tx.init(params)

    def loss(p, f, t):
        return optax.softmax_cross_entropy_with_integer_labels(mod.apply({"params": p}, f), t).mean()

    @jax.jit
    def step(p, o, f, t):
        v, g = jax.value_and_grad(loss)(p, f, t)
        upd, o = tx.update(g, o, p)
        return optax.apply_updates(p, upd), o, v

    val = jax.jit(loss)
    acc = jax.jit(lambda p, f, t: jnp.mean(jnp.argmax(mod.apply({"params": p}, f), -1) == t))
    rng = np.random.default_rng(0)
    best, best_v, bad, hist = params, float(val(params, Fv, yv)), 0, []
    for ep in range(1, 61):
        perm = rng.permutation(len(F))
        for k in range(0, len(perm) - 255, 256):
            b = perm[k:k + 256]
            params, opt, _ = step(params, opt, F[b], y[b])
        v, a = float(val(params, Fv, yv)), float(acc(params, Fv, yv))
        hist.append(dict(epoch=ep, val_ce=v, val_acc=a))
        print(f"epoch {ep}: val CE {v:.4f}, accuracy {a:.3f}", flush=True)
        if v < best_v:
            best, best_v, bad = params, v, 0
        else:
            bad += 1
            if bad >= 5:
                break
    (out / "option_clf.msgpack").write_bytes(serialization.to_bytes(jax.device_get(best)))
    (out / "option_clf.json").write_text(json.dumps(dict(
        best_val_ce=best_v, val_acc=float(acc(best, Fv, yv)), train_ticks=int(len(F)),
        option_shares=shares.tolist(), majority_val_acc=float(np.mean(np.asarray(yv) == np.argmax(shares))),
        history=hist), indent=1))


def evaluate(ig, out, rest):
    def option_clf(game, car, ctx):
        p_r, w_r, _ = load_model("mlp_ig", ig, plan_dt=game.dt)
        F = int(p_r.norm.mean.shape[0])
        tmpl = Classifier().init(jax.random.PRNGKey(0), jnp.zeros((F,)))["params"]
        P = serialization.from_bytes(tmpl, (out / "option_clf.msgpack").read_bytes())
        P = jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.result_type(float)), P)
        Wj = jnp.asarray(W, jnp.result_type(float))

        def ego_row(track, q):
            return Wj[jnp.argmax(Classifier().apply({"params": P}, p_r._f(track, q).astype(Wj.dtype)))]

        return clone_snapped_policy(game, ctx.cost, lambda track, q: p_r.theta(w_r, track, q), ego_row)

    methods.METHODS.update(option_clf=option_clf)
    return nnod_eval.main(rest)


if __name__ == "__main__":
    ig, out = sys.argv[2], pathlib.Path(sys.argv[3])
    if sys.argv[1] == "fit":
        fit(ig, out)
    else:
        sys.exit(evaluate(ig, out, sys.argv[sys.argv.index("--") + 1:]))

"""Fit variants of E2E-BC's regression offline; report the best validation NLL per variant.
Usage: bc_fit.py DATA.npz [VARIANT ...] (bc_floor.py writes DATA.npz)."""
import sys, json
import numpy as np, jax, jax.numpy as jnp, optax
import flax.linen as nn
d = np.load(sys.argv[1])
F, U, W, R, B = d["F"], d["U"], d["W"], d["R"], d["B"]
ok = np.isfinite(U).all(1) & np.isfinite(F).all(1)
# tick index within race
tick = np.zeros(len(R), int)
for r in np.unique(R):
    idx = np.where(R == r)[0]; tick[idx] = np.arange(len(idx))
def lag(A, L):
    out = np.empty_like(A)
    for r in np.unique(R):
        idx = np.where(R == r)[0]
        src = np.maximum(np.arange(len(idx)) - L, 0)
        out[idx] = A[idx[src]]
    return out
Wf = np.nan_to_num(W)
Up = np.nan_to_num(lag(np.nan_to_num(U), 1))
H5, H10 = F - lag(F, 5), F - lag(F, 10)
variants = {
    "base": F,
    "hist": np.concatenate([F, H5, H10], 1),
    "option(oracle)": np.concatenate([F, Wf], 1),
    "rival_draw(oracle)": np.concatenate([F, B], 1),
    "hist+option": np.concatenate([F, H5, H10, Wf], 1),
    "prev_u": np.concatenate([F, Up], 1),
}
sel = sys.argv[2:] or list(variants)
sig = np.array([1.0, 0.02], np.float32)
tr = ok & (R < 80); va = ok & (R >= 80)
class MLP(nn.Module):
    @nn.compact
    def __call__(self, x):
        for _ in range(5):
            x = nn.relu(nn.Dense(256)(x))
        return nn.Dense(2)(x)
res = {}
for name in sel:
    X = variants[name].astype(np.float32)
    mu, sd = X[tr].mean(0), X[tr].std(0) + 1e-3
    Xn = (X - mu) / sd
    m = MLP(); key = jax.random.PRNGKey(0)
    p = m.init(key, Xn[:1])
    opt = optax.adamw(1e-3, weight_decay=1e-4); st = opt.init(p)
    Ut = (np.nan_to_num(U) / sig).astype(np.float32)
    def loss(p, x, y): return 0.5 * jnp.mean(jnp.sum((m.apply(p, x) - y) ** 2, -1)) / 2
    @jax.jit
    def step(p, st, x, y):
        l, g = jax.value_and_grad(loss)(p, x, y); upd, st = opt.update(g, st, p); return optax.apply_updates(p, upd), st, l
    vl = jax.jit(loss)
    itr = np.where(tr)[0]; rng = np.random.default_rng(0); best = (1e9, -1); curve = []
    for ep in range(30):
        rng.shuffle(itr)
        for i in range(0, len(itr) - 255, 256):
            b = itr[i:i + 256]; p, st, _ = step(p, st, Xn[b], Ut[b])
        v = float(vl(p, Xn[va], Ut[va])); t = float(vl(p, Xn[tr], Ut[tr])); curve.append((round(t, 3), round(v, 3)))
        best = min(best, (v, ep))
    res[name] = dict(best_val=round(best[0], 3), epoch=best[1], curve=curve[::5])
    print(name, res[name], flush=True)
print(json.dumps(res, indent=1))

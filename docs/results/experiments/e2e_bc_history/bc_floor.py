"""E2E-BC's validation-loss floor: which unseen quantity would lower it? Offline regressions of
the expert's ego controls on the shipped features plus (a) history deltas, (b) the expert's
option (oracle), (c) the rival's drawn block weight (oracle).
Usage: bc_floor.py bags/expert OUT.npz (then bc_fit.py OUT.npz)"""
import sys, json, time
from race_sim.jax_setup import configure
configure(float64=False)
import jax, jax.numpy as jnp, numpy as np, optax
import flax.linen as nn
from nnod_planner.learning import data
from nnod_planner.learning.networks import features
from nnod_msgs_py.bag import BagReader

folder = sys.argv[1]
man, eps = data.load_dataset(folder)
track = data.race_track(man["config"]["track"]) if "track" in man["config"] else None
print("config track", man["config"].get("track"))
names = sorted(man["races"])
F_all, U_all, OPT, BLK, RID = [], [], [], [], []
feat = jax.jit(lambda q: features(track, q, ahead=True))
for r, (name, e) in enumerate(zip(names, eps)):
    S = e.u.shape[0]
    f = np.asarray(feat(jnp.asarray(e.x[:S].reshape(S, 2, 4))))
    # expert option per tick from /ego/cost_weights
    w = np.full((S, 4), np.nan)
    for m in BagReader(f"{folder}/{name}").messages(topics=["/ego/cost_weights"]):
        k = int(round((m.msg.header.stamp.sec * 1e9 + m.msg.header.stamp.nanosec) / 1e8))
        if 0 <= k < S:
            w[k] = np.asarray(m.msg.position)[:4]
    meta = man["races"][name]
    F_all.append(f); U_all.append(e.u[:, 0]); OPT.append(w); RID.append(np.full(S, r))
    BLK.append(np.tile([meta["rival_block"], meta["rival_lane"] * (1 if meta["rival_side"] == "inside" else -1)], (S, 1)))
print("example meta keys", list(man["races"][names[0]].keys()))
F = np.concatenate(F_all); U = np.concatenate(U_all); W = np.concatenate(OPT); R = np.concatenate(RID)
print("samples", F.shape, "weights rows finite", np.isfinite(W).all(1).mean(), "uniq weight rows", len(np.unique(np.round(W[np.isfinite(W).all(1)], 3), axis=0)))
B = np.concatenate(BLK)
np.savez(sys.argv[2], F=F, U=U, W=W, R=R, B=B)

"""Where and how do trained E2E-BC candidates crash? 10 validation races (seed 7) per candidate."""
import sys
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
from flax import serialization
from race_sim import track as trk
from race_sim.runner import run_race
from nnod_planner.costs import CostParams
from nnod_planner.evaluation.eval import draw_trials
from nnod_planner.planner_step import game_policy
from nnod_planner.racing_game import RacingGame
from nnod_planner.learning.learned_policy import load_model, model_policy
from nnod_planner.learning.networks import prior_params

ck = sys.argv[1]
pred, params, _ = load_model("e2e_bc", ck)
blob = open(f"{ck}/state.msgpack", "rb").read()
import optax
restored = serialization.msgpack_restore(blob)
best = jax.tree_util.tree_map(jnp.asarray, restored["best"])
last = jax.tree_util.tree_map(jnp.asarray, restored["params"])
track = trk.load_track("default")
game = RacingGame()
cost = CostParams(v_scale=jnp.array([0.7, 0.55]))
q0s, thetas, _ = draw_trials(7, 10, track, "id", 2)
pol = (model_policy(pred, None, game, 0, cost), game_policy(game, 1, None, cost))

@jax.jit
def run(p, q0, th):
    return run_race(track, q0, pol, 200, params=(p, th))

for name, p in [("best", best), ("last", last)]:
    print("==", name)
    for i in range(10):
        r = run(p, q0s[i], thetas[i])
        ev = r.events
        col = np.asarray(ev.collision)[:, 0]; off = np.asarray(ev.off_track)[:, 0]
        q = np.asarray(r.q); u = np.asarray(r.u)
        s, e, _ = trk.frenet_pose(track, jnp.asarray(q[..., :2]), jnp.asarray(q[..., 2]))
        s, e = np.asarray(s), np.asarray(e)
        ds = np.asarray(trk.wrap_ds(track, jnp.asarray(s[:, 0] - s[:, 1])))
        k = int(np.argmax(col | off)) if (col | off).any() else -1
        if k < 0:
            print(f"race {i}: clean, end ds {ds[-1]:.1f}")
            continue
        kk = slice(max(k - 10, 0), k + 1, 2)
        print(f"race {i}: {'COLLIDE' if col[k] else 'OFF'} at t={k*0.1:.1f}s ds {ds[k]:.1f} de {e[k,0]-e[k,1]:.2f} e_ego {e[k,0]:.2f} v {q[k,0,3]:.1f}/{q[k,1,3]:.1f}")
        print("   ds", np.round(ds[kk], 1), "v_e", np.round(q[kk, 0, 3], 1), "v_r", np.round(q[kk, 1, 3], 1), "a", np.round(u[kk, 0, 0], 1), "de", np.round(e[kk, 0] - e[kk, 1], 1))

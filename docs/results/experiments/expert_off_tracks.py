"""Where and why does the expert leave the track? Trials 7, 41, 97 of the id evaluation (seed 0)."""
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
from race_sim import track as trk
from race_sim.runner import run_race
from nnod_planner.costs import CostParams
from nnod_planner.evaluation.trials import draw_trials
from nnod_planner.planner_step import game_policy
from nnod_planner.racing_game import RacingGame
from nnod_planner.learning.expert import expert_policy

track = trk.load_track("default")
game = RacingGame()
cost = CostParams(v_scale=jnp.array([0.7, 0.55]))
q0s, thetas, blocks = draw_trials(0, 100, track, "id", 2)
pol = (expert_policy(game, cost), game_policy(game, 1, None, cost))
run = jax.jit(lambda q0, th: run_race(track, q0, pol, 200, params=(th, th)))
for i in (7, 41, 97):
    r = run(q0s[i], thetas[i])
    off = np.asarray(r.events.off_track)[:, 0]
    k = int(np.argmax(off))
    q = np.asarray(r.q)
    s, e, dpsi = (np.asarray(a) for a in trk.frenet_pose(track, jnp.asarray(q[..., :2]), jnp.asarray(q[..., 2])))
    tp = trk.lookup(track, jnp.asarray(s[:, 0]))
    wl, wr, kap = np.asarray(tp.w_left), np.asarray(tp.w_right), np.asarray(tp.kappa)
    ds = np.asarray(trk.wrap_ds(track, jnp.asarray(s[:, 0] - s[:, 1])))
    info = r.info[0]
    opt = np.asarray(info.option) if hasattr(info, "option") else None
    print(f"trial {i} block {float(blocks[i]):.1f}: off at t={k*0.1:.1f}s s={s[k,0]:.0f} kappa={kap[k]:.4f} ds={ds[k]:.1f}")
    sl = slice(max(k - 30, 0), k + 1, 3)
    print("  e_ego", np.round(e[sl, 0], 1), "\n  w_left", np.round(wl[sl], 1), "w_right", np.round(wr[sl], 1))
    print("  e_riv", np.round(e[sl, 1], 1), "\n  v_e", np.round(q[sl, 0, 3], 1), "v_r", np.round(q[sl, 1, 3], 1), "ds", np.round(ds[sl], 1))
    print("  steer", np.round(np.asarray(r.u)[sl, 0, 1], 3), "accel", np.round(np.asarray(r.u)[sl, 0, 0], 1))
    if opt is not None:
        print("  option", opt[sl])
    print("  info fields", info._fields if hasattr(info, "_fields") else type(info))

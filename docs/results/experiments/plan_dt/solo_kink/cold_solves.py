from race_sim.jax_setup import configure
configure(float64=True)
import numpy as np, jax, jax.numpy as jnp
from race_sim.track import load_track
from race_sim import track as trk
from nnod_planner.evaluation.lap import run_lap
from nnod_planner.racing_game import RacingGame
from nnod_planner.costs import CostParams, default_weights
tr = load_track("thunderhill")
summ, res, _ = run_lap(tr, "game", v_scale=0.7, plan_dt=0.2)
Q = np.asarray(res.q)
s_all = np.asarray(trk.frenet(tr, jnp.asarray(Q[:, 0, :2]))[0])
cost = CostParams(v_scale=jnp.array([0.7]))
th = jnp.asarray(default_weights(1))
for k in [1440, 1460, 1470, 1480, 1490]:
    q = jnp.asarray(Q[k])
    print(f"tick {k} s={s_all[k]:.1f} v={Q[k,0,3]:.2f}")
    for dt, H in ((0.2, 21), (0.1, 21), (0.2, 11)):
        for it in (15, 300):
            g = RacingGame(n_cars=1, horizon=H, dt=dt, max_iter=it)
            U0 = g.initial_controls(tr, q)
            sol = g.solve(tr, q, th, U0, cost)
            X = np.asarray(sol.X)
            v = X[:, 3]
            J = float(np.asarray(sol.costs).sum())
            print(f"   dt={dt} H={H} it={it:3d}: iters={int(sol.iterations)} conv={bool(sol.converged)} v_plan[0,5,10,-1]={v[0]:.1f},{v[5]:.1f},{v[min(10,H)]:.1f},{v[-1]:.1f} a0={float(sol.U[0,0,0]):.2f} J={J:.1f}")

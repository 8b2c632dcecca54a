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
cost = CostParams(v_scale=jnp.array([0.7]))
th = jnp.asarray(default_weights(1)); th2 = th  # overtake unused solo
q = jnp.asarray(Q[1480])
for H in (21, 11):
    g = RacingGame(n_cars=1, horizon=H, dt=0.2)
    sol = g.solve(tr, q, th, g.initial_controls(tr, q), cost)
    X = np.asarray(sol.X)[:, :4]; U = np.asarray(sol.U)[:, 0]
    s, e = trk.frenet(tr, jnp.asarray(X[:, :2])); tp = trk.lookup(tr, s)
    print("H", H, "J", float(sol.costs[0]))
    for t in range(0, H + 1, 2):
        print(f"  t={t*0.2:4.1f} s={float(s[t]):7.1f} e={float(e[t]):5.2f} e_race={float(tp.e_race[t]):5.2f} e_in={0.5*float(tp.e_race[t]+tp.w_left[t]):5.2f} wl-1={float(tp.w_left[t])-1:5.2f} v={X[t,3]:5.2f} vref*.7={0.7*float(tp.v_ref[t]):5.2f}" + (f" a={U[t,0]:6.2f} d={U[t,1]:6.3f}" if t < H else ""))

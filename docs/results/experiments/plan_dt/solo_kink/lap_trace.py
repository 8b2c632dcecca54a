import sys
from race_sim.jax_setup import configure
configure(float64=True)
import numpy as np, jax.numpy as jnp
from race_sim.track import load_track
from race_sim import track as trk
from nnod_planner.evaluation.lap import run_lap
tr = load_track("thunderhill")
pdt = float(sys.argv[1]); H = int(sys.argv[2]) if len(sys.argv) > 2 else 21
summ, res, _ = run_lap(tr, "game", v_scale=0.7, plan_dt=pdt, horizon=H)
q = np.asarray(res.q)[:, 0]
s, e = trk.frenet(tr, jnp.asarray(q[:, :2])); s = np.asarray(s); e = np.asarray(e)
u = np.asarray(res.u)[:, 0] if hasattr(res, "u") else None
print("min speed", summ["min_speed_mps"], "recoveries", summ["stall_recoveries"], "lap", summ["lap_time_s"])
idx = np.where((s > 2340) & (s < 2400))[0]
tp = trk.lookup(tr, jnp.asarray(s[idx]))
for i in idx[::5]:
    j = list(idx).index(i)
    print(f"t={i*0.1:6.1f} s={s[i]:7.1f} e={e[i]:5.2f} e_race={float(tp.e_race[j]):5.2f} wl={float(tp.w_left[j]):4.1f} wr={float(tp.w_right[j]):4.1f} v={q[i,3]:5.2f} vref={float(tp.v_ref[j]):5.2f}" + (f" a={u[i,0]:6.2f} d={u[i,1]:6.3f}" if u is not None else ""))

from race_sim.jax_setup import configure
configure(float64=True)
import numpy as np, jax.numpy as jnp
from race_sim.track import load_track
from race_sim import track as trk
def radius(xy, ds):
    d1 = np.gradient(xy, axis=0) / ds; d2 = np.gradient(d1, axis=0) / ds
    k = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.maximum(np.hypot(*d1.T) ** 3, 1e-9)
    return k
for name in ["thunderhill", "default", "monza", "spa", "silverstone", "catalunya", "hockenheim"]:
    try: tr = load_track(name)
    except Exception as e: print(name, e); continue
    ds = 0.5; s = jnp.arange(0, float(tr.length), ds)
    tp = trk.lookup(tr, s)
    out = {}
    for lab, e in (("race", tp.e_race), ("in", 0.5 * (tp.e_race + tp.w_left)), ("out", 0.5 * (tp.e_race - tp.w_right)), ("centre", 0 * tp.e_race)):
        k = radius(np.asarray(trk.to_xy(tr, s, e)), ds)
        i = np.argmax(np.abs(k)); out[lab] = (1 / np.abs(k).max(), float(s[i]))
    print(name, {k: (round(v[0], 1), round(v[1])) for k, v in out.items()})

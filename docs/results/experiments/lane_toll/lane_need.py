"""Lateral acceleration each passing lane needs at 0.7 v_ref, its curvature averaged over W m: python lane_need.py default thunderhill ... (README.txt)."""
import numpy as np, sys
from race_sim.jax_setup import configure
configure(float64=True)
from race_sim import track as trk
from race_sim.reference import path_geometry, KAPPA_MAX
SIG = 0.7
def smooth(k, n):
    if n <= 1: return k
    ker = np.ones(n)/n
    kk = np.concatenate([k[-n:], k, k[:n]])
    return np.convolve(kk, ker, mode="same")[n:-n]
for name in sys.argv[1:]:
    t = trk.load_track(name)
    xy=np.asarray(t.xy);h=np.asarray(t.heading);er=np.asarray(t.e_race);v=np.asarray(t.v_ref);ds=float(t.ds)
    wl=np.asarray(t.w_left);wr=np.asarray(t.w_right); s=np.arange(len(er))*ds
    _, kr, _ = path_geometry(xy, h, er)
    for side, tgt, cur in (("in", 0.5*(er+wl), np.asarray(t.lane_in)), ("out", 0.5*(er-wr), np.asarray(t.lane_out))):
        _, k, _ = path_geometry(xy, h, er + cur*(tgt-er))
        row=[]
        for W in (0, 10, 20, 40):
            n = max(int(round(W/ds)),1)
            ks = smooth(k, n); krs = smooth(kr, n)
            a = np.abs(ks)*(SIG*v)**2
            j = int(np.argmax(a))
            excess = (np.abs(ks)-np.abs(krs))*(SIG*v)**2
            row.append(f"W{W}: max {a.max():5.1f} @ {s[j]:6.0f} m, >4.5 on {np.sum(a>4.5)*ds:5.0f} m")
        print(f"{name:12s} {side:3s} ds={ds:.2f} | " + " | ".join(row))

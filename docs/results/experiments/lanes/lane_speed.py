"""Where a passing lane (Track.lane_in / lane_out) would need more than 4.5 m/s^2 of lateral acceleration at 0.7 of
the racing line's feasible speed v_ref (the race setting): usage python lane_speed.py default thunderhill ... (README.txt)."""
import numpy as np, sys
from race_sim.jax_setup import configure
configure(float64=True)
from race_sim import track as trk
from race_sim import reference as ref
from race_sim.reference import path_geometry, KAPPA_MAX
SIG, ALAT = 0.7, 4.5
for name in sys.argv[1:]:
    t = trk.load_track(name)
    xy=np.asarray(t.xy);h=np.asarray(t.heading);er=np.asarray(t.e_race);v=np.asarray(t.v_ref);ds=float(t.ds)
    wl=np.asarray(t.w_left);wr=np.asarray(t.w_right)
    lim = np.minimum(KAPPA_MAX, ALAT/(SIG*v)**2)
    for side, tgt, cur in (("in", 0.5*(er+wl), np.asarray(t.lane_in)), ("out", 0.5*(er-wr), np.asarray(t.lane_out))):
        _, k, _ = path_geometry(xy, h, er + cur*(tgt-er))
        over = np.abs(k) > lim + 1e-9
        print(f"{name:12s} {side:3s}: current lane exceeds speed-limit curvature on {over.sum()*ds:6.1f} m (worst a_lat at 0.7 v_ref {np.max(np.abs(k)*(SIG*v)**2):.1f} m/s^2), pulled now {np.mean(cur<1)*100:.1f} %")

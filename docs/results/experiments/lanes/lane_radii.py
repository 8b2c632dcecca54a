"""Tightest radius of each passing lane as the planner plays it (Track.lane_in / lane_out), per track."""
import numpy as np, time
from race_sim import track as trk
from race_sim.reference import path_geometry
for name in ["default", "thunderhill", "Catalunya", "Monza", "Silverstone", "Spa", "Spielberg"] + [f"random:{k}" for k in range(5)]:
    t0 = time.time(); t = trk.load_track(name); dt = time.time() - t0
    xy, h = np.asarray(t.xy), np.unwrap(np.asarray(t.heading))
    er, wl, wr = np.asarray(t.e_race), np.asarray(t.w_left), np.asarray(t.w_right)
    li, lo = np.asarray(t.lane_in), np.asarray(t.lane_out)
    out = [f"{name} ({dt:.1f} s)"]
    for lab, e, a in (("inside", er + li * 0.5 * (wl - er), li), ("outside", er - lo * 0.5 * (er + wr), lo)):
        _, k, _ = path_geometry(xy, h, e)
        j = int(np.argmax(np.abs(k)))
        out.append(f"{lab} min R {1/abs(k[j]):6.1f} m, pulled on {np.mean(a < 1)*100:4.1f} % (min alpha {a.min():.2f})")
    print(" | ".join(out))

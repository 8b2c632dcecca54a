import sys, time
from race_sim.jax_setup import configure
configure(float64=sys.argv[2] == "64")
import jax, jax.numpy as jnp, numpy as np
import nnod_planner; print(nnod_planner.__file__)
sys.path.insert(0, "/work/main/benchmarks")
import bench_planner as bp
from race_sim import track as trk
track = trk.load_track("thunderhill")
out = {}
for start in ("moving", "klgame"):
    # capture the trajectory of states: patch to record
    times, iters, conv = bp.receding(track, "nod", sys.argv[2] == "64", 200, start)
    out[start + "_iters"] = np.array(iters); out[start + "_t"] = np.array(times)
    out[start + "_end"] = np.asarray(bp.receding.klgame_end_speed) if start == "klgame" else np.zeros(())
    print(start, "median ms", np.median(times), "p99", np.percentile(times, 99), "iters median", np.median(iters))
np.savez(sys.argv[1], **out)

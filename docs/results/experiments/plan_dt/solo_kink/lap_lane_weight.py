import sys
from race_sim.jax_setup import configure
configure(float64=True)
import numpy as np
from race_sim.track import load_track
import nnod_planner.evaluation.methods as M
from nnod_planner.evaluation.lap import run_lap
lane = float(sys.argv[1]); pdt = float(sys.argv[2]); track = sys.argv[3] if len(sys.argv) > 3 else "thunderhill"
orig = M.ego_weights
def ew(n):
    th = orig(n); print("ego weights before", th[0]); th[0, 2] = lane; return th
M.ego_weights = ew
summ, res, _ = run_lap(load_track(track), "game", v_scale=0.7, plan_dt=pdt)
print(track, "inside", lane, "pdt", pdt, "min", summ["min_speed_mps"], "rec", summ["stall_recoveries"], "lap", summ["lap_time_s"], "ratio", summ["ratio_to_limit"], "off", summ["off_tracks"])

"""KLGame's notebook start (Thunderhill s = 2278 m, both at rest, rival 10 m ahead): closed loop, each car its
own game planner (planner_step.game_policy: warm start, guards, stall creep); the rows of README.txt: plan step
(s), the ego's guard (s), the ego's inside-lane weight, the rival's block weight. Run it with the code to measure
(midpoint or drivable lanes); a third argument 1 gives every planner the lane toll (lane_toll/README.txt)."""
import sys
import jax; jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp, numpy as np
from nnod_planner.costs import CostParams, default_weights
from nnod_planner.planner_step import game_policy, REASONS
from nnod_planner.racing_game import RacingGame
from race_sim import track as trk
from race_sim.runner import grid_start, run_race
track = trk.load_track(sys.argv[1] if len(sys.argv) > 1 else "thunderhill")
s0 = float(sys.argv[2]) if len(sys.argv) > 2 else 2278.0
TOLL = bool(int(sys.argv[3])) if len(sys.argv) > 3 else False
for pdt, guard, lane_in, blk in ((0.1, 0.0, 1.0, 30.0), (0.2, 1.0, 1.0, 30.0), (0.2, 1.0, 0.0, 30.0),
                                 (0.2, 1.0, 1.0, 0.0), (0.2, 1.0, 0.0, 0.0)):
    g_ego = RacingGame(n_cars=2, horizon=21, opinion="fixed", dt=pdt, contact_guard=guard, lane_toll=TOLL)
    g_riv = RacingGame(n_cars=2, horizon=21, opinion="fixed", dt=pdt, lane_toll=TOLL)
    cost = CostParams(v_scale=jnp.array([0.7, 0.55]))
    th = jnp.asarray(default_weights(2))
    th_r = th.at[1, 0].set(blk).at[0, 2].set(lane_in)  # ego row (0, 0, 1, 0): the fixed-weight game's inside lane
    ego = game_policy(g_ego, 0, th_r, cost); rival = game_policy(g_riv, 1, th_r, cost)
    q0 = grid_start(track, s0, jnp.array([0.0, 10.0]), jnp.zeros(2), jnp.zeros(2))
    res = run_race(track, q0, (ego, rival), 400, 0.1)
    v = np.asarray(res.q)[:, :, 3]
    reasons = np.asarray(res.info[0].reason)
    names = {REASONS[i]: int((reasons == i).sum()) for i in np.unique(reasons)}
    rr = np.asarray(res.info[1].reason); rn = {REASONS[i]: int((rr == i).sum()) for i in np.unique(rr)}
    print(f"plan_dt {pdt} guard {guard} ego lane {lane_in} rival block {blk}: ego v every 2 s {np.round(v[::20, 0], 1).tolist()}")
    print(f"   rival v {np.round(v[::20, 1], 1).tolist()}  ego min v after 3 s {v[30:, 0].min():.2f}")
    print(f"   ego reasons {names}  rival reasons {rn}  collided {bool(res.final.collided[0])} off {bool(res.final.off_track[0])} progress {np.asarray(res.final.progress).round(1).tolist()}")

"""Why do both learned methods stop at the same places? Monza, first 600 ticks: the game ego
(a) solo with its weights, (b) solo with zero option weights, (c) with the ghost rival and its weights."""
import jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
from race_sim import track as trk
from race_sim.runner import run_race
from nnod_planner.costs import CostParams, default_weights
from nnod_planner.planner_step import game_policy
from nnod_planner.racing_game import RacingGame
from nnod_planner.evaluation.lap import start_state
from nnod_planner.evaluation.methods import ego_weights
tr = trk.load_track("Monza")
for label, ghost, zero in (("solo, game weights", False, False), ("solo, zero ego weights", False, True), ("ghost rival, game weights", True, False), ("ghost rival, zero ego weights", True, True)):
    q0 = start_state(tr, 0, 10.0, ghost)
    n = q0.shape[0]
    cost = CostParams(v_scale=jnp.array([0.7] + [0.55] * (n - 1)))
    g = RacingGame(n_cars=n)
    w = np.asarray(ego_weights(n)); 
    if zero: w = w.copy(); w[0] = 0.0
    pols = (game_policy(g, 0, w, cost),) + tuple(game_policy(g, k, default_weights(n), cost) for k in range(1, n))
    r = run_race(tr, q0, pols, 600)
    pos = np.asarray(r.position)[:, 0]; v = np.asarray(r.q)[:, 0, 3]
    off = np.asarray(r.events.off_track)[:, 0]
    print(f"{label:30s} progress after 60 s {pos[-1]-pos[0]:7.1f} m, min v after 10 s {v[100:].min():5.1f}, off-track ticks {int(off.sum())}")

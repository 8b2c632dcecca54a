"""Trace the endurance lap's collision (Neural NOD vs the block-30 rival, the branch defaults):
the same loop as nnod-endurance up to sim 90 s, then both cars' Frenet states, speeds and
controls over the 4 s before the first collision."""
import sys
import numpy as np
from race_sim.jax_setup import configure
configure(float64=True)
import jax.numpy as jnp
from race_sim import track as trk
from race_sim.race import init_race, respawn_passed
from race_sim.runner import grid_start, run_race
from nnod_planner.costs import CostParams, default_weights
from nnod_planner.planner_step import game_policy
from nnod_planner.racing_game import RacingGame
from nnod_planner.evaluation.methods import METHODS, EvalContext
from nnod_planner.evaluation import endurance as E

method = sys.argv[1] if len(sys.argv) > 1 else "neural_nod"
track = trk.load_track("thunderhill")
cost = CostParams(v_scale=jnp.array([0.7, 0.55]))
game = RacingGame(n_cars=2, horizon=21, dt=0.2)
ego = METHODS[method](game._replace(contact_guard=1.0), 0, EvalContext(2, cost, None))
rival = game_policy(game, 1, default_weights(2, 30.0), cost)
pols = (ego, rival)
a = E.build_parser().parse_args([])
def between(track, state):
    state, moved = respawn_passed(track, state, a.pass_margin, a.spawn_gap, a.start_speed)
    return state, jnp.stack([moved.any(), moved.any()])
q0 = grid_start(track, 0.0, jnp.array([0.0, a.spawn_gap]), jnp.zeros(2), jnp.full(2, a.start_speed))
state = init_race(track, q0); mems = tuple(p.init(None, q0, track) for p in pols)
Q, U, C, P, INFO = [], [], [], [], []
for _ in range(0, 2400, E.CHUNK):
    res = run_race(track, state.q, pols, E.CHUNK, 0.1, game.vehicle, start=state, memory=mems, between=between)
    state, mems = res.final, res.memory
    Q.append(np.asarray(res.states.q[1:])); U.append(np.asarray(res.u)); C.append(np.asarray(res.events.collision[:, 0]))
    P.append(np.asarray(res.states.progress[1:]))
    if np.concatenate(C).any():
        break
Q, U, C, P = map(np.concatenate, (Q, U, C, P))
k = int(np.flatnonzero(C)[0]); print(f"first collision at tick {k} (sim {0.1 * (k + 1):.1f} s)")
s, e = trk.frenet(track, jnp.asarray(Q[..., :2].reshape(-1, 2)))
s, e = np.asarray(s).reshape(-1, 2), np.asarray(e).reshape(-1, 2)
tp = trk.lookup(track, jnp.asarray(s[:, 0]))
print(" t(s)   s_ego    ds(ego-rival) e_ego  e_riv  v_ego  v_riv  a_ego  d_ego  a_riv  d_riv  w_l   w_r  dist")
for j in range(max(0, k - 40), k + 2):
    d = np.hypot(*(Q[j, 0, :2] - Q[j, 1, :2]))
    print(f"{0.1 * (j + 1):6.1f} {s[j, 0]:8.1f} {P[j, 0] - P[j, 1]:8.2f} {e[j, 0]:6.2f} {e[j, 1]:6.2f} {Q[j, 0, 3]:6.2f} {Q[j, 1, 3]:6.2f} "
          f"{U[j, 0, 0]:6.2f} {U[j, 0, 1]:6.3f} {U[j, 1, 0]:6.2f} {U[j, 1, 1]:6.3f} {float(tp.w_left[j]):5.2f} {float(tp.w_right[j]):5.2f} {d:5.2f}")

"""Receding-horizon solves with and without the smooth a_lat term (alat_dev.txt, "Solver").

Usage: python docs/results/experiments/alat_dev_solver.py "alat_dev=1.0" "alat_dev=0.0" ["steer=100.0" ...]
Each argument is CostParams keywords; prints median / p99 ms per solve, mean iterations,
converged fraction and the fraction of the ego's plan steps at |a_lat| >= 4.49 m/s^2, for 100
solves from the planner benchmark's moving start and from KLGame's start (both cars at rest).
"""
import sys
import time

from race_sim.jax_setup import configure

configure(float64=True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import jax  # noqa: E402

from nnod_planner import nod as nodm  # noqa: E402
from nnod_planner.costs import CostParams, default_weights  # noqa: E402
from nnod_planner.ilq_game import shift_controls  # noqa: E402
from nnod_planner.racing_game import RacingGame, constant_nod  # noqa: E402
from race_sim import track as trk  # noqa: E402
from race_sim.runner import grid_start  # noqa: E402
from race_sim.vehicle import clip_controls, lateral_accel, step as joint_step  # noqa: E402

th = trk.load_track("thunderhill")
z0 = jnp.asarray(default_weights(2))
p = nodm.default_params(2, 4)
nod = constant_nod(p._replace(b=z0 * p.d), 21)
stepf = jax.jit(lambda q, u: joint_step(q, clip_controls(q, u), 0.1))


def run(cost, start=(600.0, 12.0, (0.5, -0.5), (20.0, 15.0)), n=100):
    g = RacingGame(n_cars=2, horizon=21, opinion="nod")
    s0, gap, e0, v0 = start
    q = grid_start(th, s0, jnp.array([0.0, gap]), jnp.array(e0), jnp.array(v0))
    U = g.initial_controls(th, q)
    z = z0
    g.solve(th, q, z, U, cost, nod).X.block_until_ready()
    ts, its, cv, sat = [], [], [], []
    for _ in range(n):
        t0 = time.perf_counter()
        sol = g.solve(th, q, z, U, cost, nod)
        sol.X.block_until_ready()
        ts.append(time.perf_counter() - t0)
        its.append(int(sol.iterations))
        cv.append(bool(sol.converged))
        qp = g.unpack(sol.X)[0]
        sat.append(float(jnp.mean(jnp.abs(lateral_accel(qp[:-1, 0], sol.U[:, 0])) >= 4.49)))
        q = stepf(q, sol.U[0])
        z = g.unpack(sol.X)[1][1]
        U = shift_controls(sol.U)
    return (f"median {1e3 * np.median(ts):.2f} ms, p99 {1e3 * np.percentile(ts, 99):.2f} ms, "
            f"iterations {np.mean(its):.2f}, converged {np.mean(cv):.2f}, saturated {np.mean(sat):.2f}")


for spec in sys.argv[1:]:
    c = CostParams(v_scale=jnp.array([0.7, 0.5]), **eval("dict(" + spec + ")"))
    print(spec, "moving:", run(c), flush=True)
    print(spec, "klgame:", run(c, (2278.0, 10.0, (0.0, 0.0), (0.0, 0.0))), flush=True)

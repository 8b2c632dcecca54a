"""Instrumented copy of solve_game's loop: line-search trials per iteration, and the share of
time in LQ approximation / LQ solve / trial rollouts (jitted pieces, timed from Python)."""
import time, numpy as np, jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
from race_sim import track as trk
from race_sim.runner import grid_start
from race_sim.vehicle import clip_controls, step as joint_step
from nnod_planner import ilq_game as ig, nod as nodm
from nnod_planner.costs import CostParams, default_weights, GameArgs
from nnod_planner.racing_game import RacingGame, planned_cost, constant_nod
from nnod_planner.ilq_game import shift_controls
tr = trk.load_track("thunderhill")
g = RacingGame(n_cars=2, horizon=21, opinion="fixed", max_iter=15)
q = grid_start(tr, 600.0, jnp.array([0.0, 12.0]), jnp.array([0.5, -0.5]), jnp.array([20.0, 15.0]))
z = jnp.asarray(default_weights(2)); cost = CostParams(v_scale=jnp.array([0.7, 0.5]))
rc = planned_cost(2, g.vehicle); dyn = g.physical_dynamics
def mkargs(q):
    Z = g.opinions(z); s0, _ = trk.frenet(tr, q[:, :2]); return GameArgs(track=tr, s0=s0, cost=cost, nod=None, Z=g.weights(Z))
lqf = jax.jit(lambda X, U, a: ig.solve_lq_approximation(ig.lq_approximation(dyn, rc, X, U, a)))
lqa = jax.jit(lambda X, U, a: ig.lq_approximation(dyn, rc, X, U, a))
lqs = jax.jit(lambda lq: ig.solve_lq_approximation(lq))
fwd = jax.jit(lambda x0, X, U, P, al, a, eps: ig.feedback_rollout(dyn, x0, X, U, P, al, a, eps, g.project_u))
tot = jax.jit(lambda X, U, a: ig.trajectory_costs(rc, X, U, a).sum())
roll = jax.jit(lambda x0, U, a: ig.rollout(dyn, x0, U, a, g.project_u))
steps = 1.1 ** (-(np.arange(15) ** 2))
U = g.initial_controls(tr, q); trials_all=[]; its=[]; firstok=[]
tA=tS=tF=0.0; solve_t=[]
stepf = jax.jit(lambda q, u: joint_step(q, clip_controls(q, u), 0.1))
for tick in range(80):
    a = mkargs(q); x0 = q.reshape(-1)
    X = roll(x0, U, a); J = float(tot(X, U, a)); it = 0
    while it < 15:
        t0=time.perf_counter(); lq = lqa(X, U, a); jax.block_until_ready(lq.A); t1=time.perf_counter(); P, al = lqs(lq); jax.block_until_ready(P); t2=time.perf_counter()
        tA += t1-t0; tS += t2-t1
        ok=False
        for k in range(15):
            t3=time.perf_counter(); Xn, Un = fwd(x0, X, U, P, al, a, steps[k]); Jn = float(tot(Xn, Un, a)); tF += time.perf_counter()-t3
            if np.isfinite(Jn) and Jn <= J + 5e-3*max(abs(J),1): ok=True; break
        trials_all.append(k+1); firstok.append(k==0)
        it += 1
        if not ok: break
        conv = (k == 0) and abs(Jn-J) <= 5e-3*max(abs(J),1)
        X, U, J = Xn, Un, Jn
        if conv: break
    its.append(it)
    q = stepf(q, U[0]); U = shift_controls(U)
print("iterations median", np.median(its), "mean", np.mean(its))
print("trials per iteration mean", np.mean(trials_all), "full step accepted", np.mean(firstok))
print("time split (s): lq_approx %.3f lq_solve %.3f trials %.3f" % (tA, tS, tF))
print("per call ms: approx %.3f solve %.3f trial %.3f" % (1e3*tA/len(trials_all), 1e3*tS/len(trials_all), 1e3*tF/sum(trials_all)))

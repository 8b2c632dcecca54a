"""Why interactive solves need many iterations: what the full Gauss-Newton LQ step does.

On the planner benchmark's moving start (bench_planner.STARTS["moving"]: Thunderhill, opinion
game, float64) this replays solve_game's loop in Python with the shipped pieces
(lq_approximation, solve_lq_approximation, feedback_rollout, trajectory_costs) and reports
  1. for the first solve, each player's cost change along the LQ step for the line search's
     trial sizes eps = 1.1^(-k^2), and the terms that carry the full step's cost change;
  2. over `--solves` receding solves (the cars moved by each solve's first controls), how often
     the line search accepted trial k, and the mean control change of an accepted step.
Run: python docs/results/experiments/full_step_overshoot.py [--solves 40] > full_step_overshoot.txt
"""
import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "benchmarks"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--solves", type=int, default=40)
    a = ap.parse_args()
    from race_sim.jax_setup import configure

    configure(float64=True)
    import jax
    import jax.numpy as jnp

    from bench_planner import STARTS
    from nnod_planner import ilq_game as ig, nod as nodm
    from nnod_planner.costs import CostParams, GameArgs, _term_layout, default_weights
    from nnod_planner.racing_game import RacingGame, constant_nod, planned_cost
    from race_sim import track as trk
    from race_sim.runner import grid_start
    from race_sim.vehicle import clip_controls, step as joint_step

    track = trk.load_track("thunderhill")
    g = RacingGame(n_cars=2, horizon=21, opinion="nod")
    s0, gap, e0, v0 = STARTS["moving"]
    q = grid_start(track, s0, jnp.array([0.0, gap]), jnp.array(e0), jnp.array(v0))
    z = jnp.asarray(default_weights(2))
    p = nodm.default_params(2, 4)
    nod = constant_nod(p._replace(b=z * p.d), 21)
    cost = CostParams(v_scale=jnp.array([0.7, 0.5]))
    dyn, rc = g.physical_dynamics, planned_cost(2, g.vehicle)
    names, kinds = _term_layout(2)
    tol, eps_k = g.tol, 1.1 ** (-(np.arange(15) ** 2))

    @jax.jit
    def game_args(q, z):
        s0, _ = trk.frenet(track, q[:, :2])
        return GameArgs(track=track, s0=s0, cost=cost, nod=nod, Z=g.weights(g.opinions(z, nod)))

    lq = jax.jit(lambda X, U, a: ig.solve_lq_approximation(ig.lq_approximation(dyn, rc, X, U, a)))
    fwd = jax.jit(lambda x0, X, U, P, al, eps, a: ig.feedback_rollout(dyn, x0, X, U, P, al, a, eps, g.project_u))
    costs = jax.jit(lambda X, U, a: ig.trajectory_costs(rc, X, U, a))

    @jax.jit
    def per_term(X, U, a):
        Upad = jnp.concatenate([U, jnp.zeros_like(U[:1])], 0)
        f = lambda x, u, t: rc.weights(x, t, a) * ig.penalty(jnp.asarray(kinds), rc.residuals(x, u, t, a))[0]
        return jax.vmap(f)(X, Upad, jnp.arange(X.shape[0])).sum(0)  # [N, K]

    @jax.jit
    def start(x0, U, a):
        X = ig.rollout(dyn, x0, U, a, g.project_u)
        U = jax.vmap(g.project_u)(X[:-1], U)
        return ig.rollout(dyn, x0, U, a, g.project_u), U

    step = jax.jit(lambda q, u: joint_step(q, clip_controls(q, u), 0.1))
    U = g.initial_controls(track, q)
    accepted, du = [], []
    for solve in range(a.solves):
        args = game_args(q, z)
        x0 = q.reshape(-1)
        X, U = start(x0, U, args)
        c = costs(X, U, args)
        for it in range(g.max_iter):
            P, al = lq(X, U, args)
            if solve == 0 and it == 0:
                print("1. first solve, first iteration: each player's cost change along the LQ step")
                print(f"   costs before: ego {float(c[0]):.1f}, rival {float(c[1]):.1f}")
                for k in range(9):
                    Xn, Un = fwd(x0, X, U, P, al, eps_k[k], args)
                    d = np.asarray(costs(Xn, Un, args) - c)
                    print(f"   k={k} eps={eps_k[k]:.3f}: d ego {d[0]:+.1f}, d rival {d[1]:+.1f}, "
                          f"max |dU| {float(jnp.abs(Un - U).max()):.2f}")
                Xn, Un = fwd(x0, X, U, P, al, 1.0, args)
                dt = np.asarray(per_term(Xn, Un, args) - per_term(X, U, args))
                for i, who in enumerate(("ego", "rival")):
                    top = np.argsort(-np.abs(dt[i]))[:4]
                    print(f"   full step, {who}'s largest term changes: "
                          + ", ".join(f"{names[j]} {dt[i, j]:+.0f}" for j in top))
            J = float(c.sum())
            for k in range(15):
                Xn, Un = fwd(x0, X, U, P, al, eps_k[k], args)
                cn = costs(Xn, Un, args)
                Jn = float(cn.sum())
                if np.isfinite(Jn) and Jn <= J + tol * max(abs(J), 1.0):
                    break
            else:
                break
            accepted.append(k)
            du.append(float(jnp.abs(Un - U).max()))
            X, U, c = Xn, Un, cn
            if k == 0 and abs(Jn - J) <= tol * max(abs(J), 1.0):
                break
        q = step(q, U[0])
        U = ig.shift_controls(U)
    h = np.bincount(accepted, minlength=12)
    print(f"2. {a.solves} receding solves, {len(accepted)} accepted steps: trial k accepted "
          + ", ".join(f"k={k}: {n}" for k, n in enumerate(h)))
    print(f"   accepted steps' median eps {np.median(eps_k[accepted]):.3f}, median max |dU| {np.median(du):.3f}")


if __name__ == "__main__":
    main()

"""The ego's terms at the crawl of klgame_start.py's "ego inside lane 1, rival block 0" row (11.2 s in): its solve with the
inside-lane weight 1 against the one with weight 0, each plan costed under both weights, term by term (README.txt)."""
import jax; jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp, numpy as np
from nnod_planner.costs import CostParams, default_weights, GameArgs
from nnod_planner.planner_step import game_policy
from nnod_planner.racing_game import RacingGame, planned_cost
from nnod_planner import ilq_game as ig
from race_sim import track as trk
from race_sim.runner import grid_start, run_race
track = trk.load_track("thunderhill")
cost = CostParams(v_scale=jnp.array([0.7, 0.55]))
def theta(lane): return jnp.asarray(default_weights(2)).at[1, 0].set(0.0).at[0, 2].set(lane)
g = RacingGame(n_cars=2, horizon=21, opinion="fixed", dt=0.2, contact_guard=1.0)
gr = RacingGame(n_cars=2, horizon=21, opinion="fixed", dt=0.2)
ego = game_policy(g, 0, theta(1.0), cost); rival = game_policy(gr, 1, theta(1.0), cost)
q0 = grid_start(track, 2278.0, jnp.array([0.0, 10.0]), jnp.zeros(2), jnp.zeros(2))
T0 = 112
res = run_race(track, q0, (ego, rival), T0, 0.1)
q = res.q[-1]; Uw = res.memory[0].U
s, e = trk.frenet(track, q[:, :2])
print("state at", T0/10, "s: s", np.asarray(s).round(1), "e", np.asarray(e).round(2), "v", np.asarray(q[:, 3]).round(2))
pc = planned_cost(2, g.vehicle, g.prox_circles)
def cost_of(lane, U):
    th = theta(lane); Z = jnp.broadcast_to(th, (22, 2, 4))
    args = GameArgs(track=track, s0=s, cost=cost, nod=None, Z=Z)
    X = ig.rollout(g.physical_dynamics, q.reshape(-1), U, args, g.project_u)
    c = ig.trajectory_costs(pc, X, U, args)
    return np.asarray(c), np.asarray(X[:, 3]), np.asarray(X[:, 7])
for label, lane, U0 in (("lane1 warm", 1.0, Uw), ("lane1 cold", 1.0, g.initial_controls(track, q)), ("lane0 warm", 0.0, Uw), ("lane0 cold", 0.0, g.initial_controls(track, q))):
    sol = g.solve(track, q, theta(lane), U0, cost)
    c1, v1, _ = cost_of(1.0, sol.U); c0, _, _ = cost_of(0.0, sol.U)
    print(f"{label}: it {int(sol.iterations)} conv {bool(sol.converged)} first a {float(sol.U[0,0,0]):+.2f} ego plan v {np.round(v1[::4],1).tolist()} | ego cost under lane1 {c1[0]:.1f} under lane0 {c0[0]:.1f}")
from nnod_planner.costs import _term_layout
from nnod_planner.ilq_game import penalty
names, kinds = _term_layout(2, 2)
def breakdown(lane, U):
    th = theta(lane); Z = jnp.broadcast_to(th, (22, 2, 4))
    args = GameArgs(track=track, s0=s, cost=cost, nod=None, Z=Z)
    X = ig.rollout(g.physical_dynamics, q.reshape(-1), U, args, g.project_u)
    Up = jnp.concatenate([U, jnp.zeros_like(U[:1])], 0)
    tot = np.zeros(len(names))
    for t in range(22):
        r = pc.residuals(X[t], Up[t], t, args); w = pc.weights(X[t], t, args)
        rho, _, _ = penalty(jnp.asarray(pc.kinds), r)
        tot += np.asarray(w[0] * rho)
    return {n: round(float(v), 1) for n, v in zip(names, tot) if abs(v) > 1.0}
s1 = g.solve(track, q, theta(1.0), Uw, cost); s0_ = g.solve(track, q, theta(0.0), Uw, cost)
print("crawl plan, ego's terms under lane 1:", breakdown(1.0, s1.U))
print("accelerating plan (lane-0 solve), ego's terms under lane 1:", breakdown(1.0, s0_.U))

# Stop 38 (lane_toll/README.txt): a controller plan that follows the inside lane at up to 0.7 v_ref, costed term by term,
# and the solves from it (output: lane_toll/follow2.txt).
from race_sim.vehicle import step as vstep, clip_box
L = g.vehicle.wheelbase
def lane_follow_U(q, Uw, speed=0.7, alat=4.0, look=5.0):
    """ego follows the inside lane (lane_in fraction) tracking min(speed v_ref, sqrt(alat/|kappa|)); rival keeps Uw."""
    U = []
    qq = q
    for t in range(21):
        s_, e_, dpsi = trk.frenet_pose(track, qq[:, :2], qq[:, 2])
        se = s_[0] + look
        tp = trk.lookup(track, se)
        e_in = tp.e_race + tp.lane_in * (0.5 * (tp.e_race + tp.w_left) - tp.e_race)
        tp0 = trk.lookup(track, s_[0])
        kap = tp0.kappa
        vt = jnp.minimum(speed * tp0.v_ref, jnp.sqrt(alat / jnp.maximum(jnp.abs(tp.kappa), 1e-4)))
        a = jnp.clip(2.0 * (vt - qq[0, 3]), -8, 4)
        st = jnp.arctan(L * kap) - 0.8 * dpsi[0] - 0.15 * (e_[0] - e_in)
        u0 = clip_box(jnp.stack([a, st])[None], g.vehicle)[0]
        u = jnp.stack([u0, Uw[t, 1]])
        U.append(u)
        qq = vstep(qq, u, 0.2, g.vehicle)
    return jnp.stack(U)
Ul = lane_follow_U(q, Uw)
c1, v1, _ = cost_of(1.0, Ul)
print(f"lane-follow controller plan: ego cost under lane1 {c1[0]:.1f}, v {np.round(v1[::4],1).tolist()}")
print("its terms:", breakdown(1.0, Ul))
for lab, U0 in (("warm", Uw), ("lanefollow", Ul)):
    sol = g.solve(track, q, theta(1.0), U0, cost)
    c1, v1, _ = cost_of(1.0, sol.U)
    print(f"solve from {lab}: it {int(sol.iterations)} conv {bool(sol.converged)} first a {float(sol.U[0,0,0]):+.2f} v {np.round(v1[::4],1).tolist()} ego cost {c1[0]:.1f} rival {c1[1]:.1f}")

"""The racing game on Thunderhill: solves converge within limits, and a faster ego overtakes."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nnod_planner import nod as nodm
from nnod_planner.costs import CostParams, default_weights, option_mask, racing_cost
from nnod_planner.planner_step import game_policy, safe_first_control
from nnod_planner.racing_game import RacingGame, constant_nod
from race_sim import track as trk
from race_sim.runner import grid_start, run_race
from race_sim.vehicle import VehicleParams, lateral_accel

VP = VehicleParams()
COST = CostParams(v_scale=jnp.array([0.7, 0.35]))


@pytest.fixture(scope="module")
def thunderhill(packaged_tracks):
    return trk.load_track("thunderhill")


def within_limits(U, Q, alat_tol=1e-6):
    """Box limits exactly; the lateral-acceleration limit within alat_tol (a soft cost in plans)."""
    a, d = U[..., 0], U[..., 1]
    alat = lateral_accel(Q, U)
    return bool((a >= VP.a_min - 1e-9).all() & (a <= VP.a_max + 1e-9).all() & (jnp.abs(d) <= VP.delta_max + 1e-9).all()
                & (jnp.abs(alat) <= VP.a_lat_max + alat_tol).all())


@pytest.mark.parametrize("opinion", ["fixed", "nod"])
def test_solve_converges_without_nan_and_within_limits(thunderhill, opinion):
    # Converged = a full LQ step changes the cost by < tol; from this start the game needs more
    # than the planner's 15 iterations per solve for that (the planner runs on, unconverged).
    game = RacingGame(n_cars=2, opinion=opinion, max_iter=50)
    q = grid_start(thunderhill, 600.0, jnp.array([0.0, 10.0]), jnp.array([0.5, -0.5]), jnp.array([18.0, 15.0]))
    z = jnp.asarray(default_weights(2))
    nod = None
    if opinion == "nod":
        p = nodm.default_params(2, 4)
        p = p._replace(b=jnp.asarray(default_weights(2)) * p.d)  # equilibrium near the default weights
        nod = constant_nod(p, game.horizon)
    U = game.initial_controls(thunderhill, q)
    for _ in range(5):  # a few receding-horizon steps with warm starts
        sol = game.solve(thunderhill, q, z, U, COST, nod)
        assert np.isfinite(np.asarray(sol.X)).all() and np.isfinite(np.asarray(sol.U)).all()
        assert int(sol.iterations) <= game.max_iter
        Q, _ = game.unpack(sol.X)
        assert within_limits(sol.U, Q[:-1], alat_tol=2.5)  # a soft cost inside the plan
        u, fallback = safe_first_control(game, thunderhill, q, sol, 0)
        assert not bool(fallback) and within_limits(u, q[0])
        q = Q[1]
        U = jnp.concatenate([sol.U[1:], sol.U[-1:]])
    assert bool(sol.converged)
    if opinion == "nod":
        _, Z = game.unpack(sol.X)
        assert float(jnp.abs(Z[-1] - Z[0]).max()) > 0, "opinions evolve along the plan"


def test_collision_penalty_gradient_matches_finite_differences(thunderhill):
    cost = racing_cost(2)
    from nnod_planner.costs import GameArgs

    q = grid_start(thunderhill, 500.0, jnp.array([0.0, 3.5]), jnp.array([0.4, -0.3]), jnp.array([15.0, 14.0]))
    x = jnp.concatenate([q.reshape(-1), jnp.asarray(default_weights(2)).reshape(-1)])
    u = jnp.array([[1.0, 0.02], [-0.5, -0.01]])
    s0, _ = trk.frenet(thunderhill, q[:, :2])
    args = GameArgs(thunderhill, s0, CostParams())
    f = jax.jit(lambda x: cost.stage(x, u, 0, args))  # compiled once, not primitive by primitive
    g = jax.jit(jax.jacfwd(f))(x)
    h = 1e-6
    fd = np.stack([(f(x.at[k].add(h)) - f(x.at[k].add(-h))) / (2 * h) for k in range(8)], 1)
    np.testing.assert_allclose(g[:, :8], fd, rtol=1e-5, atol=1e-5)


def test_a_solo_game_has_no_passing_lanes(thunderhill):
    """The ego's inside / outside terms are passing lanes: alone (one car) its inside weight
    changes nothing; with a rival, on the same ego state, it does."""
    from nnod_planner.costs import GameArgs

    q = grid_start(thunderhill, 2350.0, jnp.array([0.0, 30.0]), jnp.array([1.5, 0.0]), jnp.array([15.0, 12.0]))
    u = jnp.array([[0.5, 0.05], [0.0, 0.0]])
    s0, _ = trk.frenet(thunderhill, q[:, :2])
    for n in (1, 2):
        cost, args = racing_cost(n), GameArgs(thunderhill, s0[:n], CostParams())
        stage = jax.jit(lambda x: cost.stage(x, u[:n], 0, args))
        theta = jnp.asarray(default_weights(n))
        costs = [float(stage(jnp.concatenate([q[:n].reshape(-1), theta.at[0, 2].set(w).reshape(-1)]))[0]) for w in (0.0, 1.0)]
        assert (costs[0] == costs[1]) == (n == 1), (n, costs)


def test_lane_toll_is_the_least_lateral_cost():
    """lane_toll(w_c, w_in, w_out, d_in, d_out) = min over e of the three lateral squares, for
    weights including zeros (checked against a dense grid of offsets)."""
    from nnod_planner.costs import lane_toll

    rng = np.random.default_rng(0)
    e = np.linspace(-12.0, 12.0, 240001)
    for _ in range(20):
        wc, wi, wo = rng.uniform(0, 30, 3) * (rng.uniform(size=3) > 0.2)
        wc = wc + 0.1
        di, do = rng.uniform(-6, 6, 2)
        grid = wc * e**2 + wi * (e - di) ** 2 + wo * (e - do) ** 2
        np.testing.assert_allclose(float(lane_toll(wc, wi, wo, di, do)), grid.min(), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("e_ego", [-2.0, 0.0, 1.3, 3.0])
def test_lane_toll_leaves_each_cars_lateral_terms_zero_at_best_and_nothing_else(thunderhill, e_ego):
    """With toll, a car's stage cost is the cost without it less its lanes' toll: the contour and
    lane terms less the toll are >= 0 (0 at their best offset), every other term unchanged."""
    from nnod_planner.costs import GameArgs, lane_toll

    q = grid_start(thunderhill, 2405.0, jnp.array([0.0, 12.0]), jnp.array([e_ego, 0.5]), jnp.array([12.0, 11.0]))
    u = jnp.array([[0.5, 0.02], [0.0, -0.01]])
    s0, _ = trk.frenet(thunderhill, q[:, :2])
    theta = jnp.asarray(default_weights(2)).at[0, 3].set(0.4).at[1, 1].set(0.7)  # both of the ego's lanes, a rival lane
    x = jnp.concatenate([q.reshape(-1), theta.reshape(-1)])
    args = GameArgs(thunderhill, s0, CostParams())
    base, tolled = racing_cost(2), racing_cost(2, toll=True)
    assert len(tolled.kinds) == len(base.kinds) + 2
    c0, c1 = (np.asarray(jax.jit(lambda x, c=c: c.stage(x, u, 0, args))(x)) for c in (base, tolled))
    s, e = trk.frenet(thunderhill, q[:, :2])
    tp = trk.lookup(thunderhill, s)
    p = CostParams()
    e_in = 0.5 * (tp.e_race + tp.w_left) - (1 - tp.lane_in) * 0.5 * (tp.w_left - tp.e_race)
    e_out = 0.5 * (tp.e_race - tp.w_right) + (1 - tp.lane_out) * 0.5 * (tp.e_race + tp.w_right)
    w_in, w_out = p.lane * jnp.array([theta[0, 2], theta[1, 1]]), p.lane * jnp.array([theta[0, 3], theta[1, 2]])
    toll = lane_toll(p.contour, w_in, w_out, e_in - tp.e_race, e_out - tp.e_race)
    np.testing.assert_allclose(c1, c0 - np.asarray(toll), rtol=1e-12, atol=1e-9)
    lateral = p.contour * (e - tp.e_race) ** 2 + w_in * (e - e_in) ** 2 + w_out * (e - e_out) ** 2
    assert np.all(np.asarray(lateral - toll) >= -1e-9)
    W = p.contour + w_in + w_out
    e_bar = (p.contour * tp.e_race + w_in * e_in + w_out * e_out) / W
    np.testing.assert_allclose(np.asarray(lateral - toll - W * (e - e_bar) ** 2), 0.0, atol=1e-8)


def test_lane_toll_ends_the_crawl_in_thunderhills_turn(thunderhill):
    """KLGame's two-car crawl (docs/results/experiments/lane_toll/README.txt): the ego at 5 m/s on
    the inside lane in turn 14 (s = 2378 m), the rival 10 m ahead. Without the toll its plan
    brakes (reaching the exit, where the lanes part from the racing line, later lowers the
    toll); with it the plan accelerates out of the turn."""
    th = jnp.asarray(default_weights(2)).at[1, 0].set(0.0)
    cost = CostParams(v_scale=jnp.array([0.7, 0.55]))
    q = grid_start(thunderhill, 2378.3, jnp.array([0.0, 10.4]), jnp.array([4.07, 2.02]), jnp.array([4.97, 8.12]))
    first, v_end = {}, {}
    for toll in (False, True):
        game = RacingGame(n_cars=2, opinion="fixed", dt=0.2, lane_toll=toll)
        sol = game.solve(thunderhill, q, th, game.initial_controls(thunderhill, q), cost)
        first[toll], v_end[toll] = float(sol.U[0, 0, 0]), float(sol.X[-1, 3])
    assert first[False] < 0.0 and first[True] > 2.0, first
    assert v_end[True] > v_end[False] + 3.0, v_end


@pytest.mark.parametrize("gap", [150.0, 1336.0])
@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_distant_rival_gives_finite_residual_jacobians(thunderhill, gap, dtype):
    """A rival far ahead (the block gate underflows to 0) leaves every residual's Jacobian
    finite: a single 0/0 there made every LQ step NaN, so no solve with a distant car moved."""
    from nnod_planner.costs import GameArgs

    cost = racing_cost(2)
    q = grid_start(thunderhill, 300.0, jnp.array([0.0, gap]), jnp.array([0.5, -0.5]), jnp.array([20.0, 15.0]))
    x = jnp.concatenate([q.reshape(-1), jnp.asarray(default_weights(2)).reshape(-1)]).astype(dtype)
    u = jnp.array([[1.0, 0.02], [-0.5, -0.01]], dtype)
    s0, _ = trk.frenet(thunderhill, q[:, :2])
    args = jax.tree_util.tree_map(lambda a: jnp.asarray(a).astype(dtype) if jnp.issubdtype(jnp.asarray(a).dtype, jnp.floating) else a,
                                  GameArgs(thunderhill, s0, CostParams()))
    Jx, Ju = jax.jit(jax.jacfwd(cost.residuals, argnums=(0, 1)), static_argnums=2)(x, u, 0, args)
    assert bool(jnp.all(jnp.isfinite(Jx))) and bool(jnp.all(jnp.isfinite(Ju)))


def test_faster_ego_passes_slower_rival_safely_in_a_20s_race(thunderhill):
    game = RacingGame(n_cars=2)
    theta = jnp.asarray(default_weights(2, block=0.0))
    theta = theta.at[0, 0].set(5.0).at[0, 2].set(0.0)  # the ego wants to overtake; the slow rival does not block
    pols = (game_policy(game, 0, theta, COST), game_policy(game, 1, theta, COST))
    # 15 m behind, entering the straight after turn 5
    q0 = grid_start(thunderhill, 560.0, jnp.array([0.0, 15.0]), jnp.array([1.0, -1.5]), jnp.array([22.0, 14.0]))
    res = run_race(thunderhill, q0, pols, 200)
    o = res.outcome
    assert np.isfinite(np.asarray(res.q)).all()
    assert not bool(o.collided) and not bool(o.off_track), "safe"
    assert bool(o.overtook) and float(o.leading_distance) > 0


def _joint_solve(game: RacingGame, track, q, z, U0, cost, nod):
    """Reference: the ILQ game over the joint state (q, z), opinions stepped inside the dynamics
    and the weights read from the state (what `RacingGame.solve` reduces to the physical block)."""
    from nnod_planner.costs import GameArgs
    from nnod_planner.ilq_game import solve_game

    N, nq, mask = game.n_cars, 4 * game.n_cars, option_mask(game.n_cars)

    def dynamics(x, u, t, args):
        zt = x[nq:].reshape(N, 4)
        if game.opinion == "nod":
            eta = jax.tree_util.tree_map(lambda a: a[t], args.nod)
            zt = nodm.nod_step(zt, eta, mask, game.dt, game.nod_method)
        return jnp.concatenate([game.physical_dynamics(x[:nq], u, t, args), zt.reshape(-1)])

    s0, _ = trk.frenet(track, q[:, :2])
    x0 = jnp.concatenate([q.reshape(-1), jnp.where(mask, z, 0.0).reshape(-1)])
    return solve_game(dynamics, racing_cost(N), x0, U0, GameArgs(track, s0, cost, nod), project_u=game.project_u,
                      max_iter=game.max_iter, tol=game.tol)


@pytest.mark.parametrize("opinion", ["fixed", "nod"])
def test_physical_block_solve_equals_joint_state_solve(thunderhill, opinion):
    game = RacingGame(n_cars=2, opinion=opinion, max_iter=30, tol=1e-6)
    q = grid_start(thunderhill, 1200.0, jnp.array([0.0, 9.0]), jnp.array([-0.8, 0.6]), jnp.array([17.0, 15.0]))
    z = jnp.asarray(default_weights(2)).at[0, 0].set(2.0)
    nod = None
    if opinion == "nod":
        p = nodm.default_params(2, 4)
        nod = constant_nod(p._replace(b=z * p.d, lam=p.lam * 1.5), game.horizon)
    U0 = game.initial_controls(thunderhill, q)
    sol = game.solve(thunderhill, q, z, U0, COST, nod)
    ref = jax.jit(lambda q, U0: _joint_solve(game, thunderhill, q, z, U0, COST, nod))(q, U0)
    assert int(sol.iterations) == int(ref.iterations) > 1
    np.testing.assert_allclose(np.asarray(sol.X), np.asarray(ref.X), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(sol.U), np.asarray(ref.U), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(sol.P), np.asarray(ref.P[..., :8]), rtol=0, atol=1e-9)
    if opinion == "nod":
        assert float(jnp.abs(ref.X[-1, 8:] - ref.X[0, 8:]).max()) > 1e-3, "opinions evolve along the plan"


def test_alat_dev_is_zero_on_the_racing_lines_curvature(thunderhill):
    """The smooth lateral-acceleration term charges only what the racing line does not need:
    a car steering at the line's curvature pays nothing at any speed, one that steers more pays
    alat_dev * (v^2 d_kappa)^2."""
    from nnod_planner.costs import GameArgs, _term_layout

    rc = racing_cost(2, VP)
    names = _term_layout(2)[0]
    k = names.index("0.alat_dev")
    s = jnp.array([700.0, 740.0, 1500.0])
    for v in (5.0, 15.0, 25.0):
        tp = trk.lookup(thunderhill, s)
        xy = trk.to_xy(thunderhill, s, tp.e_race)
        for i in range(3):
            q = jnp.array([[xy[i, 0], xy[i, 1], tp.heading[i], v], [0.0, 0.0, 0.0, 10.0]])
            args = GameArgs(track=thunderhill, s0=jnp.zeros(2), cost=COST)
            u = jnp.array([[0.0, jnp.arctan(VP.wheelbase * tp.kappa_race[i])], [0.0, 0.0]])
            r = rc.residuals(q.reshape(-1), u, 0, args)
            assert abs(float(r[k])) < 1e-6 * v**2
            u2 = u.at[0, 1].add(0.01)
            r2 = rc.residuals(q.reshape(-1), u2, 0, args)
            d_kappa = (jnp.tan(u2[0, 1]) - jnp.tan(u[0, 1])) / VP.wheelbase
            np.testing.assert_allclose(float(r2[k]), v**2 * float(d_kappa), rtol=1e-6)


@pytest.mark.parametrize("alat_dev", [0.0, 1.0])
def test_smooth_alat_term_makes_receding_solves_converge(thunderhill, alat_dev):
    """The planner benchmark's receding start (Thunderhill, entering the straight after turn 5):
    with the smooth a_lat term (alat_dev = 1) the warm-started game converges (a full LQ step
    changing the summed cost < tol) in nearly every solve, in a median of <= 4 iterations.
    Without it (the default, alat_dev = 0) the plans chatter on the a_lat hinges: a mean of 10
    iterations, a fifth of the solves run out of their 15 (costs module docstring). Measured
    here: 1.8 and 10.3 mean iterations."""
    from nnod_planner.ilq_game import shift_controls
    from race_sim.vehicle import clip_controls, step as joint_step

    game = RacingGame(n_cars=2, opinion="fixed")
    cost = CostParams(v_scale=jnp.array([0.7, 0.5]), alat_dev=alat_dev)
    q = grid_start(thunderhill, 600.0, jnp.array([0.0, 12.0]), jnp.array([0.5, -0.5]), jnp.array([20.0, 15.0]))
    z = jnp.asarray(default_weights(2))
    U = game.initial_controls(thunderhill, q)
    its, conv = [], []
    for _ in range(40):
        sol = game.solve(thunderhill, q, z, U, cost)
        its.append(int(sol.iterations))
        conv.append(bool(sol.converged))
        q = joint_step(q, clip_controls(q, sol.U[0]), game.dt)
        U = shift_controls(sol.U)
    if alat_dev > 0:
        assert np.mean(conv) >= 0.9 and np.median(its) <= 4, (np.mean(conv), np.mean(its), str(its))
    else:
        assert np.mean(its) >= 6, (np.mean(conv), np.mean(its), str(its))


def test_stall_stop_ends_drifting_receding_solves_sooner(thunderhill):
    """The benchmark's receding start at the planners' plan step: with stall_stop = 1 a solve ends
    at the first short line-search step that raised the summed cost, so the receding solves take
    fewer iterations (stop 34, at 0.2 s: a median of 2 against 6) and every plan stays finite; it
    never reports such a solve as converged."""
    from nnod_planner.defaults import PLAN_DT
    from nnod_planner.ilq_game import shift_controls
    from race_sim.vehicle import clip_controls, step as joint_step

    cost = CostParams(v_scale=jnp.array([0.7, 0.5]))
    q0 = grid_start(thunderhill, 600.0, jnp.array([0.0, 12.0]), jnp.array([0.5, -0.5]), jnp.array([20.0, 15.0]))
    z = jnp.asarray(default_weights(2))
    runs = {}
    for k in (0, 1):
        game = RacingGame(n_cars=2, opinion="fixed", dt=PLAN_DT, stall_stop=k)
        q, U, its, conv = q0, game.initial_controls(thunderhill, q0), [], []
        for _ in range(30):
            sol = game.solve(thunderhill, q, z, U, cost)
            assert np.isfinite(np.asarray(sol.X)).all() and np.isfinite(np.asarray(sol.U)).all()
            its.append(int(sol.iterations))
            conv.append(bool(sol.converged))
            q = joint_step(q, clip_controls(q, sol.U[0]), 0.1)
            U = shift_controls(sol.U, 0.1 / game.dt)
        runs[k] = (np.array(its), np.array(conv))
    (i0, c0), (i1, c1) = runs[0], runs[1]
    assert np.median(i1) < np.median(i0) and np.mean(i1) < 0.75 * np.mean(i0), (i0.tolist(), i1.tolist())
    assert c1.sum() <= c0.sum()  # stopping early is never reported as convergence


def test_alat_dev_weight_is_per_car_and_off_by_default(thunderhill):
    from nnod_planner.costs import GameArgs, _term_layout

    names = _term_layout(2)[0]
    k0, k1 = names.index("0.alat_dev"), names.index("1.alat_dev")
    rc = racing_cost(2, VP)
    x = jnp.zeros(8 + 2 * 4)
    for alat_dev, want in ((None, (0.0, 0.0)), (2.0, (2.0, 2.0)), (jnp.array([1.0, 0.0]), (1.0, 0.0))):
        cost = COST if alat_dev is None else COST._replace(alat_dev=alat_dev)
        w = rc.weights(x, 0, GameArgs(track=thunderhill, s0=jnp.zeros(2), cost=cost))
        assert (float(w[0, k0]), float(w[1, k1])) == want
        assert float(w[0, k1]) == 0.0 and float(w[1, k0]) == 0.0  # each car pays only its own term


@pytest.mark.parametrize("n", [2, 3, 4])
def test_footprint_circles_cover_the_car_and_set_the_side_by_side_clearance(n):
    """costs.footprint_cover(n): every point of the 5 x 2 m footprint lies inside one of the n
    circles; the proximity residual then asks a car alongside for 2 r + margin between centres
    (3.8 m with today's two circles, less with more circles), and its layout has n^2 pairs."""
    import jax.numpy as jnp

    from nnod_planner.costs import CostParams, GameArgs, collision_circles, _term_layout, footprint_cover, racing_cost
    from race_sim.track import load_track

    off, rad = footprint_cover(n)
    p = CostParams(prox_offset=off, prox_radius=rad)
    c = np.asarray(collision_circles(jnp.array([0.0, 0.0, 0.0, 10.0]), p, n))
    gx, gy = np.meshgrid(np.linspace(-2.5, 2.5, 51), np.linspace(-1.0, 1.0, 21))
    pts = np.stack([gx.ravel(), gy.ravel()], 1)
    d = np.min(np.linalg.norm(pts[:, None] - c[None], axis=-1), axis=1)
    assert d.max() <= rad + 1e-9
    if n == 2:
        assert (off, round(rad, 2)) == (1.25, 1.6)
    names = _term_layout(2, n)[0]
    assert sum(".prox" in m for m in names) == n * n
    track = load_track("default")
    rc = racing_cost(2, circles=n)
    prox = [i for i, m in enumerate(names) if ".prox" in m]
    d_safe = 2 * rad + p.prox_margin
    for lateral, penalised in ((d_safe - 0.05, True), (d_safe + 0.05, False)):
        q = jnp.array([0.0, 0.0, 0.0, 10.0, 0.0, lateral, 0.0, 10.0])
        x = jnp.concatenate([q, jnp.zeros(8)])
        r = np.asarray(rc.residuals(x, jnp.zeros((2, 2)), 0, GameArgs(track, jnp.zeros(2), p)))[prox]
        assert (r.max() > 0) == penalised


def _straight_plan(track, s_ego, s_rival, v_ego, v_rival, T, dt, e_rival=0.0, e_ego=0.0):
    """Joint plan [T+1, 2, 4] of two cars along the track at constant speeds and lateral offsets
    (the ego e_ego m left of the centre line, the rival e_rival m left of the ego)."""
    t = np.arange(T + 1) * dt
    s = np.stack([s_ego + v_ego * t, s_rival + v_rival * t], -1)  # [T+1, 2]
    e = np.broadcast_to([e_ego, e_ego + e_rival], s.shape)
    xy = np.asarray(trk.to_xy(track, jnp.asarray(s), jnp.asarray(e)))
    psi = np.asarray(trk.lookup(track, jnp.asarray(s)).heading)
    v = np.broadcast_to([v_ego, v_rival], s.shape)
    return jnp.asarray(np.concatenate([xy, psi[..., None], v[..., None]], -1))


@pytest.mark.parametrize("plan_dt", [0.1, 0.2])
def test_contact_guard_sees_a_plan_into_the_car_ahead(plan_dt):
    """planned_contact: an ego 8 m behind and 4 m/s faster reaches the rival's circles (centres
    2.5 m apart, 2 x 1.6 m radii: contact when the cars are 5.7 m apart) after 0.575 s: seen
    with a 1 s guard, not with a 0.3 s one. The cap closes the speed gap in CONTACT_TAU and
    brakes CONTACT_OPEN more. A car
    behind, or a plan that keeps its distance, is no contact. Squeezed against an edge by a car
    alongside: the vehicle's full braking."""
    from nnod_planner.planner_step import CONTACT_OPEN, CONTACT_TAU, planned_contact

    track = trk.load_track("default")
    s0 = 100.0
    for guard, s_r, v_e, v_r, want in ((1.0, s0 + 8.0, 24.0, 20.0, True), (0.3, s0 + 8.0, 24.0, 20.0, False),
                                       (1.0, s0 + 8.0, 20.0, 20.0, False), (1.0, s0 - 8.0, 20.0, 24.0, False)):
        game = RacingGame(n_cars=2, horizon=21, dt=plan_dt, contact_guard=guard)
        plan = _straight_plan(track, s0, s_r, v_e, v_r, game.horizon, plan_dt)
        contact, a_cap = planned_contact(track, plan[0], plan, 0, CostParams(), game)
        assert bool(contact) == want, (guard, s_r, v_e, v_r)
        if want:
            assert float(a_cap) == pytest.approx((v_r - v_e) / CONTACT_TAU - CONTACT_OPEN)
    # alongside, 0.5 m ahead and 2.5 m to the left at the same speed: contact; 4 m to the left: none
    game = RacingGame(n_cars=2, horizon=21, dt=plan_dt, contact_guard=1.0)
    for e_r, want in ((2.5, True), (4.0, False)):
        plan = _straight_plan(track, s0, s0 + 0.5, 20.0, 20.0, game.horizon, plan_dt, e_r)
        contact, a_cap = planned_contact(track, plan[0], plan, 0, CostParams(), game)
        assert bool(contact) == want, e_r
        if want:
            assert float(a_cap) == pytest.approx(-CONTACT_OPEN)
    # squeezed: the same contact with the ego 0.5 m past the right edge's margin (the default
    # track's half-width is 6 m, the margin 1 m): full braking; that far out with no contact: none
    for e_r, want in ((2.5, True), (4.0, False)):
        plan = _straight_plan(track, s0, s0 + 0.5, 20.0, 20.0, game.horizon, plan_dt, e_r, e_ego=-5.5)
        contact, a_cap = planned_contact(track, plan[0], plan, 0, CostParams(), game)
        assert bool(contact) == want, e_r
        if want:
            assert float(a_cap) == game.vehicle.a_min

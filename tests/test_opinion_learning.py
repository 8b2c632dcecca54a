"""The learning issue's checks: the bounded opinion -> weight map, one opinion process for
training and deployment, the expert against the fixed-weight game, and checkpoint selection
that can pick the untrained prior."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nnod_planner.costs import (CostParams, GameArgs, _term_layout, _weight_bounds, opinion_weights, option_mask, racing_cost,
                                weight_opinions)
from nnod_planner import nod as nodm
from nnod_planner.ilq_game import quadratize
from nnod_planner.learning import data as D
from nnod_planner.learning import inverse_game as ig
from nnod_planner.learning.learned_policy import model_policy, opinion_unroll, runtime_game
from nnod_planner.learning.networks import make_predictor, prior_opinions, prior_params, prior_weights
from nnod_planner.planner_step import game_policy
from nnod_planner.racing_game import RacingGame
from race_sim.runner import grid_start, run_race
from race_sim.track import load_track


@pytest.fixture(scope="module")
def track():
    return load_track("default")


def test_weight_map_is_bounded_non_negative_and_keeps_lane_curvature(track):
    mask = option_mask(2)
    w0, wmax = _weight_bounds(2)
    rng = np.random.default_rng(0)
    z = np.concatenate([rng.uniform(-60, 60, (400, 2, 4)), np.linspace(-60, 60, 41)[:, None, None] * np.ones((1, 2, 4))])
    W = np.asarray(opinion_weights(jnp.asarray(z)))
    assert np.isfinite(W).all()
    assert (W[:, mask] >= 0).all() and (W[:, mask] <= wmax[mask]).all()
    assert (W[:, ~mask] == 0).all()
    np.testing.assert_allclose(np.asarray(opinion_weights(jnp.zeros((2, 4))))[mask], w0[mask], rtol=1e-12)
    # monotone: a stronger opinion never lowers its weight
    zs = jnp.linspace(-20, 20, 201)[:, None, None] * jnp.ones((1, 2, 4))
    assert (np.diff(np.asarray(opinion_weights(zs))[:, mask], axis=0) >= 0).all()
    # the inverse map reproduces weights inside the bounds
    th = prior_weights(2)
    np.testing.assert_allclose(np.asarray(opinion_weights(jnp.asarray(weight_opinions(th))))[th > 0], th[th > 0], rtol=1e-9)
    # every lane term's Gauss-Newton curvature is positive for opinions over the whole range
    rc = racing_cost(2)
    q = grid_start(track, 300.0, jnp.array([0.0, 10.0]), jnp.array([1.0, -1.0]), jnp.array([15.0, 14.0]))
    s0 = jnp.zeros(2)
    names = [f"{c}.{t}" for c in range(2) for t in ("inside", "outside")]
    layout = _term_layout(2)[0]

    @jax.jit  # one compile for every opinion below (op by op it took ~50 s)
    def lane_weights_and_curvature(zi):
        Wz = opinion_weights(zi)
        args = GameArgs(track=track, s0=s0, cost=CostParams(), Z=Wz[None])
        x = jnp.concatenate([q.reshape(-1), Wz.reshape(-1)])
        Q = quadratize(rc, x, jnp.zeros((2, 2)), 0, args)[0]
        return rc.weights(x, 0, args), Q[:, :8, :8]

    for zi in z[::20]:
        w, Q = lane_weights_and_curvature(jnp.asarray(zi))
        for nm in names:
            car = int(nm[0])
            assert float(w[car, layout.index(nm)]) > 0.0, (nm, zi)
        assert np.all(np.linalg.eigvalsh(np.asarray(Q)) >= -1e-9)


def _untrained_nnod(scale=30.0):
    """A small Neural NOD whose output layers are scaled up so that its opinions move."""
    pred = make_predictor("neural_nod", 2, (16, 16))
    p = pred.init(jax.random.PRNGKey(3), jnp.float64)
    p = jax.tree_util.tree_map_with_path(
        lambda path, a: a * scale if any(getattr(k, "key", None) == "out" for k in path) else a, p)
    return pred, jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float64), p)


def test_training_and_deployment_share_one_opinion_rollout(track):
    pred, params = _untrained_nnod()
    game = RacingGame(n_cars=2)
    cost = CostParams(v_scale=jnp.array([0.7, 0.55]))
    q0 = grid_start(track, 200.0, jnp.array([0.0, 12.0]), jnp.array([1.0, -1.0]), jnp.array([15.0, 13.0]))
    theta_r = jnp.asarray(np.array([[0, 0, 1.0, 0], [20.0, 0.5, 0, 0]]))
    res = run_race(track, q0, (model_policy(pred, params, game, 0, cost), game_policy(game, 1, None, cost)), 100,
                   params=(None, theta_r))
    info = res.info[0]
    assert not np.asarray(info.fallback).any()
    Z_run = np.asarray(info.z)  # [100, N, K]: the opinions each tick's solve used
    g = runtime_game(game, "neural_nod")
    Z_train = np.asarray(opinion_unroll(pred, g, params, track, res.q))
    assert np.abs(Z_run).max() > 0.5 and np.ptp(Z_run[:, 0], axis=0).max() > 0.1  # the opinions do move
    np.testing.assert_allclose(Z_train[:100], Z_run, atol=1e-9, rtol=0)
    # the training windows' carried opinions (truncated backpropagation through L ticks) are the same
    races = np.asarray(res.q)[None]
    starts = np.array([0, 3, 10, 47, 90])
    ctx = D.opinion_context(races, Z_train[None], np.zeros(5, int), starts, 10)
    ig_game = ig.game_for("neural_nod", 2, 21)
    zc = jax.vmap(lambda c, q: ig.carried_opinions(pred, ig_game, params, track, c, q))(
        jax.tree_util.tree_map(jnp.asarray, ctx), jnp.asarray(races[0, starts]))
    np.testing.assert_allclose(np.asarray(zc), Z_train[starts], atol=1e-9, rtol=0)


def test_neutral_prior_starts_undecided_and_its_branches_are_the_expert_options(track):
    """The neutral NOD prior: the ego's options at z = 0 with b = 0 (an equilibrium) and lam =
    NEUTRAL_LAM; the stable branches of z = lam tanh z map to the expert's option values (on) and
    to nearly 0 (off); a small bias commits the carried opinion to its branch."""
    from nnod_planner.learning.expert import EXPERT_OPTIONS
    from nnod_planner.learning.networks import NEUTRAL_LAM

    pred = make_predictor("neural_nod", 2, (8, 8), nod_prior="neutral")
    p0 = prior_params(pred.init(jax.random.PRNGKey(0), jnp.float64))
    q = grid_start(track, 500.0, jnp.array([0.0, 10.0]), jnp.array([0.0, 0.0]), jnp.array([14.0, 14.0]))
    eta = pred.eta(p0, track, q[None])
    np.testing.assert_allclose(np.asarray(eta.lam), [NEUTRAL_LAM], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(eta.b)[0, 0, :4], 0.0, atol=1e-9)
    zp = np.asarray(pred.z0(p0, track, q))
    np.testing.assert_allclose(zp[0, :4], 0.0, atol=1e-12)
    np.testing.assert_allclose(zp[1], prior_opinions(2)[1], atol=1e-9)  # the rival's row as in the game prior
    zs = 3.0
    for _ in range(100):  # the stable branch of z = lam tanh z (d = alpha = 1)
        zs = NEUTRAL_LAM * np.tanh(zs)
    on = np.asarray(opinion_weights(jnp.full((2, 4), zs)))[0, :4]
    off = np.asarray(opinion_weights(jnp.full((2, 4), -zs)))[0, :4]
    lanes = max(w for _, o in EXPERT_OPTIONS for w in o)
    assert np.all(np.abs(on - lanes) < 0.6) and np.all(off < 0.1), (on, off)
    # Carried from the neutral point, a bias of +-0.05 on one option settles on its branch.
    mask = option_mask(2)
    e = eta._replace(b=eta.b.at[0, 0, 2].set(0.05).at[0, 0, 3].set(-0.05))
    e = jax.tree_util.tree_map(lambda a: a[0], e)
    z = jnp.asarray(zp)
    for _ in range(100):
        z = nodm.nod_step(z, e, mask, 0.1)
    assert float(z[0, 2]) > 0.9 * zs and float(z[0, 3]) < -0.9 * zs


def test_untrained_prior_holds_the_fixed_game_weights(track):
    pred = make_predictor("neural_nod", 2, (8, 8))
    p0 = prior_params(pred.init(jax.random.PRNGKey(0), jnp.float64))
    q = grid_start(track, 500.0, jnp.array([0.0, 10.0]), jnp.array([0.0, 0.0]), jnp.array([14.0, 14.0]))
    Q = jnp.stack([q] * 31)
    g = runtime_game(RacingGame(n_cars=2), "neural_nod")
    Z = np.asarray(opinion_unroll(pred, g, p0, track, Q))
    np.testing.assert_allclose(Z, np.broadcast_to(prior_opinions(2), Z.shape), atol=1e-9)
    W = np.asarray(opinion_weights(jnp.asarray(Z[-1])))
    np.testing.assert_allclose(W[0, :3], [2.0, 0.04, 1.0], atol=1e-9)
    assert abs(W[1, 0] - 15.0) < 1e-6


def test_checkpoint_selection_can_pick_the_untrained_prior(track):
    from nnod_planner.learning.select import closed_loop_table, select

    pred = make_predictor("mlp_ig", 2, (8, 8))
    p = pred.init(jax.random.PRNGKey(0), jnp.float64)
    broken = jax.tree_util.tree_map(lambda a: a, p)  # a model that tells the ego to follow the rival forever
    broken["h_theta"]["out"]["bias"] = jnp.asarray([-20.0, 20.0, -20.0, -20.0, -20.0, -20.0, -20.0])
    cost = CostParams(v_scale=jnp.array([0.7, 0.55]))
    table = closed_loop_table(pred, {"trained": broken, "prior": prior_params(p)}, track, cost, races=4,
                              duration=6.0, batch=4)
    assert select(table) == "prior", table


def test_rival_role_selection_scores_a_clone_that_races_like_the_rival():
    from types import SimpleNamespace

    from nnod_planner.learning.select import RIVAL_PACE, closed_loop_table, rival_metrics, select

    ref = np.array([300.0, 300.0, 300.0, 300.0])

    def final(progress, collided=(False,) * 4, off=(False,) * 4):
        z = np.zeros(4, bool)
        return SimpleNamespace(progress=np.stack([np.full(4, 250.0), progress], -1),
                               collided=np.stack([z, collided], -1), off_track=np.stack([z, off], -1))

    racing = rival_metrics(final(np.array([300.0, 290.0, 310.0, 250.0])), ref)
    assert racing["rival_ok"] == 1.0 and 0.9 < racing["pace"] < 1.0
    parked = rival_metrics(final(np.array([2.0, 0.0, 1.0, 3.0])), ref)  # clean but parked: not a rival
    assert parked["rival_ok"] == 0.0
    slow = rival_metrics(final(ref * (RIVAL_PACE - 0.01)), ref)
    assert slow["rival_ok"] == 0.0
    crashing = rival_metrics(final(ref, collided=(True, False, False, False), off=(False, True, False, False)), ref)
    assert crashing["rival_ok"] == 0.5 and crashing["n_collided"] == 1 and crashing["n_off_track"] == 1
    assert select({"prior": parked, "crashing": crashing, "last": racing}) == "last"
    with pytest.raises(ValueError, match="role"):
        closed_loop_table(None, {}, None, CostParams(), races=1, duration=1.0, role="referee")


def test_mcnemar_exact():
    from nnod_planner.evaluation.metrics import mcnemar

    a = np.array([0] * 8 + [1] * 12, bool)  # 8 trials turn from unsafe to safe, none back
    r = mcnemar(a, np.ones(20, bool))
    assert (r["b01"], r["b10"]) == (8, 0) and abs(r["p"] - 2 / 256) < 1e-12
    assert mcnemar(a, a)["p"] == 1.0
    assert abs(mcnemar(np.array([1, 0, 1, 0], bool), np.array([0, 1, 0, 1], bool))["p"] - 1.0) < 1e-12


def test_expert_beats_the_fixed_weight_game_on_overtakes(track):
    """The demonstrator must be worth imitating: on 10 seeded scenarios (seed 13: neither the
    data, the evaluation, the validation races nor the expert's tuning races, which were seed 11
    on 2026-12-18 and seed 1000 before) of 20 s it overtakes more often than the fixed-weight
    game, at an equal or better safe rate. Both as the evaluation races them: plan steps of
    defaults.PLAN_DT, the egos' contact guard (the expert, which scores its own plans, has none),
    the game ego's stall stop (the expert and the rival keep the scenario's rule)."""
    from nnod_planner.defaults import CONTACT_GUARD, PLAN_DT, SCENARIO_STALL_STOP, STALL_STOP
    from nnod_planner.evaluation.methods import ego_weights
    from nnod_planner.evaluation.trials import draw_trials
    from nnod_planner.learning.expert import expert_policy

    game = RacingGame(n_cars=2, dt=PLAN_DT, stall_stop=SCENARIO_STALL_STOP)
    ego_game = game._replace(contact_guard=CONTACT_GUARD)
    cost = CostParams(v_scale=jnp.array([0.7, 0.55]))
    q0s, thetas, _ = draw_trials(13, 10, track, "id")
    rival = game_policy(game, 1, None, cost)
    egos = {"game": (game_policy(ego_game._replace(stall_stop=STALL_STOP), 0, ego_weights(2), cost), False),
            "expert": (expert_policy(ego_game, cost), True)}
    out = {}
    for name, (ego, privileged) in egos.items():
        run = jax.jit(jax.vmap(lambda q, th: run_race(track, q, (ego, rival), 200,
                                                       params=(th if privileged else None, th)).outcome))
        o = jax.tree_util.tree_map(np.asarray, run(q0s, thetas))
        out[name] = (int(o.safe.sum()), int(o.overtook.sum()))
    assert out["expert"][1] > out["game"][1] and out["expert"][0] >= out["game"][0], out


def test_expert_options_lie_inside_the_learned_weight_map():
    """Every weight of the expert's option sets is one a learned opinion can reach: below the
    map's w_max (costs.OPINION_WMAX) for every ego slot, so the inverse game can fit it."""
    from nnod_planner.learning.expert import EXPERT_OPTIONS

    _, wmax = _weight_bounds(2)
    W = np.array([w for _, w in EXPERT_OPTIONS])
    assert (W >= 0).all() and (W < wmax[0, :4]).all(), (W, wmax[0, :4])
    for w in W:  # each positive weight has a finite opinion that maps back to it
        z = weight_opinions(np.array([w, [30.0, 0.0, 0.0, 0.0]]))
        back = np.asarray(opinion_weights(jnp.asarray(z)))[0]
        np.testing.assert_allclose(back[w > 0], w[w > 0], rtol=1e-9)


def test_dagger_labels_are_the_experts_controls_on_the_policys_states(track):
    from nnod_planner.learning.dagger import shadow
    from nnod_planner.learning.expert import expert_policy

    game = RacingGame(n_cars=2, horizon=6, max_iter=3)
    cost = CostParams(v_scale=jnp.array([0.7, 0.55]))
    pred = make_predictor("e2e_bc", 2, (8,))
    p = jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float64), pred.init(jax.random.PRNGKey(1)))
    bc = model_policy(pred, p, game, 0, cost)
    ex = expert_policy(game, cost)
    q0 = grid_start(track, 100.0, jnp.array([0.0, 12.0]), jnp.array([0.5, -0.5]), jnp.array([14.0, 13.0]))
    th = jnp.asarray(np.array([[0, 0, 1.0, 0], [10.0, 0.5, 0, 0]]))
    rival = game_policy(game, 1, None, cost)
    res = run_race(track, q0, (shadow(bc, ex), rival), 5, params=((None, th), th))
    # At every tick k the policy drives (the applied control is its own at state k) and the
    # label is what the expert does at the policy's state k, each with its memory carried.
    # (One compile each instead of op-by-op ticks; no second race of the policy alone.)
    act = jax.jit(lambda m, st: ex.act(th, m, st, track))
    act_bc = jax.jit(lambda m, st: bc.act(None, m, st, track))
    mem, mem_bc = ex.init(th, q0, track), bc.init(None, q0, track)
    for k in range(5):
        st = jax.tree_util.tree_map(lambda a: a[k], res.states)
        u_bc, mem_bc, _ = act_bc(mem_bc, st)
        np.testing.assert_allclose(np.asarray(res.u[k, 0]), np.asarray(u_bc), atol=1e-12)
        u, mem, _ = act(mem, st)
        np.testing.assert_allclose(np.asarray(res.info[0][k]), np.asarray(u), atol=1e-6)
    assert np.abs(np.asarray(res.u[:, 0]) - np.asarray(res.info[0])).max() > 1e-3  # the two differ


def test_option_search_is_the_expert_with_a_rival_model(track):
    """learning.expert.option_search_policy: with a rival model that returns the rival's true
    weights it drives exactly as the expert; it reads no params (a race that hands it other
    weights drives the same); with another rival model it drives differently."""
    from nnod_planner.learning.expert import expert_policy, option_search_policy

    game = RacingGame(n_cars=2, horizon=6, max_iter=3)
    cost = CostParams(v_scale=jnp.array([0.7, 0.55]))
    q0 = grid_start(track, 100.0, jnp.array([0.0, 12.0]), jnp.array([0.5, -0.5]), jnp.array([14.0, 13.0]))
    th = jnp.asarray(np.array([[0, 0, 1.0, 0], [10.0, 0.5, 0, 0]]))
    rival = game_policy(game, 1, None, cost)
    race = lambda ego, p: run_race(track, q0, (ego, rival), 8, params=(p, th)).q[:, 0]
    ex = race(expert_policy(game, cost), th)
    truth = option_search_policy(game, lambda track, q: th, cost)
    # params of one pytree structure, so that the two races share one compile
    np.testing.assert_array_equal(np.asarray(race(truth, jnp.zeros_like(th))), np.asarray(ex))
    np.testing.assert_array_equal(np.asarray(race(truth, th * 3.0)), np.asarray(ex))
    other = option_search_policy(game, lambda track, q: th.at[1, 0].set(0.0).at[1, 1].set(2.0), cost)
    assert np.abs(np.asarray(race(other, th)) - np.asarray(ex)).max() > 1e-3

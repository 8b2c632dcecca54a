"""E2E-BC with history features (`networks.history_features`, `nnod-train --history`): the
features' arithmetic, and one process for training and run time (the training windows' controls
equal the controls the run-time policy applied, tick by tick, with the memory's past states)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nnod_planner.costs import CostParams
from nnod_planner.learning import data as D
from nnod_planner.learning import inverse_game as ig
from nnod_planner.learning.checkpoint import load_checkpoint, save_checkpoint
from nnod_planner.learning.learned_policy import model_policy
from nnod_planner.learning.networks import features, history_features, make_predictor
from nnod_planner.planner_step import game_policy
from nnod_planner.racing_game import RacingGame
from race_sim.runner import grid_start, run_race
from race_sim.track import load_track
from race_sim.vehicle import clip_controls


@pytest.fixture(scope="module")
def track():
    return load_track("default")


def test_history_features_are_the_current_features_and_their_changes(track):
    q = [grid_start(track, s, jnp.array([0.0, 12.0]), jnp.array([0.5, -0.5]), jnp.array([14.0 + s / 50, 13.0]))
         for s in np.arange(11) * 1.5 + 100.0]
    Q = jnp.stack(q)  # [11, 2, 4], oldest first
    h = np.asarray(jax.jit(lambda Q: history_features(track, Q, (5, 10)))(Q))
    f = np.asarray(jax.jit(jax.vmap(lambda q: features(track, q, True)))(Q))
    F = f.shape[-1]
    assert h.shape == (3 * F,)
    np.testing.assert_allclose(h[:F], f[10], atol=1e-12)
    np.testing.assert_allclose(h[F:2 * F], f[10] - f[5], atol=1e-12)
    np.testing.assert_allclose(h[2 * F:], f[10] - f[0], atol=1e-12)
    assert np.abs(h[F:]).max() > 0.1  # the cars moved: the changes are not zero
    still = np.asarray(history_features(track, jnp.broadcast_to(Q[-1], Q.shape), (5, 10)))
    np.testing.assert_allclose(still[F:], 0.0, atol=1e-12)  # a cold start sees no change
    with pytest.raises(ValueError, match="history lags"):
        make_predictor("e2e_bc", 2, (8,), history=(5, 0))
    with pytest.raises(ValueError, match="history"):
        make_predictor("mlp_ig", 2, (8,), history=(5,))


def test_training_windows_see_what_the_run_time_policy_saw(track, tmp_path):
    pred = make_predictor("e2e_bc", 2, (16,), history=(3, 6))
    p = jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.float64), pred.init(jax.random.PRNGKey(2)))
    game = RacingGame(n_cars=2, horizon=6, max_iter=3)
    cost = CostParams(v_scale=jnp.array([0.7, 0.55]))
    q0 = grid_start(track, 100.0, jnp.array([0.0, 12.0]), jnp.array([0.5, -0.5]), jnp.array([14.0, 13.0]))
    th = jnp.asarray(np.array([[0, 0, 1.0, 0], [10.0, 0.5, 0, 0]]))
    S = 24
    res = run_race(track, q0, (model_policy(pred, p, game, 0, cost), game_policy(game, 1, None, cost)), S,
                   params=(None, th))
    x = np.asarray(res.q).reshape(S + 1, -1)
    u = np.asarray(res.u)
    ep = D.Episode("race", x, np.isfinite(x), u, np.isfinite(u))
    w = D.make_windows([ep], 8, 8)  # starts 0, 8, 16: the first begins the race (cold memory)
    ctx = D.opinion_context(D.filled_races([ep]), None, w.episode, w.start, pred.history_len)
    batch = ig.Window(jnp.asarray(w.x), jnp.asarray(w.mask_x), jnp.asarray(w.u), jnp.asarray(w.mask_u),
                      ctx=jax.tree_util.tree_map(jnp.asarray, ctx))
    _, U = jax.jit(lambda p, b: ig.model_predictions(pred, None, cost, p, track, b))(p, batch)
    got = clip_controls(jnp.asarray(np.asarray(res.q)[:24, 0]), U[:, :, 0].reshape(-1, 2))  # as the car applies it
    np.testing.assert_allclose(np.asarray(got), u[:24, 0], atol=1e-9)
    assert np.abs(np.diff(u[:, 0, 0])).max() > 1e-3  # the controls change: a real comparison
    # the checkpoint keeps the lags (and a network without them would not load these parameters)
    save_checkpoint(tmp_path, "e2e_bc", p, dict(n_cars=2, hidden=[16], history=[3, 6],
                                                norm=dict(feature_mean=list(np.zeros(72)), feature_std=list(np.ones(72)))))
    ck = load_checkpoint(tmp_path, "e2e_bc")
    assert ck.predictor().history == (3, 6)

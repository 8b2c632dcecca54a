"""E2E-BC's control mixture (networks.E2EBC `modes`, inverse_game.mixture_nll): the mixture NLL
by hand, one mode equal to the plain Gaussian loss, one-mode models unchanged, and on bimodal
demonstrations (half steer left, half right, from the same state) a mixture drives one of the
two controls while one mean drives between them."""
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from nnod_planner.learning.inverse_game import Sigma, Window, masked_gaussian, mixture_nll
from nnod_planner.learning.networks import E2EBC, make_predictor

SIG = Sigma()


def _window(u, mask_u):
    T, N = u.shape[:2]
    return Window(jnp.zeros((T + 1, N * 4)), jnp.zeros((T + 1, N * 4), bool), u, mask_u)


def test_mixture_nll_by_hand_and_one_mode_is_the_gaussian():
    rng = np.random.default_rng(0)
    T, N, M = 3, 2, 2
    u = jnp.asarray(rng.normal(size=(T, N, 2)) * [1.0, 0.05])
    mask = jnp.asarray(rng.uniform(size=(T, N, 2)) < 0.7)
    mu = jnp.asarray(rng.normal(size=(T, N, M, 2)) * [1.0, 0.05])
    logits = jnp.asarray(rng.normal(size=(T, N, M)))
    w = _window(u, mask)
    got, n = mixture_nll(mu, logits, w, SIG)
    s = np.asarray(SIG.u)
    want = 0.0
    for t in range(T):
        for i in range(N):
            m = np.asarray(mask[t, i])
            if not m.any():
                continue
            pi = np.exp(logits[t, i]) / np.exp(logits[t, i]).sum()
            r2 = [(((np.asarray(u[t, i]) - np.asarray(mu[t, i, k])) / s)[m] ** 2).sum() for k in range(M)]
            want -= np.log(sum(pi[k] * np.exp(-0.5 * r2[k]) for k in range(M)))
    np.testing.assert_allclose(float(got), want, rtol=1e-10)
    assert int(n) == int(mask.sum())
    # one mode: exactly the control part of the plain Gaussian loss
    one, n1 = mixture_nll(mu[:, :, :1], jnp.zeros((T, N, 1)), w, SIG)
    plain, n2 = masked_gaussian(jnp.zeros((T + 1, N, 4)), mu[:, :, 0], w, SIG)
    np.testing.assert_allclose(float(one), float(plain), rtol=1e-12)
    assert int(n1) == int(n2)


def test_one_mode_model_is_the_plain_regressor():
    """modes = 1 keeps the parameter shapes of the checkpoints trained before modes existed, and
    its mixture view is the control with a single zero logit."""
    f = jnp.linspace(-1.0, 1.0, 24)
    one = E2EBC(2, (8, 8))
    p = one.init(jax.random.PRNGKey(0), f)["params"]
    assert p["h_u"]["out"]["kernel"].shape == (8, 4)
    u = one.apply({"params": p}, f)
    mu, logits = one.apply({"params": p}, f, mixture=True)
    np.testing.assert_array_equal(np.asarray(mu[:, 0]), np.asarray(u))
    np.testing.assert_array_equal(np.asarray(logits), np.zeros((2, 1)))
    three = E2EBC(2, (8, 8), modes=3)
    p3 = three.init(jax.random.PRNGKey(0), f)["params"]
    assert p3["h_u"]["out"]["kernel"].shape == (8, 2 * 3 * 3)
    mu3, lg3 = three.apply({"params": p3}, f, mixture=True)
    u3 = three.apply({"params": p3}, f)
    k = np.argmax(np.asarray(lg3), -1)
    np.testing.assert_array_equal(np.asarray(u3), np.asarray(mu3)[np.arange(2), k])
    with pytest.raises(ValueError, match="modes"):
        make_predictor("mlp_ig", 2, (8,), modes=2)
    with pytest.raises(ValueError, match="modes"):
        make_predictor("e2e_bc", 2, (8,), modes=0)


@pytest.mark.parametrize("modes", [1, 2])
def test_bimodal_demonstrations(modes):
    """The same state, steering +0.15 rad in half the demonstrations and -0.15 in the other half
    (a pass on either side). One mean learns ~0 (straight on, into what both avoid); two modes
    learn both sides, and the control is one of them."""
    module = E2EBC(1, (32, 32), modes=modes)
    f = jnp.broadcast_to(jnp.asarray(np.random.default_rng(1).normal(size=6)), (64, 6))  # one state
    steer = jnp.where(jnp.arange(64) % 2 == 0, 0.15, -0.15)
    u = jnp.stack([jnp.full(64, 1.0), steer], -1)[:, None, :]  # [64 ticks, 1 car, 2]
    w = _window(u, jnp.ones_like(u, bool))
    params = module.init(jax.random.PRNGKey(3), f[0])["params"]
    tx = optax.adam(3e-3)
    opt = tx.init(params)

    def loss(p):
        mu, lg = module.apply({"params": p}, f, mixture=True)
        s, n = mixture_nll(mu, lg, w, SIG)
        return s / n

    @jax.jit
    def step(p, o):
        g = jax.grad(loss)(p)
        upd, o = tx.update(g, o, p)
        return optax.apply_updates(p, upd), o

    for _ in range(600):
        params, opt = step(params, opt)
    drive = float(module.apply({"params": params}, f[0])[0, 1])
    if modes == 1:
        assert abs(drive) < 0.02, drive
    else:
        mu, lg = module.apply({"params": params}, f[0], mixture=True)
        sides = np.sort(np.asarray(mu)[0, :, 1])
        np.testing.assert_allclose(sides, [-0.15, 0.15], atol=0.01)
        np.testing.assert_allclose(np.asarray(jax.nn.softmax(lg[0])), [0.5, 0.5], atol=0.05)
        assert abs(abs(drive) - 0.15) < 0.01, drive


def test_feedforward_steering_is_the_racing_lines_at_the_prior(tmp_path):
    """With `feedforward` the untrained prior (output layer zeroed) steers atan(L kappa_race) at
    each car, and the checkpoint round trip keeps the head (modes, feedforward)."""
    from nnod_planner.learning.checkpoint import load_checkpoint, save_checkpoint
    from nnod_planner.learning.networks import prior_params, steer_feedforward
    from race_sim.track import load_track

    track = load_track("default")
    pred = make_predictor("e2e_bc", 2, (8,), modes=2, feedforward=True)
    p = prior_params(pred.init(jax.random.PRNGKey(0)))
    s = jnp.array([[150.0, 170.0], [900.0, 905.0]])
    from race_sim import track as trk
    pose = jax.jit(lambda s: (trk.to_xy(track, s, jnp.zeros_like(s)), trk.lookup(track, s).heading))
    xy, psi = pose(s)  # (each jitted: op by op this test compiled ~12 s of kernels)
    Q = jnp.concatenate([xy, psi[..., None], jnp.full(s.shape + (1,), 20.0)], -1)  # [2 ticks, 2 cars, 4]
    u = np.asarray(jax.jit(pred.control)(p, track, Q))
    ff = np.asarray(jax.jit(steer_feedforward, static_argnums=2)(track, Q, 2.9))
    assert np.abs(ff).max() > 1e-3  # the test points are in corners
    np.testing.assert_allclose(u[..., 1], ff, atol=1e-9)
    assert np.all(u[..., 0] < 0)  # mid-box acceleration: the prior brakes
    stats = dict(feature_mean=np.asarray(pred.norm.mean).tolist(), feature_std=np.asarray(pred.norm.std).tolist())
    save_checkpoint(tmp_path, "e2e_bc", p, dict(n_cars=2, hidden=[8], modes=2, feedforward=True, norm=stats))
    ck = load_checkpoint(tmp_path, kind="e2e_bc")
    assert (ck.predictor().module.modes, ck.predictor().module.feedforward) == (2, True)
    np.testing.assert_array_equal(np.asarray(jax.jit(ck.predictor().control)(ck.params, track, Q)), u)


def test_batch_loss_of_a_mixture_model_is_its_mixture_nll():
    """inverse_game.batch_loss on a 2-mode E2E-BC: the mixture NLL per observed control entry of
    the filled observed states, and the predicted controls are the driving ones (`control`)."""
    from nnod_planner.costs import CostParams
    from nnod_planner.learning.inverse_game import batch_loss
    from race_sim import track as trk
    from race_sim.track import load_track

    track = load_track("default")
    pred = make_predictor("e2e_bc", 2, (8,), modes=2, feedforward=True)
    p = pred.init(jax.random.PRNGKey(2))
    s = jnp.array([[300.0, 310.0], [303.0, 313.0], [306.0, 316.0]])  # [T+1 = 3, N]
    xy = trk.to_xy(track, s, jnp.zeros_like(s))
    Q = jnp.concatenate([xy, trk.lookup(track, s).heading[..., None], jnp.full(s.shape + (1,), 25.0)], -1)
    rng = np.random.default_rng(4)
    u = jnp.asarray(rng.normal(size=(2, 2, 2)) * [1.0, 0.02])
    mask_u = jnp.asarray(rng.uniform(size=(2, 2, 2)) < 0.8)
    w = Window(Q.reshape(3, 8), jnp.ones((3, 8), bool), u, mask_u)
    batch = jax.tree_util.tree_map(lambda a: a[None], w)
    loss, (S, C, Qp, Up) = batch_loss(pred, None, CostParams(), SIG, p, track, batch, predictions=True)
    mu, lg = pred.mixture(p, track, Q[:-1])
    want, n = mixture_nll(mu, lg, w, SIG)
    np.testing.assert_allclose(float(loss), float(want) / int(n), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(Up[0]), np.asarray(pred.control(p, track, Q[:-1])), atol=1e-12)
    np.testing.assert_allclose(np.asarray(Qp[0]), np.asarray(Q), atol=1e-12)

"""nnod_planner.aot: jax.export artefacts reproduce the jitted function, are reused by a new
wrapper (a new process), are keyed on everything they close over, and survive corruption."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nnod_planner import aot


def poly(n, x, y):
    return jnp.sin(x) * n + y ** 2, {"s": jnp.sum(x)}


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setattr(aot, "_export_dir", lambda: tmp_path / "export")
    return tmp_path / "export"


def test_artefact_matches_jit_and_is_reused(cache, monkeypatch):
    x, y = jnp.linspace(0, 1, 5), jnp.arange(5.0)
    ref = jax.jit(poly, static_argnums=0)(3, x, y)
    out = aot.aot_jit(poly, "poly", static_argnums=(0,))(3, x, y)
    jax.tree_util.tree_map(np.testing.assert_array_equal, out, ref)
    files = list(cache.glob("poly-*.jaxexp"))
    assert len(files) == 1

    def no_export(*a, **k):
        raise AssertionError("re-exported although an artefact exists")

    monkeypatch.setattr(jax.export, "export", no_export)
    again = aot.aot_jit(poly, "poly", static_argnums=(0,))(3, x, y)  # a fresh wrapper = a new process
    jax.tree_util.tree_map(np.testing.assert_array_equal, again, ref)
    with pytest.raises(AssertionError, match="re-exported"):
        aot.aot_jit(poly, "poly", static_argnums=(0,))(4, x, y)  # another static value: another artefact
    with pytest.raises(AssertionError, match="re-exported"):
        aot.aot_jit(poly, "poly", static_argnums=(0,), key="other")(3, x, y)
    with pytest.raises(AssertionError, match="re-exported"):
        aot.aot_jit(poly, "poly", static_argnums=(0,))(3, x[:4], y[:4])  # other shapes


def test_corrupt_artefact_is_replaced(cache):
    x, y = jnp.ones(3), jnp.ones(3)
    f = aot.aot_jit(poly, "poly", static_argnums=(0,))
    f(2, x, y)
    (path,) = cache.glob("poly-*.jaxexp")
    path.write_bytes(b"not an artefact")
    out = aot.aot_jit(poly, "poly", static_argnums=(0,))(2, x, y)
    np.testing.assert_allclose(out[0], 2 * np.sin(1.0) + 1.0)
    assert path.read_bytes() != b"not an artefact"


def test_traced_calls_use_plain_jit(cache):
    f = aot.aot_jit(poly, "poly", static_argnums=(0,))
    xs = jnp.ones((4, 3))
    out = jax.vmap(lambda x: f(1, x, x)[0])(xs)
    np.testing.assert_allclose(out, np.sin(1.0) + 1.0)
    g = jax.grad(lambda x: f(1, x, x)[0].sum())(jnp.zeros(3))
    np.testing.assert_allclose(g, 1.0)
    assert not cache.exists() or not list(cache.glob("*.jaxexp"))


def test_racing_game_solve_through_artefact(cache):
    """The ILQ solve (NamedTuple arguments and outputs) round-trips through an artefact."""
    from race_sim.runner import grid_start
    from race_sim.track import load_track

    from nnod_planner.costs import CostParams, default_weights
    from nnod_planner.racing_game import RacingGame, _solve_impl

    track = load_track("default")
    g = RacingGame(n_cars=2, horizon=8, max_iter=3)
    q = grid_start(track, 100.0, jnp.array([0.0, 12.0]), jnp.array([0.5, -0.5]), jnp.array([20.0, 15.0]))
    z = jnp.asarray(default_weights(2))
    U0 = g.initial_controls(track, q)
    sol = g.solve(track, q, z, U0)
    assert list(cache.glob("racing_game.solve-*.jaxexp"))
    ref = jax.jit(_solve_impl, static_argnums=0)(g, track, q, z, U0, CostParams(), None)
    np.testing.assert_array_equal(np.asarray(sol.X), np.asarray(ref.X))
    assert int(sol.iterations) == int(ref.iterations)

"""Tests for nnod_planner.nod: the NOD field, integrators, masking and Theorem 1 utilities."""
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from nnod_planner import nod
from nnod_planner import nod_guard

# Racing layout: ego overtake/follow/inside/outside, rival block/inside/outside (+1 padded).
RACE_MASK = np.array([[1, 1, 1, 1], [1, 1, 1, 0]], bool)


def random_mask(rng, N, K):
    mask = rng.random((N, K)) < 0.75
    mask[np.arange(N), rng.integers(0, K, N)] = True  # every agent has an option
    return mask


def random_params(rng, N, K, scale=1.0, d=None, dtype=np.float64):
    """Random valid params (numpy draws, then cast)."""
    p = nod.NODParams(
        d=rng.uniform(0.3, 2.0, (N, K)) if d is None else np.full((N, K), d),
        b=rng.normal(0, 0.3, (N, K)),
        alpha=rng.uniform(0.0, 1.5, (N, K)),
        gamma=rng.normal(0, scale, (N, N, K)),
        beta=rng.uniform(0.0, scale, (N, K, K)),
        delta=rng.normal(0, scale, (N, N, K, K)),
        lam=np.asarray(rng.uniform(0.2, 2.0)),
    )
    return jax.tree.map(lambda x: jnp.asarray(x, dtype), p)


def field_loops(z, p, mask, s1=np.tanh, s2=np.tanh):
    """The paper's field, written literally with loops (independent reference)."""
    z, p = np.asarray(z, np.float64), jax.tree.map(lambda x: np.asarray(x, np.float64), p)
    N, K = mask.shape
    z = np.where(mask, z, 0.0)
    out = np.zeros((N, K))
    for i in range(N):
        for l in range(K):
            if not mask[i, l]:
                continue
            a1 = p.alpha[i, l] * z[i, l] + sum(p.gamma[i, j, l] * z[j, l] for j in range(N) if j != i)
            s = s1(a1)
            for q in range(K):
                if q == l or not mask[i, q]:
                    continue
                a2 = p.beta[i, l, q] * z[i, q] + sum(
                    p.delta[i, j, l, q] * z[j, q] for j in range(N) if j != i
                )
                s += s2(a2)
            out[i, l] = -p.d[i, l] * z[i, l] + p.b[i, l] + p.lam * s
    return out


def closed_form_j0(p, mask):
    """alpha on the diagonal, gamma / beta / delta off it, over active entries."""
    mask = np.asarray(mask, bool)
    p = jax.tree.map(np.asarray, p)
    idx = list(zip(*np.nonzero(mask)))
    J = np.zeros((len(idx), len(idx)))
    for r, (i, l) in enumerate(idx):
        for c, (j, q) in enumerate(idx):
            if i == j and l == q:
                J[r, c] = p.alpha[i, l]
            elif i != j and l == q:
                J[r, c] = p.gamma[i, j, l]
            elif i == j:
                J[r, c] = p.beta[i, l, q]
            elif mask[i, q]:  # the S2 sum runs over agent i's own options only
                J[r, c] = p.delta[i, j, l, q]
    return J


def growth(p, mask):
    return float(nod_guard.neutral_growth_rate(p, mask))


# ----------------------------------------------------------------------------------------
# Field, Jacobian, masking.
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("N,K,seed", [(2, 3, 0), (2, 4, 1), (3, 3, 2), (3, 4, 3)])
def test_field_matches_loop_reference(N, K, seed):
    rng = np.random.default_rng(seed)
    mask = RACE_MASK if (N, K) == (2, 4) else random_mask(rng, N, K)
    p = random_params(rng, N, K)
    z = rng.normal(0, 1.0, (N, K))
    np.testing.assert_allclose(nod.nod_field(jnp.asarray(z), p, mask), field_loops(z, p, mask),
                               rtol=1e-12, atol=1e-12)
    # Another saturation with S(0) = 0, S'(0) = 1.
    soft = lambda x: x / (1.0 + jnp.abs(x))  # noqa: E731
    np.testing.assert_allclose(
        nod.nod_field(jnp.asarray(z), p, mask, s1=soft, s2=jnp.tanh),
        field_loops(z, p, mask, s1=lambda x: x / (1 + abs(x))), rtol=1e-12, atol=1e-12)
    # float32 in, float32 out, close to float64.
    p32 = jax.tree.map(lambda x: x.astype(jnp.float32), p)
    f32 = nod.nod_field(jnp.asarray(z, jnp.float32), p32, mask)
    assert f32.dtype == jnp.float32
    np.testing.assert_allclose(f32, field_loops(z, p, mask), rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("N,K,seed", [(2, 3, 10), (2, 4, 11), (3, 3, 12), (3, 4, 13)])
def test_jacobian_matches_closed_form(N, K, seed):
    rng = np.random.default_rng(seed)
    mask = RACE_MASK if (N, K) == (2, 4) else random_mask(rng, N, K)
    p = random_params(rng, N, K)
    J0 = nod_guard.saturation_jacobian(p, mask)
    assert J0.shape == (mask.sum(), mask.sum())
    np.testing.assert_allclose(J0, closed_form_j0(p, mask), rtol=1e-12, atol=1e-12)
    # The whole linearisation agrees with autodiff of nod_field at z = 0.
    A = jax.jit(jax.jacfwd(
        lambda v: nod.flatten(nod.nod_field(nod.unflatten(v, mask), p, mask), mask)))(
        jnp.zeros(mask.sum()))
    np.testing.assert_allclose(nod_guard.linearization(p, mask), A, rtol=1e-12, atol=1e-12)


def test_flatten_roundtrip():
    z = jnp.arange(8.0).reshape(2, 4)
    v = nod.flatten(z, RACE_MASK)
    np.testing.assert_array_equal(v, [0, 1, 2, 3, 4, 5, 6])
    back = nod.unflatten(v, RACE_MASK)
    np.testing.assert_array_equal(back, np.where(RACE_MASK, z, 0))
    # Leading axes.
    zs = jnp.stack([z, 2 * z])
    assert nod.flatten(zs, RACE_MASK).shape == (2, 7)
    np.testing.assert_array_equal(nod.unflatten(nod.flatten(zs, RACE_MASK), RACE_MASK),
                                  np.where(RACE_MASK, zs, 0))


def _pad(p, z, pad_at, fill):
    """Insert a masked option slot at index pad_at (K -> K + 1), filled with `fill`."""
    def ins(x, axes):
        for ax in axes:
            x = np.insert(np.asarray(x), pad_at, fill, axis=ax)
        return jnp.asarray(x)
    pp = nod.NODParams(d=ins(p.d, [1]), b=ins(p.b, [1]), alpha=ins(p.alpha, [1]),
                       gamma=ins(p.gamma, [2]), beta=ins(p.beta, [1, 2]),
                       delta=ins(p.delta, [2, 3]), lam=p.lam)
    return pp, ins(z, [1])


@pytest.mark.parametrize("fill", [np.nan, 123.0])
@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_masked_padding_is_inert(fill, method):
    rng = np.random.default_rng(20)
    N, K = 2, 3
    p = random_params(rng, N, K)
    z0 = jnp.asarray(rng.normal(0, 0.5, (N, K)))
    mask = np.ones((N, K), bool)
    pp, zp0 = _pad(p, z0, 1, fill)  # garbage in the padded params and z0 slot
    maskp = np.insert(mask, 1, False, axis=1)

    zs = nod.nod_rollout(z0, p, mask, 0.1, 30, method)
    zsp = nod.nod_rollout(zp0, pp, maskp, 0.1, 30, method)
    assert np.all(zsp[:, :, 1] == 0.0)  # exactly zero, all times (including t = 0)
    np.testing.assert_allclose(np.delete(np.asarray(zsp), 1, axis=2), zs, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(nod_guard.saturation_jacobian(pp, maskp), nod_guard.saturation_jacobian(p, mask),
                               atol=1e-13)
    np.testing.assert_allclose(nod_guard.critical_attention(pp, maskp), nod_guard.critical_attention(p, mask),
                               rtol=1e-12)
    if np.isfinite(fill):
        # Masked z entries have no influence on anything (zero sensitivity).
        jac = jax.jit(jax.jacfwd(nod.nod_field))(zp0, pp, maskp)  # [N, K, N, K]
        assert np.all(np.asarray(jac)[:, :, :, 1] == 0.0)
        assert np.all(np.asarray(jac)[:, 1] == 0.0)


def test_race_mask_rival_slot_stays_zero():
    rng = np.random.default_rng(21)
    p = random_params(rng, 2, 4)
    z0 = jnp.asarray(rng.normal(0, 1, (2, 4)))  # garbage in the rival's 4th slot
    zs = nod.nod_rollout(z0, p, RACE_MASK, 0.1, 20, "rk4")
    assert np.all(zs[:, 1, 3] == 0.0)
    # Changing the masked z entry changes nothing.
    zs2 = nod.nod_rollout(z0.at[1, 3].set(1e3), p, RACE_MASK, 0.1, 20, "rk4")
    np.testing.assert_array_equal(zs, zs2)
    np.testing.assert_array_equal(nod.saturation(z0.at[1, 3].set(1e3), p, RACE_MASK),
                                  nod.saturation(z0.at[1, 3].set(0.0), p, RACE_MASK))


# ----------------------------------------------------------------------------------------
# Integrators and rollout.
# ----------------------------------------------------------------------------------------


def test_euler_rk4_convergence_orders():
    rng = np.random.default_rng(30)
    mask = RACE_MASK
    p = random_params(rng, 2, 4, scale=0.7)
    p = p._replace(lam=jnp.asarray(1.5))
    z0 = rng.normal(0, 0.8, (2, 4)) * mask
    T = 1.0
    fun = jax.jit(lambda t, v: nod.flatten(
        nod.nod_field(nod.unflatten(v, mask), p, mask), mask))
    ref = solve_ivp(fun, (0, T), nod.flatten(z0, mask), method="DOP853", rtol=1e-13, atol=1e-13)
    z_ref = ref.y[:, -1]

    def err(method, steps):
        roll = jax.jit(nod.nod_rollout, static_argnums=(4, 5))
        zT = roll(jnp.asarray(z0), p, mask, T / steps, steps, method)[-1]
        return float(np.max(np.abs(nod.flatten(zT, mask) - z_ref)))

    e_eu = [err("euler", s) for s in (40, 80, 160)]
    e_rk = [err("rk4", s) for s in (10, 20, 40)]
    for a, b in zip(e_eu, e_eu[1:]):
        assert 1.8 < a / b < 2.2, e_eu  # O(dt)
    for a, b in zip(e_rk, e_rk[1:]):
        assert 13.0 < a / b < 19.0, e_rk  # O(dt^4)
    assert e_rk[-1] < 1e-5 and e_eu[-1] < 5e-2


def test_rollout_time_varying_params():
    rng = np.random.default_rng(31)
    mask = RACE_MASK
    steps = 12
    ps = [random_params(rng, 2, 4) for _ in range(steps)]
    p_t = jax.tree.map(lambda *xs: jnp.stack(xs), *ps)
    z0 = jnp.asarray(rng.normal(0, 0.5, (2, 4)))
    zs = nod.nod_rollout(z0, p_t, mask, 0.05, steps, "rk4")
    assert zs.shape == (steps + 1, 2, 4)
    z = jnp.where(mask, z0, 0.0)
    np.testing.assert_array_equal(zs[0], z)
    for t in range(steps):
        z = nod.nod_step(z, ps[t], mask, 0.05, "rk4")
        np.testing.assert_allclose(zs[t + 1], z, rtol=1e-13, atol=1e-13)
    # Constant stacked params == fixed params.
    p_c = jax.tree.map(lambda x: jnp.broadcast_to(x, (steps,) + x.shape), ps[0])
    np.testing.assert_allclose(nod.nod_rollout(z0, p_c, mask, 0.05, steps),
                               nod.nod_rollout(z0, ps[0], mask, 0.05, steps), rtol=1e-14)
    with pytest.raises(ValueError):
        nod.nod_rollout(z0, p_t, mask, 0.05, steps + 1)
    with pytest.raises(ValueError):
        nod.nod_step(z0, ps[0], mask, 0.05, "midpoint")


def test_rollout_float32():
    p = nod.default_params(2, 4, gamma=0.2, beta=0.1, lam=2.0, dtype=jnp.float32)
    zs = jax.jit(nod.nod_rollout, static_argnums=(4, 5))(
        jnp.full((2, 4), 1e-3, jnp.float32), p, RACE_MASK, 0.1, 50, "rk4")
    assert zs.dtype == jnp.float32 and np.all(np.isfinite(zs))
    p64 = jax.tree.map(lambda x: x.astype(jnp.float64), p)
    zs64 = nod.nod_rollout(jnp.full((2, 4), 1e-3), p64, RACE_MASK, 0.1, 50, "rk4")
    np.testing.assert_allclose(zs, zs64, rtol=1e-4, atol=1e-5)


# ----------------------------------------------------------------------------------------
# Equilibria and the bifurcation (Theorem 1).
# ----------------------------------------------------------------------------------------


def _sim(p, mask, z0, steps, dt=0.05):
    return jax.jit(nod.nod_rollout, static_argnums=(4, 5))(jnp.asarray(z0), p, mask, dt, steps,
                                                         "rk4")


def test_neutral_equilibrium_and_bifurcation():
    rng = np.random.default_rng(40)
    mask = RACE_MASK
    # Weakly coupled racing pair, uniform damping: lam* is the exact bifurcation point.
    p = nod.default_params(2, 4, d=0.8, alpha=1.0)
    p = p._replace(gamma=jnp.asarray(rng.normal(0, 0.2, (2, 2, 4))),
                   beta=jnp.asarray(rng.uniform(0, 0.1, (2, 4, 4))),
                   delta=jnp.asarray(rng.normal(0, 0.1, (2, 2, 4, 4))))
    lam_star = float(nod_guard.critical_attention(p, mask))
    assert np.isfinite(lam_star) and lam_star > 0
    z_zero = jnp.zeros((2, 4))
    tiny = 1e-6 * rng.normal(size=(2, 4)) * mask

    # b = 0: z = 0 is an equilibrium (for any lam).
    for lam in (0.5 * lam_star, 2.0 * lam_star):
        assert np.all(nod.nod_field(z_zero, p._replace(lam=jnp.asarray(lam)), mask) == 0.0)

    # Below lam*: linearisation stable, tiny perturbations decay, tiny bias stays tiny.
    lo = p._replace(lam=jnp.asarray(0.5 * lam_star))
    assert np.max(np.real(np.linalg.eigvals(nod_guard.linearization(lo, mask)))) < 0
    assert not nod_guard.is_neutral_unstable(lo, mask)
    zs = _sim(lo, mask, tiny, 600)
    assert np.max(np.abs(zs[-1])) < 1e-3 * np.max(np.abs(tiny))
    zs_b = _sim(lo._replace(b=jnp.asarray(1e-6 * mask)), mask, z_zero, 600)
    assert np.max(np.abs(zs_b)) < 1e-4

    # Above lam*: unstable; a 1e-6 bias grows by orders of magnitude and settles at a
    # nonzero equilibrium.
    hi = p._replace(lam=jnp.asarray(2.0 * lam_star), b=jnp.asarray(1e-6 * mask))
    assert nod_guard.is_neutral_unstable(hi, mask)
    zs = _sim(hi, mask, z_zero, 2000)
    assert np.max(np.abs(zs[-1])) > 1e5 * 1e-6
    assert np.max(np.abs(nod.nod_field(zs[-1], hi, mask))) < 1e-8
    assert np.all(zs[:, 1, 3] == 0.0)

    # Bisection on lam of max Re sigma(-D + lam J0) crossing zero.
    g = lambda lam: growth(p._replace(lam=jnp.asarray(lam)), mask)  # noqa: E731
    a, b = 0.0, 1.0
    while g(b) <= 0:
        b *= 2.0
    for _ in range(80):
        m = 0.5 * (a + b)
        a, b = (m, b) if g(m) <= 0 else (a, m)
    assert abs(0.5 * (a + b) - lam_star) < 1e-6


def test_critical_attention_inf_without_positive_eigenvalue():
    mask = np.ones((2, 1), bool)
    p = nod.default_params(2, 1, alpha=0.0)
    assert np.isinf(nod_guard.critical_attention(p, mask))
    skew = p._replace(gamma=jnp.asarray([[[0.0], [1.0]], [[-1.0], [0.0]]]))  # sigma(J0) = +-i
    assert np.isinf(nod_guard.critical_attention(skew, mask))
    assert not nod_guard.is_neutral_unstable(skew._replace(lam=jnp.asarray(100.0)), mask)


def counterexample():
    """Non-uniform D: lam > lam* and yet z = 0 is stable (J0 non-normal)."""
    mask = np.ones((2, 1), bool)
    p = nod.default_params(2, 1, d=0.0)._replace(
        d=jnp.asarray([[1.5], [0.9]]), alpha=jnp.asarray([[3.0], [0.0]]),
        gamma=jnp.asarray([[[0.0], [1.0]], [[-1.0], [0.0]]]), lam=jnp.asarray(0.1))
    return p, mask


def test_theorem_bound_inexact_for_nonuniform_damping():
    p, mask = counterexample()
    lam_star = float(nod_guard.critical_attention(p, mask))
    np.testing.assert_allclose(lam_star, 1.5 / ((3 + np.sqrt(5)) / 2), rtol=1e-12)
    q = p._replace(lam=jnp.asarray(1.1 * lam_star))
    assert growth(q, mask) < 0  # stable despite lam > lam*
    zs = _sim(q, mask, [[1e-3], [1e-3]], 2000)
    assert np.max(np.abs(zs[-1])) < 1e-6
    # The guard's verification step catches it: one doubling is needed here.
    r = nod_guard.break_indecision(p, mask, margin=0.1)
    assert float(r.lam) == pytest.approx(2 * 1.1 * lam_star, rel=1e-12)
    assert growth(r, mask) >= 0.1


# ----------------------------------------------------------------------------------------
# break_indecision.
# ----------------------------------------------------------------------------------------


def _cases():
    rng = np.random.default_rng(50)
    out = []
    for seed in range(12):
        N, K = [(2, 3), (2, 4), (3, 3), (3, 4)][seed % 4]
        mask = RACE_MASK if (N, K) == (2, 4) else random_mask(rng, N, K)
        p = random_params(rng, N, K, scale=rng.choice([0.05, 0.5, 2.0]))
        if seed % 3 == 0:
            p = p._replace(alpha=jnp.zeros_like(p.alpha))
        if seed % 5 == 0:
            p = p._replace(lam=jnp.asarray(rng.uniform(1e-3, 1e-2)))
        out.append((f"rand{seed}", p, mask))
    # J0 = 0 (alpha = 0, no coupling), J0 skew (pure imaginary spectrum), J0 nilpotent.
    mask = np.ones((2, 2), bool)
    z = nod.default_params(2, 2, alpha=0.0, d=0.0)._replace(d=jnp.asarray([[0.5, 2.0], [1.0, 3.0]]))
    out.append(("zero", z, mask))
    g = np.zeros((2, 2, 2))
    g[0, 1], g[1, 0] = 1.0, -1.0
    out.append(("skew", z._replace(gamma=jnp.asarray(g)), mask))
    g = np.zeros((2, 2, 2))
    g[0, 1] = 5.0
    out.append(("nilpotent", z._replace(gamma=jnp.asarray(g)), mask))
    out.append(("counterexample",) + counterexample())
    return out


CASES = _cases()


@pytest.mark.parametrize("name,p,mask", CASES, ids=[c[0] for c in CASES])
def test_break_indecision(name, p, mask):
    margin = 0.1
    q = nod_guard.break_indecision(p, mask, margin)
    assert growth(q, mask) >= margin - 1e-9
    assert nod_guard.is_neutral_unstable(q, mask)
    assert float(q.lam) >= float(p.lam)
    assert np.all(np.asarray(q.alpha) >= np.asarray(p.alpha))
    for f in ("d", "b", "gamma", "beta", "delta"):
        np.testing.assert_array_equal(getattr(q, f), getattr(p, f))
    np.testing.assert_array_equal(np.asarray(q.alpha)[~mask], np.asarray(p.alpha)[~mask])
    # J0's spectrum moved by exactly the uniform alpha shift c.
    c = np.asarray(q.alpha - p.alpha)[mask]
    assert np.allclose(c, c[0], atol=1e-14)
    ev_p = np.sort_complex(np.linalg.eigvals(closed_form_j0(p, mask)))
    ev_q = np.sort_complex(np.linalg.eigvals(closed_form_j0(q, mask)))
    np.testing.assert_allclose(ev_q, ev_p + c[0], atol=1e-6)
    assert np.max(ev_q.real) >= margin - 1e-9
    # Idempotent: the result passes its own guard unchanged.
    q2 = nod_guard.break_indecision(q, mask, margin)
    assert float(q2.lam) == float(q.lam)
    np.testing.assert_array_equal(q2.alpha, q.alpha)


@pytest.mark.parametrize("seed", range(6))
def test_break_indecision_keeps_valid_lam(seed):
    rng = np.random.default_rng(60 + seed)
    N, K = [(2, 3), (3, 4)][seed % 2]
    mask = random_mask(rng, N, K)
    margin = 0.1
    p = random_params(rng, N, K, scale=0.5)
    p = p._replace(alpha=p.alpha + 1.0)  # max Re sigma(J0) >= margin
    assert float(np.max(np.linalg.eigvals(closed_form_j0(p, mask)).real)) >= margin
    lam_star = float(nod_guard.critical_attention(p, mask))
    p = p._replace(lam=jnp.asarray(rng.uniform(1.2, 4.0) * (1 + margin) * lam_star))
    assert growth(p, mask) >= margin
    q = nod_guard.break_indecision(p, mask, margin)
    assert float(q.lam) == float(p.lam)
    np.testing.assert_array_equal(q.alpha, p.alpha)
    # Below the bound lam is raised to exactly (1 + margin) lam* when the check then passes.
    lo = p._replace(lam=jnp.asarray(0.5 * lam_star))
    r = nod_guard.break_indecision(lo, mask, margin)
    if growth(lo._replace(lam=jnp.asarray((1 + margin) * lam_star)), mask) >= margin:
        assert float(r.lam) == pytest.approx((1 + margin) * lam_star, rel=1e-12)
    else:
        assert float(r.lam) > (1 + margin) * lam_star


@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32])
def test_break_indecision_jit(dtype):
    name, p, mask = CASES[1]
    p = jax.tree.map(lambda x: x.astype(dtype), p._replace(alpha=jnp.zeros_like(p.alpha)))
    f = jax.jit(functools.partial(nod_guard.break_indecision, opt_mask=mask, margin=0.1))
    jaxpr = str(jax.make_jaxpr(f)(p))
    assert "callback" not in jaxpr
    q = f(p)
    q_eager = nod_guard.break_indecision(p, mask, 0.1)
    assert q.lam.dtype == dtype and q.alpha.dtype == dtype
    tol = 1e-12 if dtype == jnp.float64 else 1e-5
    np.testing.assert_allclose(q.lam, q_eager.lam, rtol=tol)
    np.testing.assert_allclose(q.alpha, q_eager.alpha, rtol=tol, atol=tol)
    q64 = jax.tree.map(lambda x: x.astype(jnp.float64), q)
    assert growth(q64, mask) >= 0.1 - (1e-9 if dtype == jnp.float64 else 1e-5)
    # vmap over a batch and gradients (through lam*) are available.
    batch = jax.tree.map(lambda x: jnp.stack([x, 2 * x]), p)
    qb = jax.vmap(f)(batch)
    assert qb.lam.shape == (2,)
    if dtype == jnp.float64:
        gr = jax.grad(lambda p: f(p).lam)(p)
        assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(gr))


def test_break_indecision_rejects_bad_margin():
    p, mask = counterexample()
    with pytest.raises(ValueError):
        nod_guard.break_indecision(p, mask, margin=0.0)


# ----------------------------------------------------------------------------------------
# Parameters.
# ----------------------------------------------------------------------------------------


def _total(raw):
    return sum(jnp.sum(x) for x in jax.tree.leaves(nod.constrain(raw)))


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_constrain_extreme(dtype):
    # Leading axis 3: all +1e6, all -1e6, and a mix of extremes and moderate values.
    rng = np.random.default_rng(0)
    shapes = nod.default_params(3, 4)
    raw = jax.tree.map(lambda x: jnp.asarray(np.stack([
        np.full(x.shape, 1e6), np.full(x.shape, -1e6),
        rng.choice([-1e6, 1e6, -3.0, 0.0, 3.0], x.shape)]), dtype), shapes)
    q = nod.constrain(raw)
    for x in jax.tree.leaves(q):
        assert x.dtype == dtype and np.all(np.isfinite(x))
    assert q.lam.shape == (3,)
    assert np.all(q.d > 0) and np.all(q.lam > 0)
    assert np.all(q.alpha >= 0) and np.all(q.beta >= 0)
    np.testing.assert_array_equal(q.b, raw.b)
    gr = jax.jit(jax.grad(_total))(raw)
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(gr))


def test_default_params():
    p = nod.default_params(2, 4)
    assert p.d.shape == (2, 4) and p.gamma.shape == (2, 2, 4)
    assert p.beta.shape == (2, 4, 4) and p.delta.shape == (2, 2, 4, 4) and p.lam.shape == ()
    # Uncoupled, d = alpha = 1: lam* = 1, neutral at lam = 1, unstable just above.
    assert float(nod_guard.critical_attention(p, RACE_MASK)) == pytest.approx(1.0)
    assert not nod_guard.is_neutral_unstable(p, RACE_MASK)
    assert nod_guard.is_neutral_unstable(p._replace(lam=jnp.asarray(1.01)), RACE_MASK)
    assert nod.default_params(2, 3, dtype=jnp.float32).alpha.dtype == jnp.float32

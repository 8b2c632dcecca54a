"""The ILQ game solver: exact on LQ problems, Gauss-Newton pieces against autodiff."""
import jax
import jax.numpy as jnp
import numpy as np

from nnod_planner.ilq_game import EXP, HINGE_SQ, LINEAR, SQUARE, ResidualCost, penalty, quadratize, solve_game
from nnod_planner.lq_game import solve_lq_game

T, N, m, n = 8, 2, 2, 4
A = jnp.array([[1.0, 0, 0.1, 0], [0, 1, 0, 0.1], [0, 0, 1, 0], [0, 0, 0, 1]])
B0 = jnp.array([[0.005, 0], [0, 0.005], [0.1, 0], [0, 0.1]])


def lin_dyn(x, u, t, args):
    # one shared point mass pushed by both players (a linear game)
    return A @ x + B0 @ u[0] + 0.5 * B0 @ u[1]


def residuals(x, u, t, args):
    goal0, goal1 = args
    return jnp.concatenate([x[:2] - goal0, x[:2] - goal1, u[0], u[1]])


def weights(x, t, args):
    return jnp.array([[1.0, 1.0, 0, 0, 0.1, 0.1, 0, 0], [0, 0, 2.0, 2.0, 0, 0, 0.3, 0.3]])


COST = ResidualCost(residuals, weights, (SQUARE,) * 8)
ARGS = (jnp.array([1.0, 2.0]), jnp.array([-1.0, 0.5]))


def test_on_a_linear_quadratic_game_ilq_equals_the_lq_solution():
    x0 = jnp.array([0.0, 0.0, 0.5, -0.2])
    sol = jax.jit(lambda x0, U0: solve_game(lin_dyn, COST, x0, U0, ARGS, tol=1e-10, r_reg=0.0, reg=0.0))(
        x0, jnp.zeros((T, N, m)))
    assert sol.converged
    # Direct LQ solve in absolute coordinates: cost_i = sum_k w (r_k)^2 has Q = 2 w J'J, l = 2 w J'r(0)
    Jx, Ju = jax.jacfwd(residuals, argnums=(0, 1))(jnp.zeros(n), jnp.zeros((N, m)), 0, ARGS)
    r0 = residuals(jnp.zeros(n), jnp.zeros((N, m)), 0, ARGS)
    w = weights(None, 0, ARGS)
    Q = 2 * jnp.einsum("ik,ka,kb->iab", w, Jx, Jx)
    l = 2 * jnp.einsum("ik,ka,k->ia", w, Jx, r0)
    R = 2 * jnp.einsum("ik,kja,kjb->ijab", w, Ju, Ju)
    B = jnp.stack([B0, 0.5 * B0])
    P, alpha = solve_lq_game(jnp.broadcast_to(A, (T, n, n)), jnp.broadcast_to(B, (T, N, n, m)),
                             jnp.broadcast_to(Q, (T + 1, N, n, n)), jnp.broadcast_to(l, (T + 1, N, n)),
                             jnp.broadcast_to(R, (T, N, N, m, m)), jnp.zeros((T, N, N, m)))
    x, U = x0, []
    for t in range(T):
        u = -jnp.einsum("imn,n->im", P[t], x) - alpha[t]
        U.append(u)
        x = lin_dyn(x, u, t, ARGS)
    np.testing.assert_allclose(sol.U, jnp.stack(U), atol=1e-6)
    np.testing.assert_allclose(sol.X[-1], x, atol=1e-6)


def test_penalty_derivatives_match_autodiff():
    kinds = jnp.array([SQUARE, LINEAR, EXP, HINGE_SQ, HINGE_SQ, EXP])
    r = jnp.array([0.7, -1.3, 0.4, 0.6, -0.5, -2.0])
    rho, d1, d2 = penalty(kinds, r)
    f = lambda r: penalty(kinds, r)[0]
    np.testing.assert_allclose(d1, jnp.diag(jax.jacfwd(f)(r)), rtol=1e-10)
    np.testing.assert_allclose(d2, jnp.diag(jax.hessian(lambda r: f(r).sum())(r)), rtol=1e-10)


def test_gauss_newton_quadratisation_gradient_is_exact_and_hessian_psd():
    def res(x, u, t, args):
        return jnp.stack([jnp.sin(x[0]) * x[1], x[2] ** 2 - 1.0, u[0, 0] * x[3], u[1, 1] - x[0], 3.0 - jnp.hypot(x[0], x[1])])

    def wts(x, t, args):  # weights that depend on the state, one of them negative
        return jnp.array([[1.0, x[3], 0.5, 0.0, 2.0], [-0.7, 1.0, 0.0, 1.0, 0.0]])

    cost = ResidualCost(res, wts, (SQUARE, EXP, SQUARE, LINEAR, HINGE_SQ))
    x, u = jnp.array([0.3, 1.2, -0.4, 0.8]), jnp.array([[0.5, -0.1], [0.2, 0.9]])
    Q, l, R, r, H = quadratize(cost, x, u, 0, ())
    gx = jax.jacfwd(lambda x: cost.stage(x, u, 0, ()))(x)
    gu = jax.jacfwd(lambda u: cost.stage(x, u, 0, ()))(u)
    np.testing.assert_allclose(l, gx, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(r, gu, rtol=1e-10, atol=1e-12)
    for i in range(N):
        assert np.linalg.eigvalsh(Q[i]).min() > -1e-12
        assert np.linalg.eigvalsh(R[i, i]).min() > -1e-12


def test_shift_controls_integer_and_fractional():
    """Whole steps shift exactly (the last control repeated); a fraction interpolates: a plan
    of 0.2 s steps replanned every 0.1 s advances half a step."""
    from nnod_planner.ilq_game import shift_controls

    U = jnp.arange(10.0).reshape(5, 1, 2)  # [T, N, m], linear in t: U[t] = (2t, 2t + 1)
    assert np.array_equal(shift_controls(U), jnp.concatenate([U[1:], U[-1:]], 0))
    assert np.array_equal(shift_controls(U, 2.0), jnp.concatenate([U[2:], U[-1:], U[-1:]], 0))
    half = shift_controls(U, 0.5)
    assert np.allclose(half[:4], U[:4] + 1.0)  # halfway to the next step: +0.5 step of slope 2
    assert np.array_equal(half[4], U[4])  # the end held

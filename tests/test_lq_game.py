"""The LQ game's feedback Nash strategies against independent checks.

1. Per step, the strategies solve the coupled first-order conditions (a dense solve built here).
2. Best response: with the others held at their feedback strategies, player i's problem from a
   given x0 is a convex QP in its open-loop controls; its dense solution (Hessian and gradient by
   autodiff of a plain simulation) must equal the equilibrium's own controls, so no unilateral
   deviation lowers the player's cost.
"""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from nnod_planner import lq_game

# One compile per shape, not one per primitive: op-by-op autodiff of the python-looped checks
# below compiled hundreds of small kernels per test.
solve_lq_game = jax.jit(lq_game.solve_lq_game, static_argnames=("return_value",))


@jax.jit
def best_response_qp(i, x0, game, P, alpha, H=None):
    """Hessian [T m, T m] and gradient [T m] at 0 of player i's cost in its open-loop controls
    (i traced: one compile serves every player)."""
    T, m = P.shape[0], P.shape[2]
    f = lambda Ui: cost_of_player(i, Ui.reshape(T, m), x0, game, P, alpha, H)
    z = jnp.zeros(T * m, x0.dtype)
    return jax.hessian(f)(z), jax.grad(f)(z)


@jax.jit
def deviation_costs(i, x0, game, P, alpha, U):
    """Player i's cost [B] for each open-loop sequence U [B, T m]."""
    T, m = P.shape[0], P.shape[2]
    return jax.vmap(lambda u: cost_of_player(i, u.reshape(T, m), x0, game, P, alpha))(U)


def random_game(seed, N, n, m, T):
    """A random LQ game (numpy draws: op-by-op jax.random compiles a kernel per shape, ~9 s)."""
    rng = np.random.default_rng(seed)
    A = np.eye(n) + 0.3 * rng.normal(size=(T, n, n))
    B = 0.5 * rng.normal(size=(T, N, n, m))
    Lq = rng.normal(size=(T + 1, N, n, n))
    Q = np.einsum("tiab,tiac->tibc", Lq, Lq) / n  # symmetric PSD
    l = rng.normal(size=(T + 1, N, n))
    Lr = rng.normal(size=(T, N, N, m, m))
    R = np.einsum("tijab,tijac->tijbc", Lr, Lr) / m  # PSD for every (i, j)
    R = R + np.eye(N)[None, :, :, None, None] * np.eye(m)  # R^{ii} positive definite
    r = rng.normal(size=(T, N, N, m))
    x0 = rng.normal(size=(n,))
    return tuple(jnp.asarray(a) for a in (A, B, Q, l, R, r, x0))


def stage_cost(i, x, us, Q, l, R, r, H=None):
    c = 0.5 * x @ Q[i] @ x + l[i] @ x
    for j in range(len(us)):
        c += 0.5 * us[j] @ R[i, j] @ us[j] + r[i, j] @ us[j]
        if H is not None:
            c += us[j] @ H[i, j] @ x
    return c


def cost_of_player(i, Ui, x0, game, P, alpha, H=None):
    """J^i when player i plays the open-loop sequence Ui [T, m] and the others their strategies
    (H [T, N, N, m, n]: the state-control cross terms, or None)."""
    A, B, Q, l, R, r, _ = game
    T, N = B.shape[0], B.shape[1]
    x, J = x0, 0.0
    for t in range(T):
        us = [jnp.where(j == i, Ui[t], -P[t, j] @ x - alpha[t, j]) for j in range(N)]
        J += stage_cost(i, x, us, Q[t], l[t], R[t], r[t], None if H is None else H[t])
        x = A[t] @ x + sum(B[t, j] @ us[j] for j in range(N))
    return J + 0.5 * x @ Q[T, i] @ x + l[T, i] @ x


@jax.jit
def equilibrium_controls(x0, game, P, alpha):
    A, B, *_ = game
    T, N = B.shape[0], B.shape[1]
    x, out = x0, []
    for t in range(T):
        us = jnp.stack([-P[t, j] @ x - alpha[t, j] for j in range(N)])
        out.append(us)
        x = A[t] @ x + jnp.einsum("jab,jb->a", B[t], us)
    return jnp.stack(out)  # [T, N, m]


@pytest.mark.parametrize("N,n,m,T,seed", [(2, 4, 2, 6, 0), (3, 5, 2, 5, 1), (3, 6, 1, 8, 2)])
def test_strategies_solve_the_coupled_first_order_conditions(N, n, m, T, seed):
    game = random_game(seed, N, n, m, T)
    A, B, Q, l, R, r, _ = game
    P, alpha, Z, zeta = solve_lq_game(A, B, Q, l, R, r, return_value=True)
    assert P.shape == (T, N, m, n) and alpha.shape == (T, N, m)
    for t in range(T):
        # Dense block system, player by player: (R^ii + B^i'Z^i B^i) P^i + sum_{j!=i} B^i'Z^i B^j P^j = B^i'Z^i A
        Zn, zn = Z[t + 1], zeta[t + 1]
        S = np.zeros((N * m, N * m))
        Y = np.zeros((N * m, n + 1))
        for i in range(N):
            for j in range(N):
                S[i * m:(i + 1) * m, j * m:(j + 1) * m] = B[t, i].T @ Zn[i] @ B[t, j] + (R[t, i, i] if i == j else 0)
            Y[i * m:(i + 1) * m, :n] = B[t, i].T @ Zn[i] @ A[t]
            Y[i * m:(i + 1) * m, n] = B[t, i].T @ zn[i] + r[t, i, i]
        sol = np.linalg.solve(S, Y)
        np.testing.assert_allclose(P[t], sol[:, :n].reshape(N, m, n), rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(alpha[t], sol[:, n].reshape(N, m), rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("N,n,m,T,seed", [(2, 4, 2, 6, 3), (3, 5, 2, 5, 4)])
def test_no_player_gains_by_a_unilateral_deviation(N, n, m, T, seed):
    game = random_game(seed, N, n, m, T)
    A, B, Q, l, R, r, x0 = game
    P, alpha = solve_lq_game(A, B, Q, l, R, r)
    U_eq = equilibrium_controls(x0, game, P, alpha)
    for i in range(N):
        H, g = best_response_qp(i, x0, game, P, alpha)
        assert np.linalg.eigvalsh(H).min() > 0, "best-response QP must be strictly convex"
        U_best = jnp.linalg.solve(H, -g).reshape(T, m)
        np.testing.assert_allclose(U_eq[:, i], U_best, rtol=1e-7, atol=1e-9)
        devs = 0.1 * np.random.default_rng(10 + i).normal(size=(20, T * m))
        U = np.concatenate([np.zeros((1, T * m)), devs]) + np.asarray(U_eq[:, i]).reshape(1, -1)
        J = deviation_costs(i, x0, game, P, alpha, jnp.asarray(U))  # J[0]: the equilibrium's
        assert (J[1:] >= J[0] - 1e-9).all()


@pytest.mark.parametrize("N,n,m,T,seed", [(2, 8, 2, 6, 5), (3, 5, 1, 5, 6)])
def test_cross_terms_h_keep_the_best_response_property(N, n, m, T, seed):
    """The H extension of the recursion (module docstring) against the dense best response of a
    plain simulation whose stage costs carry du^j'H^{ij}dx."""
    game = random_game(seed, N, n, m, T)
    A, B, Q, l, R, r, x0 = game
    Q = Q + jnp.eye(n)  # keeps every stage cost convex with the cross terms below
    game = (A, B, Q, l, R, r, x0)
    H = jnp.asarray(0.2 * np.random.default_rng(100 + seed).normal(size=(T, N, N, m, n)))
    P, alpha = solve_lq_game(A, B, Q, l, R, r, H)
    P0, _ = solve_lq_game(A, B, Q, l, R, r)
    assert np.abs(P - P0).max() > 1e-3  # H matters here
    U_eq = equilibrium_controls(x0, game, P, alpha)
    for i in range(N):
        Hs, g = best_response_qp(i, x0, game, P, alpha, H)
        assert np.linalg.eigvalsh(Hs).min() > 0
        np.testing.assert_allclose(U_eq[:, i], jnp.linalg.solve(Hs, -g).reshape(T, m), rtol=1e-7, atol=1e-9)


def test_regularisation_moves_the_solution_only_slightly_and_a_wrong_gain_fails_the_check():
    game = random_game(7, 2, 4, 2, 5)
    A, B, Q, l, R, r, x0 = game
    P, alpha = solve_lq_game(A, B, Q, l, R, r)
    P2, alpha2 = solve_lq_game(A, B, Q, l, R, r, reg=1e-6)
    np.testing.assert_allclose(P, P2, atol=1e-4)
    # The checker can fail: perturbing one gain breaks the best-response property.
    bad = P.at[2, 0, 0, 0].add(0.2)
    H, g = best_response_qp(0, x0, game, bad, alpha)
    U_best = jnp.linalg.solve(H, -g).reshape(5, 2)
    U_eq = equilibrium_controls(x0, game, bad, alpha)
    assert np.abs(U_eq[:, 0] - U_best).max() > 1e-4

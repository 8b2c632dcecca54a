"""Iterative LQ (ILQ) feedback-Nash game solver in one jit: no host round trip per iteration.

Notation (as trajax): x is the joint game state [n], u the joint control [N, m] (player i owns
u[i]), t a time index; a horizon of T steps gives X [T+1, n] and U [T, N, m].
The problem is given by pure functions, all static arguments of the solve:
  dynamics(x, u, t, args) -> x' [n]
  cost = ResidualCost(residuals, weights, kinds):
      residuals(x, u, t, args) -> r [K]     (scalar residual terms shared by all players)
      weights(x, t, args)      -> w [N, K]  (player i's weight on term k; may read opinion
                                             states stored in x, so weights change along a plan)
      kinds: K penalty codes, player i's stage cost c^i = sum_k w[i, k] * rho_k(r_k).
The terminal stage T is the stage cost at u = 0.

Quadratisation is Gauss-Newton: the gradient is exact, the Hessian in (x, u) keeps
  sum_k max(w_ik rho_k''(r_k), 0) grad(r_k) grad(r_k)'
including its state-control cross blocks, so every player's quadratic model is positive
semi-definite even where a term's exact Hessian is
indefinite (collision penalties, negative opinion weights), which is what keeps the coupled
Riccati recursion finite. Each iteration: linearise the dynamics and quadratise the costs along
the current trajectory (vmap over the horizon), solve the LQ game (`lq_game`), and search the
step eps in ls_base^(-k^2), k < ls_steps, accepting the first whose rollout is finite and does
not raise the players' summed cost by more than `tol` (relative); stop when a full step
(eps = 1) changes that cost by less than `tol` (a short step that changes little means the
LQ model is poor there, not that the game is solved). (A Nash step may raise the summed cost; the allowance lets such a step end the
iteration as converged instead of stalling the line search.)
"""
from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from .lq_game import solve_lq_game

# Penalty codes for ResidualCost.kinds.
SQUARE, LINEAR, EXP, HINGE_SQ = 0, 1, 2, 3
# Convergence needs one of the first CONV_STEPS line-search trials (eps >= ls_base^-(k-1)^2)
# to have been accepted, and a cost change < tol. 1: only the full step. Measured on the
# planner benchmark (docs/BENCHMARKS.md): 3 and 5 still need a median of 12 and 8 iterations.
CONV_STEPS = 1
R_REG = 1e-3  # added to every R^{ii} of each LQ step (solve_game's r_reg)
S_REG = 1e-6  # spectral shift of each LQ step's coupled matrix (solve_game's reg)
_EXP_CAP = 10.0  # exp barriers grow linearly beyond exp(_EXP_CAP): bounded conditioning, same direction


def penalty(kinds: jax.Array, r: jax.Array):
    """rho, rho', rho'' of each residual. kinds [K] int, r [K] -> three arrays [K]."""
    e = jnp.exp(jnp.minimum(r, _EXP_CAP))
    over = jnp.maximum(r - _EXP_CAP, 0.0)
    h = jnp.maximum(r, 0.0)
    rho = jnp.select([kinds == SQUARE, kinds == LINEAR, kinds == EXP], [r * r, r, e * (1 + over)], h * h)
    d1 = jnp.select([kinds == SQUARE, kinds == LINEAR, kinds == EXP], [2 * r, jnp.ones_like(r), e], 2 * h)
    d2 = jnp.select(
        [kinds == SQUARE, kinds == LINEAR, kinds == EXP],
        [2 * jnp.ones_like(r), jnp.zeros_like(r), e * (r <= _EXP_CAP)],
        2.0 * (r > 0),
    )
    return rho, d1, d2


class ResidualCost(NamedTuple):
    """Per-player stage costs c^i = sum_k w[i, k] rho_k(r_k); see the module docstring."""

    residuals: Callable  # (x, u, t, args) -> [K]
    weights: Callable  # (x, t, args) -> [N, K]
    kinds: tuple  # K ints (SQUARE, LINEAR, EXP, HINGE_SQ)
    n_res: int | None = None  # residuals read only x[:n_res] (None: all of x); saves Jacobian work

    def stage(self, x, u, t, args):
        """Every player's stage cost. -> [N]."""
        rho, _, _ = penalty(jnp.asarray(self.kinds), self.residuals(x, u, t, args))
        return self.weights(x, t, args) @ rho


class GameSolution(NamedTuple):
    X: jax.Array  # [T+1, n] states of the equilibrium trajectory
    U: jax.Array  # [T, N, m] controls
    P: jax.Array  # [T, N, m, n] feedback gains: u^i_t = U^i_t - P^i_t (x_t - X_t)
    alpha: jax.Array  # [T, N, m] feed-forward terms of the last LQ step
    costs: jax.Array  # [N] each player's total cost along (X, U)
    iterations: jax.Array  # [] int, ILQ iterations taken
    converged: jax.Array  # [] bool, relative change of the summed cost below tol


def rollout(dynamics, x0, U, args, project_u=None):
    """Open-loop rollout. x0 [n], U [T, N, m] -> X [T+1, n] (U projected if project_u given)."""

    def body(x, tu):
        t, u = tu
        u = u if project_u is None else project_u(x, u)
        return dynamics(x, u, t, args), x

    T = U.shape[0]
    xT, X = jax.lax.scan(body, x0, (jnp.arange(T), U))
    return jnp.concatenate([X, xT[None]], 0)


def trajectory_costs(cost: ResidualCost, X, U, args):
    """Each player's total cost. X [T+1, n], U [T, N, m] -> [N]."""
    T = U.shape[0]
    Upad = jnp.concatenate([U, jnp.zeros_like(U[:1])], 0)  # terminal stage at u = 0: one traced instance
    return jax.vmap(cost.stage, in_axes=(0, 0, 0, None))(X, Upad, jnp.arange(T + 1), args).sum(0)


def quadratize(cost: ResidualCost, x, u, t, args):
    """Gauss-Newton quadratisation of every player's stage cost at (x, u).

    Returns Q [N, n, n], l [N, n], R [N, N, m, m], r [N, N, m], H [N, N, m, n] (player i's
    curvature and gradient in player j's control, and its control-state cross curvature)."""
    kinds = jnp.asarray(cost.kinds)
    n = x.shape[0]
    k = n if cost.n_res is None else cost.n_res
    res_of = lambda xa, u: cost.residuals(jnp.concatenate([xa, x[k:]]), u, t, args)
    res = res_of(x[:k], u)
    Jx, Ju = jax.jacfwd(res_of, argnums=(0, 1))(x[:k], u)  # [K, k], [K, N, m]
    w = cost.weights(x, t, args)  # [N, K]
    dw = jax.jacfwd(cost.weights)(x, t, args)  # [N, K, n]
    rho, d1, d2 = penalty(kinds, res)
    g = w * d1  # [N, K]
    h = jnp.maximum(w * d2, 0.0)
    pad = lambda a: jnp.pad(a, [(0, 0)] * (a.ndim - 1) + [(0, n - k)])
    l = pad(g @ Jx) + jnp.einsum("ikn,k->in", dw, rho)
    r = jnp.einsum("ik,kjm->ijm", g, Ju)
    Q = jnp.einsum("ik,ka,kb->iab", h, Jx, Jx)
    Q = jnp.pad(Q, [(0, 0), (0, n - k), (0, n - k)])
    R = jnp.einsum("ik,kja,kjb->ijab", h, Ju, Ju)
    H = pad(jnp.einsum("ik,kja,kb->ijab", h, Ju, Jx))
    return Q, l, R, r, H


def linearize(dynamics, x, u, t, args):
    """A [n, n], B [N, n, m] of the dynamics at (x, u)."""
    A, B = jax.jacfwd(dynamics, argnums=(0, 1))(x, u, t, args)
    return A, jnp.moveaxis(B, 1, 0)


class LQApprox(NamedTuple):
    """The LQ game of a trajectory (X [T+1, n], U [T, N, m]): `lq_game.solve_lq_game`'s inputs."""

    A: jax.Array  # [T, n, n]
    B: jax.Array  # [T, N, n, m]
    Q: jax.Array  # [T+1, N, n, n]
    l: jax.Array  # [T+1, N, n]
    R: jax.Array  # [T, N, N, m, m] (not yet regularised)
    r: jax.Array  # [T, N, N, m]
    H: jax.Array  # [T, N, N, m, n]


def lq_approximation(dynamics, cost: ResidualCost, X, U, args) -> LQApprox:
    """The horizon-level LQ approximation along X [T+1, n], U [T, N, m]: `linearize` at every
    step, `quadratize` at every stage 0..T in one vmap (the terminal stage at u = 0)."""
    T = U.shape[0]
    ts = jnp.arange(T)
    A, B = jax.vmap(linearize, in_axes=(None, 0, 0, 0, None))(dynamics, X[:-1], U, ts, args)
    Upad = jnp.concatenate([U, jnp.zeros_like(U[:1])], 0)  # terminal stage at u = 0
    Q, l, R, r, H = jax.vmap(quadratize, in_axes=(None, 0, 0, 0, None))(cost, X, Upad, jnp.arange(T + 1), args)
    return LQApprox(A, B, Q, l, R[:-1], r[:-1], H[:-1])


def solve_lq_approximation(lq: LQApprox, r_reg: float = R_REG, reg: float = S_REG):
    """The regularised LQ game of `lq` (r_reg on every R^{ii}, reg the coupled matrix's shift)
    -> (P [T, N, m, n], alpha [T, N, m]), differentiable in every input."""
    N, m = lq.R.shape[1], lq.R.shape[-1]
    eye_R = r_reg * jnp.eye(N)[:, :, None, None] * jnp.eye(m)
    return solve_lq_game(lq.A, lq.B, lq.Q, lq.l, lq.R + eye_R, lq.r, lq.H, reg=reg)


def feedback_rollout(dynamics, x0, X, U, P, alpha, args, eps=None, project_u=None):
    """The affine feedback policy u_t = U_t - P_t (x_t - X_t) - eps alpha_t (eps None: 1)
    rolled out from x0 [n]. X [T+1, n] (X[T] unused), U [T, N, m], P [T, N, m, n], alpha
    [T, N, m] -> (X' [T+1, n], U' [T, N, m])."""
    ts = jnp.arange(U.shape[0])

    def body(x, inp):
        t, xh, uh, Pt, at = inp
        u = uh - jnp.einsum("imn,n->im", Pt, x - xh) - (at if eps is None else eps * at)
        u = u if project_u is None else project_u(x, u)
        return dynamics(x, u, t, args), (x, u)

    xT, (Xn, Un) = jax.lax.scan(body, x0, (ts, X[:-1], U, P, alpha))
    return jnp.concatenate([Xn, xT[None]], 0), Un


def solve_game(
    dynamics: Callable,
    cost: ResidualCost,
    x0: jax.Array,
    U0: jax.Array,
    args=(),
    *,
    project_u: Callable | None = None,
    max_iter: int = 15,
    tol: float = 5e-3,
    ls_steps: int = 15,
    ls_base: float = 1.1,
    reg: float = S_REG,
    r_reg: float = R_REG,
    stall_stop: int = 0,
) -> GameSolution:
    """Feedback-Nash ILQ game from x0 [n], starting from controls U0 [T, N, m].

    `dynamics`, `cost`, `project_u` (x, u) -> u (e.g. actuator limits) and the keyword options are
    static: wrap calls in jax.jit with them bound (functools.partial), as `RacingGame.solve` does.
    `args` is any pytree of traced data (track, opinions, weights). `r_reg` is added to every
    R^{ii} and `reg` to the coupled matrix of each LQ step. `stall_stop` k > 0 ends the iteration,
    not converged, after k consecutive steps that the line search cut short and that raised the
    summed cost (accepted only through the tolerance's allowance: the LQ model overshoots there
    and further steps drift); 0 (the default) never does, bit for bit the solver without it.
    Returns a GameSolution.
    """
    T, N, m = U0.shape
    steps = jnp.asarray(ls_base, x0.dtype) ** (-(jnp.arange(ls_steps, dtype=x0.dtype) ** 2))

    def total(X, U):
        c = trajectory_costs(cost, X, U, args)
        return c, jnp.sum(c)

    def forward(X, U, P, alpha, eps):
        return feedback_rollout(dynamics, x0, X, U, P, alpha, args, eps, project_u)

    def lq_step(X, U):
        return solve_lq_approximation(lq_approximation(dynamics, cost, X, U, args), r_reg, reg)

    def line_search(X, U, J, P, alpha):
        def cond(s):
            k, ok = s[0], s[1]
            return (k < ls_steps) & ~ok

        def body(s):
            k = s[0]
            Xn, Un = forward(X, U, P, alpha, steps[k])
            c, Jn = total(Xn, Un)
            # A Nash step need not lower the summed cost: allow a rise within the convergence
            # tolerance, which then ends the iteration as converged.
            ok = jnp.isfinite(Jn) & jnp.all(jnp.isfinite(Xn)) & (Jn <= J + tol * jnp.maximum(jnp.abs(J), 1.0))
            return k + 1, ok, Xn, Un, c, Jn

        c0 = jnp.zeros((N,), x0.dtype)
        k, ok, Xn, Un, c, Jn = jax.lax.while_loop(cond, body, (0, False, X, U, c0, J))
        return ok, Xn, Un, c, Jn, k <= CONV_STEPS

    X = rollout(dynamics, x0, U0, args, project_u)
    U0 = U0 if project_u is None else jax.vmap(project_u)(X[:-1], U0)
    X = rollout(dynamics, x0, U0, args, project_u)
    c, J = total(X, U0)
    P0 = jnp.zeros((T, N, m, x0.shape[0]), x0.dtype)
    a0 = jnp.zeros((T, N, m), x0.dtype)

    def it_cond(s):
        return (s["it"] < max_iter) & ~s["done"]

    def it_body(s):
        P, alpha = lq_step(s["X"], s["U"])
        ok, Xn, Un, cn, Jn, full = line_search(s["X"], s["U"], s["J"], P, alpha)
        # Converged: the full LQ step was taken and changed the cost by less than tol. A short
        # step that changes little is not convergence (the LQ model is poor there): iterate on.
        conv = ok & full & (jnp.abs(Jn - s["J"]) <= tol * jnp.maximum(jnp.abs(s["J"]), 1.0))
        keep = lambda new, old: jnp.where(ok, new, old)
        out = dict(
            X=keep(Xn, s["X"]), U=keep(Un, s["U"]), c=keep(cn, s["c"]), J=keep(Jn, s["J"]),
            P=P, alpha=alpha, it=s["it"] + 1, done=conv | ~ok, conv=conv,
        )
        if stall_stop > 0:
            rises = jnp.where(ok & ~full & (Jn > s["J"]), s["rises"] + 1, 0)
            out.update(rises=rises, done=out["done"] | (rises >= stall_stop))
        return out

    s0 = dict(X=X, U=U0, c=c, J=J, P=P0, alpha=a0, it=jnp.array(0), done=jnp.array(False), conv=jnp.array(False))
    if stall_stop > 0:
        s0["rises"] = jnp.array(0)
    s = jax.lax.while_loop(it_cond, it_body, s0)
    return GameSolution(s["X"], s["U"], s["P"], s["alpha"], s["c"], s["it"], s["conv"])


def shift_controls(U: jax.Array, steps: float = 1) -> jax.Array:
    """Warm start for the next receding-horizon solve: U [T, N, m] advanced by `steps` plan
    steps, the last control repeated at the end. An integer `steps` shifts exactly; a fraction
    (a plan step longer than the control period, e.g. 0.5 for 0.2 s steps replanned at 10 Hz)
    interpolates linearly between neighbouring steps."""
    if float(steps) == int(steps):
        steps = int(steps)
        return jnp.concatenate([U[steps:], jnp.repeat(U[-1:], steps, axis=0)], 0)
    T = U.shape[0]
    tq = jnp.minimum(jnp.arange(T) + float(steps), T - 1)
    i0 = jnp.floor(tq).astype(jnp.int32)
    i1 = jnp.minimum(i0 + 1, T - 1)
    w = (tq - i0).astype(U.dtype).reshape((T,) + (1,) * (U.ndim - 1))
    return (1 - w) * U[i0] + w * U[i1]

"""Feedback Nash equilibrium of a finite-horizon, time-varying LQ game (coupled Riccati).

Notation: N players, state dx [n], player i's control du^i [m] (every player has m controls),
horizon T steps t = 0..T-1 and a terminal stage T.
  dynamics   dx_{t+1} = A_t dx_t + sum_j B^j_t du^j_t
  cost of i  sum_t [ 1/2 dx'Q^i_t dx + l^i_t'dx + sum_j (1/2 du^j'R^{ij}_t du^j + r^{ij}_t'du^j
                                                     + du^j'H^{ij}_t dx) ]
             + 1/2 dx_T'Q^i_T dx_T + l^i_T'dx_T
  strategies du^i_t = -P^i_t dx_t - alpha^i_t.

The recursion is the coupled Riccati recursion of ILQGames (Fridovich-Keil et al. 2020, *Efficient
iterative linear-quadratic approximations for nonlinear multi-player general-sum differential
games*), with every r and P'r term kept,
extended by the state-control cross terms H (optional; a Gauss-Newton quadratisation of a
residual that mixes state and control, such as lateral acceleration v^2 tan(delta)/L, needs
them, or the LQ step overshoots that residual by a factor two):
  Y_P^i += H^{ii},  Z^i += -sum_j (P^j'H^{ij} + H^{ij}'P^j),  zeta^i += -sum_j H^{ij}'alpha^j.
Shapes:
  A [T, n, n], B [T, N, n, m], Q [T+1, N, n, n], l [T+1, N, n], R [T, N, N, m, m], r [T, N, N, m],
  H [T, N, N, m, n] (or None) -> P [T, N, m, n], alpha [T, N, m]; with `return_value=True` also the value functions
  Z [T+1, N, n, n], zeta [T+1, N, n] (V^i_t(dx) = 1/2 dx'Z^i_t dx + zeta^i_t'dx + const).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp


def backward_step(Z, zeta, A, B, Q, l, R, r, H=None, reg=0.0):
    """One step of the coupled Riccati recursion, from the value at t+1 to the value at t.

    Z [N, n, n], zeta [N, n] at t+1; A [n, n], B [N, n, m], Q [N, n, n], l [N, n],
    R [N, N, m, m], r [N, N, m], H [N, N, m, n] or None at t. Returns (P [N, m, n], alpha [N, m], Z [N, n, n], zeta [N, n]).
    `reg` >= 0 is added to the diagonal of the coupled matrix S (a spectral shift).
    """
    N, n, m = B.shape
    ZB = jnp.einsum("iab,jbc->ijac", Z, B)  # Z^i B^j            [N, N, n, m]
    BZB = jnp.einsum("iad,ijac->ijdc", B, ZB)  # B^i' Z^i B^j     [N, N, m, m]
    Rii = R[jnp.arange(N), jnp.arange(N)]  # [N, m, m]
    S = BZB + jnp.eye(N)[:, :, None, None] * Rii[:, None]  # S_ij = delta_ij R^ii + B^i'Z^iB^j
    S = S.transpose(0, 2, 1, 3).reshape(N * m, N * m) + reg * jnp.eye(N * m, dtype=B.dtype)
    YP = jnp.einsum("iad,iab,bc->idc", B, Z, A)  # B^i' Z^i A        [N, m, n]
    if H is not None:
        YP = YP + H[jnp.arange(N), jnp.arange(N)]
    Ya = jnp.einsum("iad,ia->id", B, zeta) + r[jnp.arange(N), jnp.arange(N)]  # [N, m]
    Y = jnp.concatenate([YP, Ya[..., None]], axis=-1).reshape(N * m, n + 1)
    sol = jnp.linalg.solve(S, Y).reshape(N, m, n + 1)
    P, alpha = sol[..., :n], sol[..., n]

    F = A - jnp.einsum("jab,jbc->ac", B, P)  # [n, n]
    beta = -jnp.einsum("jab,jb->a", B, alpha)  # [n]
    PRP = jnp.einsum("jda,ijde,jec->iac", P, R, P)  # sum_j P^j'R^{ij}P^j  [N, n, n]
    Z_new = jnp.einsum("ba,ibd,dc->iac", F, Z, F) + Q + PRP
    PRa = jnp.einsum("jda,ijde,je->ia", P, R, alpha)  # sum_j P^j'R^{ij} alpha^j
    Pr = jnp.einsum("jda,ijd->ia", P, r)  # sum_j P^j' r^{ij}
    zeta_new = jnp.einsum("ba,ib->ia", F, zeta + jnp.einsum("iab,b->ia", Z, beta)) + l + PRa - Pr
    if H is not None:
        PH = jnp.einsum("jda,ijdc->iac", P, H)  # sum_j P^j'H^{ij}  [N, n, n]
        Z_new = Z_new - PH - jnp.swapaxes(PH, -1, -2)
        zeta_new = zeta_new - jnp.einsum("ijdc,jd->ic", H, alpha)
    return P, alpha, Z_new, zeta_new


def solve_lq_game(A, B, Q, l, R, r, H=None, *, reg: float = 0.0, return_value: bool = False):
    """Feedback Nash strategies of the LQ game in the module docstring.

    Args:
      A [T, n, n], B [T, N, n, m], Q [T+1, N, n, n], l [T+1, N, n], R [T, N, N, m, m], r [T, N, N, m].
      H: [T, N, N, m, n] state-control cross terms, or None.
      reg: spectral shift added to each step's coupled matrix S (0 for the exact equilibrium).
      return_value: also return the value functions.
    Returns:
      P [T, N, m, n], alpha [T, N, m] (and Z [T+1, N, n, n], zeta [T+1, N, n]).
    """

    def body(carry, inputs):
        Z, zeta = carry
        P, alpha, Z, zeta = backward_step(Z, zeta, *inputs, reg=reg)
        return (Z, zeta), (P, alpha, Z, zeta)

    xs = (A, B, Q[:-1], l[:-1], R, r) + (() if H is None else (H,))
    (_, _), (P, alpha, Z, zeta) = jax.lax.scan(body, (Q[-1], l[-1]), xs, reverse=True)
    if return_value:
        Z = jnp.concatenate([Z, Q[-1:]], axis=0)
        zeta = jnp.concatenate([zeta, l[-1:]], axis=0)
        return P, alpha, Z, zeta
    return P, alpha

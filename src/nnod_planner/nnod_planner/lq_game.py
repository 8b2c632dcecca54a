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

    The players' controls are stacked (Bc = [B^1 .. B^N] [n, N m], Pc [N m, n], R^{i.} as the
    block diagonal [N m, N m]), so each step is a handful of small batched matmuls: on the CPU
    this takes half the time of the per-pair einsums it replaced (same results to rounding).
    """
    N, n, m = B.shape
    Nm = N * m
    eye_N = jnp.eye(N, dtype=B.dtype)
    Bc = jnp.moveaxis(B, 0, 1).reshape(n, Nm)
    # B^i' Z^i [B^1 .. B^N A]: the rows of S (before R) and Y_P of player i in one product.
    G = jnp.einsum("iad,iak->idk", B, Z @ jnp.concatenate([Bc, A], axis=1))  # [N, m, Nm + n]
    Rii = R[jnp.arange(N), jnp.arange(N)]  # [N, m, m]
    S = (G[..., :Nm] + (eye_N[:, None, :, None] * Rii[:, :, None, :]).reshape(N, m, Nm)).reshape(Nm, Nm)
    S = S + reg * jnp.eye(Nm, dtype=B.dtype)  # S_ij = delta_ij R^ii + B^i'Z^iB^j
    YP = G[..., Nm:] if H is None else G[..., Nm:] + H[jnp.arange(N), jnp.arange(N)]  # [N, m, n]
    Ya = jnp.einsum("iad,ia->id", B, zeta) + r[jnp.arange(N), jnp.arange(N)]  # [N, m]
    Y = jnp.concatenate([YP, Ya[..., None]], axis=-1).reshape(Nm, n + 1)
    sol = jnp.linalg.solve(S, Y)
    Pc, ac = sol[:, :n], sol[:, n]  # [Nm, n], [Nm]

    F = A - Bc @ Pc  # closed-loop dynamics [n, n]
    beta = -Bc @ ac  # [n]
    Rbd = (R[:, :, :, None, :] * eye_N[None, :, None, :, None]).reshape(N, Nm, Nm)  # blockdiag_j R^{ij}
    RP, Ra = Rbd @ Pc, Rbd @ ac  # [N, Nm, n], [N, Nm]
    PcT = Pc.T[None]
    Z_new = F.T[None] @ (Z @ F) + Q + PcT @ RP  # F'Z^iF + Q^i + sum_j P^j'R^{ij}P^j
    zeta_new = ((F.T[None] @ (zeta + Z @ beta)[..., None]) + PcT @ (Ra - r.reshape(N, Nm))[..., None])[..., 0] + l
    if H is not None:
        Hc = H.reshape(N, Nm, n)  # [H^{i1} .. H^{iN}] stacked
        PH = PcT @ Hc  # sum_j P^j'H^{ij}
        Z_new = Z_new - PH - jnp.swapaxes(PH, -1, -2)
        zeta_new = zeta_new - jnp.einsum("ikc,k->ic", Hc, ac)
    return Pc.reshape(N, m, n), ac.reshape(N, m), Z_new, zeta_new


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

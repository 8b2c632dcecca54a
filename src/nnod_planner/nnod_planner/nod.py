"""Nonlinear opinion dynamics (NOD): parameters, saturation, field, step and rollout.

The indecision-breaking guard of the paper's Theorem 1 is in `nod_guard`.

N agents with up to K options each; options are padded to K and ``opt_mask [N, K]`` (bool)
marks the real ones. Masked entries of z are held at exactly 0 and never influence an active
entry: they are zeroed on input, the saturation sum over p runs over agent i's own options
only (p in Theta^i \\ {l}), and masked rows of zdot are 0.

Continuous field (paper eq. opn_dyn_orig), for active (i, l)::

  zdot^i_l = -d^i_l z^i_l + b^i_l + lam * S^i_l(z)
  S^i_l    = S1(alpha^i_l z^i_l + sum_{j!=i} gamma^{ij}_l z^j_l)
           + sum_{p in Theta^i, p!=l} S2(beta^i_{lp} z^i_p + sum_{j!=i} delta^{ij}_{lp} z^j_p)

with S1(0) = S2(0) = 0 and S1'(0) = S2'(0) = 1 (tanh by default).

Functions that act on the active entries only (``flatten``, ``unflatten`` and
`nod_guard`) need ``opt_mask`` concrete (a numpy array
or a Python nested list, closed over rather than traced under ``jit``); they jit themselves with the mask
static, compiling once per mask. The field, step and rollout functions are jitted with the
mask traced (static: ``method``, ``steps``, ``s1``, ``s2``). All functions are pure, work in
float32 and float64, and inline into an enclosing jit.
"""
from __future__ import annotations

import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

Array = jax.Array
Saturation = Callable[[Array], Array]


class NODParams(NamedTuple):
    """NOD parameters for N agents, K (padded) options; a pytree.

    Attributes:
      d: [N, K] damping, > 0.
      b: [N, K] bias.
      alpha: [N, K] self-reinforcement, >= 0.
      gamma: [N, N, K] gamma[i, j, l], same-option inter-agent coupling (diagonal j = i
        ignored).
      beta: [N, K, K] beta[i, l, p], same-agent inter-option coupling, >= 0 (diagonal p = l
        ignored).
      delta: [N, N, K, K] delta[i, j, l, p], inter-agent inter-option coupling (j = i and
        p = l ignored).
      lam: [] attention, > 0, shared by all agents.

    Every leaf may carry the same extra leading axes (e.g. time [T] for ``nod_rollout``).
    """

    d: Array
    b: Array
    alpha: Array
    gamma: Array
    beta: Array
    delta: Array
    lam: Array


def default_params(
    N: int,
    K: int,
    *,
    d=1.0,
    b=0.0,
    alpha=1.0,
    gamma=0.0,
    beta=0.0,
    delta=0.0,
    lam=1.0,
    dtype=None,
) -> NODParams:
    """A valid NODParams; each argument is broadcast to its leaf's shape.

    Defaults: d = 1, b = 0, alpha = 1, gamma = beta = delta = 0, lam = 1 (uncoupled agents,
    critical attention lam* = 1). ``dtype`` defaults to JAX's default float type.
    """
    dtype = jnp.result_type(float) if dtype is None else dtype

    def full(x, shape):
        return jnp.broadcast_to(jnp.asarray(x, dtype), shape)

    return NODParams(
        d=full(d, (N, K)),
        b=full(b, (N, K)),
        alpha=full(alpha, (N, K)),
        gamma=full(gamma, (N, N, K)),
        beta=full(beta, (N, K, K)),
        delta=full(delta, (N, N, K, K)),
        lam=full(lam, ()),
    )


@jax.jit
def constrain(raw: NODParams, eps: float = 1e-3) -> NODParams:
    """Maps unconstrained (network) outputs to valid parameters, elementwise.

    d = softplus(raw.d) + eps, lam = softplus(raw.lam) + eps, alpha = softplus(raw.alpha),
    beta = softplus(raw.beta); b, gamma, delta pass through. Finite (and NaN-free gradients)
    for any finite raw input; works with any leading batch/time axes.
    """
    sp = jax.nn.softplus
    return NODParams(
        d=sp(raw.d) + eps,
        b=raw.b,
        alpha=sp(raw.alpha),
        gamma=raw.gamma,
        beta=sp(raw.beta),
        delta=raw.delta,
        lam=sp(raw.lam) + eps,
    )


@functools.partial(jax.jit, static_argnames=("s1", "s2"))
def saturation(
    z: Array,
    p: NODParams,
    opt_mask,
    s1: Saturation = jnp.tanh,
    s2: Saturation = jnp.tanh,
) -> Array:
    """Saturation terms S [N, K] of the NOD field (without lam); masked entries are 0.

    Args:
      z: [N, K] opinions (masked entries are ignored).
      p: NODParams (no leading axes).
      opt_mask: [N, K] bool.
      s1, s2: saturations with S(0) = 0, S'(0) = 1.
    """
    mask = jnp.asarray(opt_mask, bool)
    N, K = mask.shape
    zero = jnp.zeros((), z.dtype)
    z = jnp.where(mask, z, zero)
    other_agent = ~jnp.eye(N, dtype=bool)  # [N, N], j != i
    other_opt = ~jnp.eye(K, dtype=bool)  # [K, K], p != l
    gamma = jnp.where(other_agent[:, :, None], p.gamma, 0.0)
    delta = jnp.where(other_agent[:, :, None, None], p.delta, 0.0)
    # Same option l: [N, K].
    arg1 = p.alpha * z + jnp.einsum("ijl,jl->il", gamma, z)
    # Option p as seen from option l: [N, K(l), K(p)].
    arg2 = p.beta * z[:, None, :] + jnp.einsum("ijlp,jp->ilp", delta, z)
    keep2 = other_opt[None, :, :] & mask[:, None, :]  # p != l and p in Theta^i
    s = s1(arg1) + jnp.sum(jnp.where(keep2, s2(arg2), 0.0), axis=-1)
    return jnp.where(mask, s, 0.0)


@functools.partial(jax.jit, static_argnames=("s1", "s2"))
def nod_field(
    z: Array,
    p: NODParams,
    opt_mask,
    s1: Saturation = jnp.tanh,
    s2: Saturation = jnp.tanh,
) -> Array:
    """Continuous NOD field zdot [N, K] = -d z + b + lam S(z); masked entries are 0.

    Args:
      z: [N, K] opinions.
      p: NODParams (no leading axes).
      opt_mask: [N, K] bool.
      s1, s2: saturations with S(0) = 0, S'(0) = 1.
    """
    mask = jnp.asarray(opt_mask, bool)
    z = jnp.where(mask, z, jnp.zeros((), z.dtype))
    zdot = -p.d * z + p.b + p.lam * saturation(z, p, mask, s1, s2)
    return jnp.where(mask, zdot, 0.0)


@functools.partial(jax.jit, static_argnames=("method", "s1", "s2"))
def nod_step(
    z: Array,
    p: NODParams,
    opt_mask,
    dt,
    method: str = "euler",
    s1: Saturation = jnp.tanh,
    s2: Saturation = jnp.tanh,
) -> Array:
    """One discrete NOD step z_{t+1} = g(z_t) [N, K], keeping z's dtype.

    Args:
      z: [N, K] opinions.
      p: NODParams (no leading axes), held constant over the step.
      opt_mask: [N, K] bool; masked entries of the result are exactly 0.
      dt: step size (scalar).
      method: "euler" (forward Euler) or "rk4" (classical Runge-Kutta); static.
      s1, s2: saturations.
    """
    mask = jnp.asarray(opt_mask, bool)
    dt = jnp.asarray(dt, z.dtype)

    def f(x):
        return nod_field(x, p, mask, s1, s2).astype(z.dtype)

    if method == "euler":
        z_next = z + dt * f(z)
    elif method == "rk4":
        k1 = f(z)
        k2 = f(z + 0.5 * dt * k1)
        k3 = f(z + 0.5 * dt * k2)
        k4 = f(z + dt * k3)
        z_next = z + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    else:
        raise ValueError(f"unknown method {method!r}; use 'euler' or 'rk4'")
    return jnp.where(mask, z_next, jnp.zeros((), z.dtype))


@functools.partial(jax.jit, static_argnames=("steps", "method", "s1", "s2"))
def nod_rollout(
    z0: Array,
    p: NODParams,
    opt_mask,
    dt,
    steps: int,
    method: str = "euler",
    s1: Saturation = jnp.tanh,
    s2: Saturation = jnp.tanh,
) -> Array:
    """Rolls the discrete NOD out with lax.scan; returns [steps + 1, N, K], z0 first.

    Args:
      z0: [N, K] initial opinions (their dtype is kept).
      p: either fixed NODParams (``p.lam.shape == ()``) or time-varying ones with a leading
        axis [steps] on every leaf (``p.lam.shape == (steps,)``), where p[t] drives the step
        z_t -> z_{t+1} (e.g. eta_t = h_eta(x_t) predicted per step).
      opt_mask: [N, K] bool.
      dt: step size (scalar).
      steps: number of steps; static.
      method: "euler" or "rk4"; static.
      s1, s2: saturations.
    """
    mask = jnp.asarray(opt_mask, bool)
    lam_ndim = jnp.ndim(p.lam)
    if lam_ndim == 0:

        def body(z, _):
            z_next = nod_step(z, p, mask, dt, method, s1, s2)
            return z_next, z_next

        xs = None
    elif lam_ndim == 1:
        if p.lam.shape[0] != steps:
            raise ValueError(f"time-varying params have {p.lam.shape[0]} steps, expected {steps}")

        def body(z, p_t):
            z_next = nod_step(z, p_t, mask, dt, method, s1, s2)
            return z_next, z_next

        xs = p
    else:
        raise ValueError(f"p.lam must have shape () or (steps,), got {p.lam.shape}")
    z0 = jnp.where(mask, z0, jnp.zeros((), z0.dtype))
    _, zs = jax.lax.scan(body, z0, xs, length=steps)
    return jnp.concatenate([z0[None], zs], axis=0)


# ----------------------------------------------------------------------------------------
# Active entries.
# ----------------------------------------------------------------------------------------


def _active_index(opt_mask) -> tuple[np.ndarray, np.ndarray]:
    """Row-major (agent, option) indices of the active entries; needs a concrete mask."""
    mask = np.asarray(opt_mask, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"opt_mask must be [N, K], got shape {mask.shape}")
    return np.nonzero(mask)


def flatten(z: Array, opt_mask) -> Array:
    """[..., N, K] -> [..., n] active entries, agent-major (n = opt_mask.sum(); mask concrete)."""
    ii, ll = _active_index(opt_mask)
    return z[..., ii, ll]


def unflatten(v: Array, opt_mask) -> Array:
    """[..., n] active entries -> [..., N, K] with zeros at masked entries (mask concrete)."""
    mask = np.asarray(opt_mask, dtype=bool)
    ii, ll = _active_index(mask)
    out = jnp.zeros(v.shape[:-1] + mask.shape, v.dtype)
    return out.at[..., ii, ll].set(v)

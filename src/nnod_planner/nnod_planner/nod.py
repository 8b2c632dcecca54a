"""Nonlinear opinion dynamics (NOD) and the indecision-breaking guard (paper, Theorem 1).

N agents with up to K options each; options are padded to K and ``opt_mask [N, K]`` (bool)
marks the real ones. Masked entries of z are held at exactly 0 and never influence an active
entry: they are zeroed on input, the saturation sum over p runs over agent i's own options
only (p in Theta^i \\ {l}), and masked rows of zdot are 0.

Continuous field (paper eq. opn_dyn_orig), for active (i, l)::

  zdot^i_l = -d^i_l z^i_l + b^i_l + lam * S^i_l(z)
  S^i_l    = S1(alpha^i_l z^i_l + sum_{j!=i} gamma^{ij}_l z^j_l)
           + sum_{p in Theta^i, p!=l} S2(beta^i_{lp} z^i_p + sum_{j!=i} delta^{ij}_{lp} z^j_p)

with S1(0) = S2(0) = 0 and S1'(0) = S2'(0) = 1 (tanh by default).

Functions that act on the active entries only (``flatten``, ``unflatten``,
``saturation_jacobian`` and everything built on it) need ``opt_mask`` concrete (a numpy array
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
# Active entries and Theorem 1.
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


class _Mask:
    """A concrete opt_mask made hashable, so that it can be a static jit argument."""

    def __init__(self, opt_mask):
        self.array = np.asarray(opt_mask, dtype=bool)
        self._key = (self.array.shape, self.array.tobytes())

    def __hash__(self):
        return hash(self._key)

    def __eq__(self, other):
        return isinstance(other, _Mask) and self._key == other._key


def _max_real_eig(a: Array) -> Array:
    """max Re sigma(a) for a square matrix (jnp.linalg.eigvals; jit-able on CPU)."""
    return jnp.max(jnp.real(jnp.linalg.eigvals(a)))


def _j0(p, mask, s1, s2):
    n = int(mask.sum())

    def s_flat(v):
        return flatten(saturation(unflatten(v, mask), p, mask, s1, s2), mask)

    return jax.jacfwd(s_flat)(jnp.zeros((n,), jnp.result_type(p.alpha)))


def _linearization(p, mask, s1, s2):
    return -jnp.diag(flatten(p.d, mask)) + p.lam * _j0(p, mask, s1, s2)


def _critical_attention(p, mask, s1, s2):
    d_inf = jnp.max(jnp.abs(flatten(p.d, mask)))
    r = _max_real_eig(_j0(p, mask, s1, s2))
    pos = r > 0
    return jnp.where(pos, d_inf / jnp.where(pos, r, 1.0), jnp.inf)


# The public functions below jit themselves with the mask static (cached per mask, shape,
# dtype and saturation): eager calls would otherwise compile op by op. Inside an outer jit
# they are simply inlined.


@functools.partial(jax.jit, static_argnums=(1, 2, 3))
def _saturation_jacobian_jit(p, m: _Mask, s1, s2):
    return _j0(p, m.array, s1, s2)


@functools.partial(jax.jit, static_argnums=(1, 2, 3))
def _linearization_jit(p, m: _Mask, s1, s2):
    return _linearization(p, m.array, s1, s2)


@functools.partial(jax.jit, static_argnums=(1, 2, 3))
def _growth_jit(p, m: _Mask, s1, s2):
    return _max_real_eig(_linearization(p, m.array, s1, s2))


@functools.partial(jax.jit, static_argnums=(1, 2, 3))
def _critical_attention_jit(p, m: _Mask, s1, s2):
    return _critical_attention(p, m.array, s1, s2)


def saturation_jacobian(
    p: NODParams,
    opt_mask,
    s1: Saturation = jnp.tanh,
    s2: Saturation = jnp.tanh,
) -> Array:
    """J0 [n, n]: Jacobian of the stacked saturation terms S (without lam) at z = 0.

    Computed by autodiff of ``saturation`` over the active entries (agent-major order, as
    ``flatten``; n = opt_mask.sum(), mask concrete). With S'(0) = 1 it equals the closed
    form: alpha^i_l on the diagonal, gamma^{ij}_l at ((i,l),(j,l)), beta^i_{lp} at
    ((i,l),(i,p)), delta^{ij}_{lp} at ((i,l),(j,p)), for p an option of agent i.
    """
    return _saturation_jacobian_jit(p, _Mask(opt_mask), s1, s2)


def linearization(
    p: NODParams,
    opt_mask,
    s1: Saturation = jnp.tanh,
    s2: Saturation = jnp.tanh,
) -> Array:
    """A = -D + lam J0 [n, n]: the field's Jacobian at z = 0 over the active entries."""
    return _linearization_jit(p, _Mask(opt_mask), s1, s2)


def neutral_growth_rate(
    p: NODParams,
    opt_mask,
    s1: Saturation = jnp.tanh,
    s2: Saturation = jnp.tanh,
) -> Array:
    """max Re sigma(-D + lam J0) []: the exponential rate at which opinions leave z = 0."""
    return _growth_jit(p, _Mask(opt_mask), s1, s2)


def critical_attention(
    p: NODParams,
    opt_mask,
    s1: Saturation = jnp.tanh,
    s2: Saturation = jnp.tanh,
) -> Array:
    """Theorem 1's lam* [] = ||col(d)||_inf / max Re+(sigma(J0)); +inf if Re+ is empty.

    Exact (the bifurcation point) when D = d I: then sigma(-D + lam J0) = -d + lam sigma(J0).
    For non-uniform d it is only a heuristic: lam > lam* neither guarantees nor is needed for
    instability (see ``break_indecision``).
    """
    return _critical_attention_jit(p, _Mask(opt_mask), s1, s2)


def is_neutral_unstable(
    p: NODParams,
    opt_mask,
    margin: float = 0.0,
    s1: Saturation = jnp.tanh,
    s2: Saturation = jnp.tanh,
) -> Array:
    """bool []: max Re sigma(-D + lam J0) > margin, i.e. z = 0 is (exponentially) unstable."""
    return neutral_growth_rate(p, opt_mask, s1, s2) > margin


def break_indecision(
    p: NODParams,
    opt_mask,
    margin: float = 0.1,
    max_doublings: int = 64,
    s1: Saturation = jnp.tanh,
    s2: Saturation = jnp.tanh,
) -> NODParams:
    """Online guard: raises alpha and lam so that z = 0 is unstable with ``margin``.

    1. If max Re sigma(J0) < margin (in particular when J0 has no eigenvalue with positive
       real part, e.g. alpha = 0 and no coupling), add c = margin - max Re sigma(J0) to every
       active alpha. alpha sits on J0's diagonal, so this is J0 + c I and shifts every
       eigenvalue by exactly c; afterwards max Re sigma(J0) >= margin and lam* is finite.
    2. lam <- max(lam, (1 + margin) lam*), lam* = ``critical_attention``.
    3. Verify max Re sigma(-D + lam J0) >= margin and double lam until it holds (at most
       ``max_doublings`` times, a lax.while_loop; it always ends for finite params since the
       growth rate grows like lam * max Re sigma(J0)).

    Step 3 exists because the paper's bound is exact only for D = d I, where
    sigma(-D + lam J0) = -d + lam sigma(J0). For non-uniform d the eigenvalues of -D + lam J0
    are not shifted copies of lam sigma(J0), and lam > ||d||_inf / max Re sigma(J0) can leave
    z = 0 stable when J0 is non-normal (tests/test_nod.py has a 2x2 counterexample). Even
    for D = d I, lam = (1 + margin) lam* only gives a growth rate of margin * d, so lam is
    doubled whenever d < 1.

    lam and alpha never decrease; the other fields are returned unchanged. Jit-able, no host
    round trip (``opt_mask`` concrete; ``margin`` and ``max_doublings`` static). Gradients
    flow through lam* and the alpha shift; the doubling count is treated as a constant.

    Args:
      p: NODParams (no leading axes; vmap for batches).
      opt_mask: [N, K] bool, concrete.
      margin: > 0; required eigenvalue margin of J0 and of -D + lam J0, and the relative
        margin of lam over lam*.
      max_doublings: cap on the doublings of step 3.
      s1, s2: saturations.
    """
    if not margin > 0:
        raise ValueError(f"margin must be > 0, got {margin}")
    return _break_indecision_jit(p, _Mask(opt_mask), float(margin), int(max_doublings), s1, s2)


@functools.partial(jax.jit, static_argnums=(1, 2, 3, 4, 5))
def _break_indecision_jit(p, m: _Mask, margin, max_doublings, s1, s2):
    mask = m.array

    # 1. Self-reinforcement shift.
    r0 = _max_real_eig(_j0(p, mask, s1, s2))
    c = jnp.maximum(margin - r0, 0.0).astype(p.alpha.dtype)
    p = p._replace(alpha=p.alpha + jnp.where(mask, c, 0.0))

    # 2. Attention above the critical value.
    lam_star = _critical_attention(p, mask, s1, s2)
    lam = jnp.maximum(p.lam, (1.0 + margin) * lam_star).astype(p.lam.dtype)

    # 3. Verification: double lam until the linearisation grows at rate >= margin.
    p_sg = jax.lax.stop_gradient(p)
    neg_d = -jnp.diag(flatten(p_sg.d, mask))
    j0 = _j0(p_sg, mask, s1, s2)

    def short(lam_k):
        return _max_real_eig(neg_d + lam_k * j0) < margin

    def cond(state):
        k, lam_k = state
        return (k < max_doublings) & short(lam_k)

    def body(state):
        k, lam_k = state
        return k + 1, 2.0 * lam_k

    k, _ = jax.lax.while_loop(cond, body, (jnp.asarray(0), jax.lax.stop_gradient(lam)))
    lam = lam * (2.0 ** k).astype(lam.dtype)
    return p._replace(lam=lam)

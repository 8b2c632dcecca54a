"""The indecision-breaking guard (paper, Theorem 1) of the opinion dynamics in `nod`.

Linearised at the neutral opinion z = 0, zdot = (-D + lam J_0) z + b, with J_0 the Jacobian
of the stacked saturation terms at 0 (over the active entries, agent-major as `nod.flatten`).
For lam above lam* = ||col(d)||_inf / max Re+(sigma(J_0)) the neutral opinion is unstable:
opinions leave it exponentially from an arbitrarily small bias. The paper's bound is exact only
for uniform damping, so `break_indecision` verifies instability and doubles lam until it holds.
Every function needs ``opt_mask`` concrete (a numpy array or nested list, closed over under
``jit``) and jits itself with the mask static, compiling once per mask; all are pure and
inline into an enclosing jit.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .nod import Array, NODParams, Saturation, flatten, saturation, unflatten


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

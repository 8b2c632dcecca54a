"""The data-parallel train step of nnod-train: the device mesh, the jitted step, its batches.

The batch axis is sharded over a 1-D mesh ('data') of devices (NamedSharding(mesh,
P('data'))), parameters and optimiser state are replicated; the loss is a global mean over
observed entries, so the step equals the single-device step (to rounding). On several devices
the loss's sums are computed per device (shard_map) and reduced after it, so that no collective
sits inside a loop (`make_steps`). On a CPU-only machine nnod-train splits the host into one XLA
device per core (`host_devices`).
"""
from __future__ import annotations
# JAX is imported inside the functions that use it: nnod-train's main() sets JAX's precision
# and cache (race_sim.jax_setup.configure) before the first JAX import.

import os

import numpy as np


def host_devices(batch: int) -> int:
    """How many XLA host devices `nnod-train` splits a CPU into: one per core, at most one per
    window of a batch, and a divisor of the batch (so no shard is padded)."""
    cores = os.cpu_count() or 1
    return max(d for d in range(1, min(cores, batch) + 1) if batch % d == 0)


def make_mesh(devices: int = 0):
    """1-D mesh ('data',) over the first `devices` devices (0 = all)."""
    import jax
    from jax.sharding import Mesh

    devs = jax.devices()
    n = len(devs) if devices in (0, None) else int(devices)
    if not 1 <= n <= len(devs):
        raise ValueError(f"asked for {n} devices, {len(devs)} available")
    return Mesh(np.asarray(devs[:n]), ("data",))


def make_steps(pred, game, cost, sigma, tx, mesh, restarts: int = 8, weight_loss: float = 0.0,
               weight_target: str = "weights"):
    """Jitted (train_step, eval_terms) on `mesh`: batch sharded on 'data', the rest replicated.

    train_step(params, opt_state, track, batch) -> (params, opt_state, loss, U [B, T, N, 2]), U the
    predicted controls (for the game models: the forward equilibrium, a warm start for the
    window's next visit, `inverse_game.Window.u_warm`);
    eval_terms(params, track, batch) -> (sse sum, observed count), with `weight_loss` > 0
    (sse, count, weight error sum, weight count) of `inverse_game.weight_error` (`weight_target`).
    The loss is the NLL per observed entry, plus weight_loss x the ego slots' mean error per
    recorded entry when weight_loss > 0 (the batch then carries theta).
    Both share one compiled loss-and-gradient function (the expensive compile: the forward
    solve and the differentiable LQ game); the optimiser update is a second, small jit."""
    import jax
    import optax
    from jax.sharding import NamedSharding, PartitionSpec as P

    from .inverse_game import batch_loss, weight_error

    repl = NamedSharding(mesh, P())
    shard = NamedSharding(mesh, P("data"))

    def sums(params, track, batch):
        """(S, C, U[, Sw, Cw]) of the windows in `batch` (one device's shard, or all)."""
        _, (S, C, _, U) = batch_loss(pred, game, cost, sigma, params, track, batch, predictions=True,
                                     restarts=restarts)
        out = (S, C, jax.lax.stop_gradient(U))
        return out + (weight_error(pred, game, params, track, batch, weight_target) if weight_loss > 0 else ())

    if mesh.devices.size > 1:
        # Every device computes its own windows' sums inside shard_map and only the sums are
        # reduced, after it. Under plain SPMD sharding a vmapped while_loop over the sharded batch
        # (the Theorem-1 guard's doubling loop in every carried-opinion tick) reduces its
        # condition across devices, a collective inside a loop, which XLA:CPU can order against an
        # independent collective outside the loop differently on each device: both then wait
        # forever at different rendezvous (bench_train hung so, with op_ids 1 and 16).
        def local(params, track, batch):
            out = sums(params, track, batch)
            return tuple(a[None] if a.ndim == 0 else a for a in out)

        n_out = 5 if weight_loss > 0 else 3
        specs = tuple(P("data") for _ in range(n_out))
        sharded = jax.shard_map(local, mesh=mesh, in_specs=(P(), P(), P("data")), out_specs=specs, check_vma=False)

        def total(params, track, batch):  # U stays per window; every other output is a sum
            out = sharded(params, track, batch)
            return tuple(a if k == 2 else jax.numpy.sum(a) for k, a in enumerate(out))
    else:
        total = sums

    def loss_fn(params, track, batch):
        S, C, U, *w = total(params, track, batch)
        loss = S / jax.numpy.maximum(C, 1.0)
        if weight_loss <= 0:
            return loss, (S, C, U)
        Sw, Cw = w
        return loss + weight_loss * Sw / jax.numpy.maximum(Cw, 1.0), (S, C, U, Sw, Cw)

    # ((loss, (S, C, U[, Sw, Cw])), grad): U [B, ...] stays sharded like the batch it may warm-start
    aux = (repl, repl, shard) + ((repl, repl) if weight_loss > 0 else ())
    grad_fn = jax.jit(jax.value_and_grad(loss_fn, has_aux=True), in_shardings=(repl, repl, shard),
                      out_shardings=((repl, aux), repl))

    def _update(params, opt_state, g):
        updates, opt_state = tx.update(g, opt_state, params)
        return optax.apply_updates(params, updates), opt_state

    update = jax.jit(_update, in_shardings=(repl, repl, repl), out_shardings=(repl, repl), donate_argnums=(0, 1))

    def train_step(params, opt_state, track, batch):
        # Placed as the step's outputs are, so that fresh arrays (e.g. pred.init's) and the
        # step's own outputs share one compiled executable (a no-op once they are).
        params, opt_state = jax.device_put((params, opt_state), repl)
        (loss, (_, _, U, *_)), g = grad_fn(params, track, batch)
        params, opt_state = update(params, opt_state, g)
        return params, opt_state, loss, U

    def eval_terms(params, track, batch):
        a = grad_fn(params, track, batch)[0][1]
        return a[:2] + a[3:]

    return train_step, eval_terms


def to_window(w, theta: bool = False):
    """data.windows.Windows (or a slice) -> inverse_game.Window of jnp arrays; with `theta`
    also the recorded weights (`make_steps`' weight_loss)."""
    import jax.numpy as jnp

    from .inverse_game import Window

    th = jnp.asarray(w.theta) if theta else None
    return Window(jnp.asarray(w.x), jnp.asarray(w.mask_x), jnp.asarray(w.u), jnp.asarray(w.mask_u), theta=th)


def padded_batches(w, B: int):
    """Windows in batches of exactly B; the last one padded with fully masked copies (they
    add nothing to the (sse, count) sums)."""
    n = len(w)
    for i in range(0, n, B):
        idx = np.arange(i, min(i + B, n))
        b = w.take(idx)
        if len(idx) < B:
            pad = w.take(np.zeros(B - len(idx), int))
            th = None if b.theta is None else np.concatenate([b.theta, np.full_like(pad.theta, np.nan)])
            b = type(b)(np.concatenate([b.x, pad.x]), np.concatenate([b.mask_x, np.zeros_like(pad.mask_x)]),
                        np.concatenate([b.u, pad.u]), np.concatenate([b.mask_u, np.zeros_like(pad.mask_u)]),
                        np.concatenate([b.episode, pad.episode]), np.concatenate([b.start, pad.start]), 0, th)
        yield b



"""Training-step benchmark: wall time of one optimiser step (loss, gradient, Adam update).

    from train_step import train_step_ms  # benchmarks/ on sys.path, as bench_train.py runs
    train_step_ms()  # {"neural_nod": {"median_ms": ..., "p99_ms": ...}, "mlp_ig": {...}, ...}

Each step is `steps.make_steps`' train_step on a batch of `batch` real expert windows of
`window` observed steps, played over the planners' `horizon` (21) as `nnod-train` does, from an
nnod-collect dataset (`data`, default bags/expert: `make models` makes it), with the given
networks and the training defaults of the forward solve (`train.TrainConfig`). The windows
come from different races (seeded choice); Neural NOD's carry the opinions of their race
(`inverse_game.OpinionContext`), as in training. Without a dataset the windows are synthetic
(random starts, the untrained model's equilibrium plus noise) and the result says so. The first call (compile) is reported apart (compile_s); repeats are
timed with block_until_ready. For the game models a second series ("warm_") starts every
forward solve from the previous step's equilibrium of the same window (`nnod-train
--warm-start`, the steady state of a window revisited every epoch). Call after
`jax_setup.configure()` (float64).
"""
from __future__ import annotations

import time

import numpy as np


def _windows(pred, game, cost, sigma, params, track, batch, window, seed):
    import jax
    import jax.numpy as jnp

    from race_sim.runner import random_start

    from nnod_planner.learning.inverse_game import Window, batch_loss

    N = pred.n_cars
    keys = jax.random.split(jax.random.PRNGKey(seed), batch)
    q0 = jnp.stack([random_start(k, track, N) for k in keys])
    x = jnp.zeros((batch, window + 1, N * 4), q0.dtype).at[:, 0].set(q0.reshape(batch, -1))
    mx = jnp.zeros((batch, window + 1, N * 4), bool).at[:, 0].set(True)
    w0 = Window(x, mx, jnp.zeros((batch, window, N, 2), q0.dtype), jnp.zeros((batch, window, N, 2), bool))
    _, (_, _, Qp, Up) = jax.jit(lambda p, w: batch_loss(pred, game, cost, sigma, p, track, w, True))(params, w0)
    rng = np.random.default_rng(seed)
    Qn = np.asarray(Qp) + rng.normal(size=Qp.shape) * np.array([0.1, 0.1, 0.01, 0.1])
    Un = np.asarray(Up) + rng.normal(size=Up.shape) * np.array([0.5, 0.01])
    return Window(jnp.asarray(Qn.reshape(batch, window + 1, N * 4)), jnp.ones(mx.shape, bool), jnp.asarray(Un),
                  jnp.ones(w0.mask_u.shape, bool))


def _real_windows(pred_kind, hidden, track, data, batch, window, horizon, seed, carry):
    """(predictor with the data's normalisation, Window batch) of real expert windows."""
    import jax
    import jax.numpy as jnp

    from nnod_planner.learning.data.bags import load_dataset
    from nnod_planner.learning.data.windows import (filled_races, make_windows, normalisation_stats, opinion_context,
                                                    pad_windows)
    from nnod_planner.learning.inverse_game import game_for
    from nnod_planner.learning.learned_policy import opinion_unroll
    from nnod_planner.learning.networks import Norm, make_predictor
    from nnod_planner.learning.steps import to_window

    _, episodes = load_dataset(data)
    w = make_windows(episodes, window, window)
    stats = normalisation_stats(w, track, 2, pred_kind)
    pred = make_predictor(pred_kind, 2, hidden, Norm(np.asarray(stats["feature_mean"]), np.asarray(stats["feature_std"])))
    rng = np.random.default_rng(seed)
    idx = []
    for e in rng.permutation(len(episodes)):  # one window per race, a random one
        cand = np.flatnonzero(w.episode == e)
        if cand.size:
            idx.append(rng.choice(cand))
        if len(idx) == batch:
            break
    if len(idx) < batch:  # fewer races than windows in a batch (the shipped sample): any windows
        idx = rng.choice(len(w), batch, replace=False)
    b = w.take(np.asarray(idx))
    if pred_kind != "e2e_bc":
        b = pad_windows(b, horizon)
    win = to_window(b)
    if pred_kind == "neural_nod":
        races = filled_races(episodes, 2)
        params = pred.init(jax.random.PRNGKey(seed))
        game = game_for("neural_nod", 2, horizon)
        Z = np.asarray(jax.jit(jax.vmap(lambda Q: opinion_unroll(pred, game, params, track, Q)))(jnp.asarray(races)))
        win = win._replace(ctx=jax.tree_util.tree_map(jnp.asarray, opinion_context(races, Z, b.episode, b.start, carry)))
    return pred, win


def train_step_ms(models=("neural_nod", "mlp_ig"), batch: int = 16, window: int = 10, horizon: int = 21,
                  hidden=(256,) * 5, repeats: int = 10, seed: int = 0, devices: int = 1,
                  data: str | None = "bags/expert") -> dict:
    """Median and p99 wall time (ms) of one training step per model kind (module docstring)."""
    import jax
    import optax
    from jax.sharding import NamedSharding, PartitionSpec as P

    from race_sim.track import load_track

    from nnod_planner.learning.data.config import CollectConfig, cost_params
    from nnod_planner.learning.inverse_game import Sigma, game_for
    from nnod_planner.learning.networks import make_predictor
    from nnod_planner.learning.steps import make_mesh, make_steps
    from nnod_planner.learning.train import TrainConfig

    track = load_track("default")
    cost = cost_params(CollectConfig())
    sigma = Sigma()
    mesh = make_mesh(devices)
    tc = TrainConfig()
    out = {}
    import os

    real = data is not None and os.path.isfile(os.path.join(data, "manifest.json"))
    for kind in models:
        H = window if kind == "e2e_bc" else horizon
        game = None if kind == "e2e_bc" else game_for(kind, 2, H, tc.max_iter, tc.tol)
        if real:
            pred, w = _real_windows(kind, hidden, track, data, batch, window, H, seed, tc.carry)
        else:
            pred = make_predictor(kind, 2, hidden)
            if game is None:
                w = _windows(make_predictor("mlp_ig", 2, (8,)), game_for("mlp_ig", 2, window), cost, sigma,
                             make_predictor("mlp_ig", 2, (8,)).init(jax.random.PRNGKey(seed)), track, batch, window, seed)
            else:
                w = _windows(make_predictor(kind, 2, hidden), game, cost, sigma,
                             make_predictor(kind, 2, hidden).init(jax.random.PRNGKey(seed)), track, batch, H, seed)
        params = pred.init(jax.random.PRNGKey(seed))
        tx = optax.chain(optax.clip_by_global_norm(1.0), optax.adam(1e-3))
        step, _ = make_steps(pred, game, cost, sigma, tx, mesh, tc.restarts)
        shard = NamedSharding(mesh, P("data"))
        w = jax.device_put(w, shard)
        tr = jax.device_put(track, NamedSharding(mesh, P()))
        opt = tx.init(params)
        t0 = time.perf_counter()
        params, opt, loss, U = step(params, opt, tr, w)
        jax.block_until_ready(loss)
        compile_s = time.perf_counter() - t0
        rec = dict(repeats=repeats, compile_s=compile_s, batch=batch, window=window, horizon=H, hidden=list(hidden),
                   devices=int(mesh.devices.size), max_iter=tc.max_iter, restarts=tc.restarts,
                   windows="real: " + os.path.relpath(data) if real else "synthetic (no dataset)")
        modes = {"cold": w}
        if game is not None:  # the amortised warm start of `nnod-train --warm-start`
            modes["warm"] = w._replace(u_warm=U, warm=jax.device_put(np.ones(batch, bool), shard))
        for mode, wb in modes.items():
            if mode == "warm":  # another input tree: compile it outside the timed repeats
                params, opt, loss, U = step(params, opt, tr, wb)
                jax.block_until_ready(loss)
                wb = wb._replace(u_warm=U)
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                params, opt, loss, U = step(params, opt, tr, wb)
                jax.block_until_ready((params, loss))
                times.append(1e3 * (time.perf_counter() - t0))
                if mode == "warm":
                    wb = wb._replace(u_warm=U)
            key = "" if mode == "cold" else "warm_"
            rec[f"{key}median_ms"] = float(np.median(times))
            rec[f"{key}p99_ms"] = float(np.percentile(times, 99))
        rec["final_loss"] = float(loss)
        out[kind] = rec
    return out


if __name__ == "__main__":
    import json
    import sys

    from race_sim.jax_setup import configure

    configure(float64=True)
    print(json.dumps(train_step_ms(repeats=int(sys.argv[1]) if len(sys.argv) > 1 else 10), indent=1))

"""The randomised trials of nnod-eval and racing them in batches (vmap over trials in one jit).

Trial t of a setting draws its start and the rival's weights from fold_in(PRNGKey(seed), t)
(`scenario.draw_scenario`; the rival's block weight range per setting, BLOCK_RANGE). Every
method races the same trials; the rival's weights are traced data, so one compile per method
serves every trial.
"""
from __future__ import annotations
# JAX and the core are imported inside the functions that use them: nnod-eval's main() sets
# JAX's precision and cache (race_sim.jax_setup.configure) before the first JAX import.

import functools
import time

from ..defaults import BLOCK_RANGE as SCENARIO_BLOCK
from .methods import METHODS, PRIVILEGED, EvalContext

SETTINGS = ("id", "ood", "bc_rival", "noisy_data")
STARTS = ("random", "settled")  # draw_trials' start kinds
BLOCK_RANGE = {"id": SCENARIO_BLOCK["id"], "ood": SCENARIO_BLOCK["ood"], "bc_rival": SCENARIO_BLOCK["id"],
               "noisy_data": SCENARIO_BLOCK["id"]}


def race_with_theta(track, q0, theta, policies: tuple, steps: int):
    """One race of (ego, rival) policies (race_sim.runner.run_race) with the rival's weights
    theta [N, K] as both cars' traced params (an ego that must not see them is `closed`,
    `build_egos`). Returns (RaceOutcome, ego mean speed [], ego fallback
    count [])."""
    import jax.numpy as jnp

    from race_sim.runner import run_race

    res = run_race(track, q0, policies, steps, params=(theta, theta))
    return res.outcome, res.q[1:, 0, 3].mean(), jnp.sum(res.info[0].fallback)


@functools.lru_cache(maxsize=None)
def _batched(policies: tuple, steps: int):
    import jax

    def run(track, q0s, thetas):
        return jax.vmap(lambda q0, th: race_with_theta(track, q0, th, policies, steps))(q0s, thetas)

    return jax.jit(run)


def draw_trials(seed: int, trials: int, track, setting: str, n_cars: int = 2, lane_range=None,
                start: str = "random", rival_v_scale: float | None = None):
    """Per-trial starts q0 [n, N, 4] and rival weights theta_r [n, N, K], block weights [n]:
    trial t is `scenario.draw_scenario` of the key fold_in(PRNGKey(seed), t) (so trial t is the
    same for any n, and the rival is drawn as in the training data). lane_range (lo, hi): the
    rival's lane-preference weight draws (None: the data's, defaults.LANE_RANGE; (0, 0): a
    rival that holds the racing line; the starts and block weights are the same either way).
    start "settled": each drawn start made `scenario.settled_start` at the rival's speed scale
    rival_v_scale (the same rivals and weights)."""
    import jax
    import jax.numpy as jnp

    from ..scenario import draw_scenario

    base = jax.random.PRNGKey(seed)
    kw = {} if lane_range is None else {"lane_range": tuple(lane_range)}
    if start not in STARTS:
        raise ValueError(f"start must be one of {STARTS}, got {start!r}")
    sc = jax.vmap(lambda t: draw_scenario(jax.random.fold_in(base, t), track, n_cars, BLOCK_RANGE[setting], **kw))(
        jnp.arange(trials))
    if start == "settled":
        from ..scenario import settled_start

        sc["q0"] = jax.vmap(lambda q: settled_start(track, q, v_scale=rival_v_scale))(sc["q0"])
    return sc["q0"], sc["theta_r"], sc["block"]


def build_egos(methods, game, ctx: EvalContext) -> dict:
    """{method: ego Policy}; non-privileged egos are `closed` (they never see theta_r)."""
    from race_sim.runner import closed

    return {m: (METHODS[m](game, 0, ctx) if m in PRIVILEGED else closed(METHODS[m](game, 0, ctx))) for m in methods}


def evaluate(policies: tuple, track, q0s, thetas, steps: int, batch: int, desc: str = "", progress: bool = True,
             done: dict | None = None, on_batch=None, log=None):
    """Race every trial (B at a time) -> (outcome dict of numpy arrays [n], timing dict).

    done: {first trial of a batch: {field: per-trial values}} of batches already raced (a
    resumed run; they are not raced again); on_batch(first trial, {field: numpy [k]}) is called
    after each batch that is raced (partial results); log(text) gets one line per batch."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    from tqdm import tqdm

    n = q0s.shape[0]
    batch = max(1, min(batch, n))
    done = done or {}
    starts = list(range(0, n, batch))
    todo = [i for i in starts if i not in done]
    compile_s, compiled = 0.0, None
    if todo:
        fn = _batched(policies, steps)
        t0 = time.perf_counter()
        compiled = fn.lower(track, q0s[:batch], thetas[:batch]).compile()
        compile_s = time.perf_counter() - t0
    chunks = {i: {f: np.asarray(v) for f, v in done[i].items()} for i in starts if i in done}
    t0 = time.perf_counter()
    for b, i in enumerate(tqdm(todo, desc=desc, disable=not progress, unit="batch")):
        q, th = q0s[i:i + batch], thetas[i:i + batch]
        k = q.shape[0]
        if k < batch:  # pad the last batch (same compiled shapes), drop the padding after
            q = jnp.concatenate([q, jnp.repeat(q[-1:], batch - k, 0)])
            th = jnp.concatenate([th, jnp.repeat(th[-1:], batch - k, 0)])
        out = jax.block_until_ready(compiled(track, q, th))
        o, v, fb = jax.tree_util.tree_map(lambda a: np.asarray(a)[:k], out)
        chunk = {f: np.asarray(getattr(o, f)) for f in o._fields}
        chunk["ego_mean_speed"] = v
        chunk["ego_fallbacks"] = fb
        chunks[i] = chunk
        if on_batch is not None:
            on_batch(i, chunk)
        if log is not None:
            log(f"{desc}: batch {starts.index(i) + 1}/{len(starts)} done (trials {i}-{i + k - 1}, "
                f"{time.perf_counter() - t0:.1f} s)")
    run_s = time.perf_counter() - t0
    res = {f: np.concatenate([chunks[i][f] for i in starts]) for f in chunks[starts[0]]}
    raced = sum(min(batch, n - i) for i in todo)
    return res, {"compile_s": compile_s, "run_s": run_s, "resumed_trials": n - raced,
                 "races_per_s": raced / run_s if run_s > 0 else float("inf")}

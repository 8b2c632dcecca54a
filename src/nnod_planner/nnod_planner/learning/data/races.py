"""One race of an nnod-collect dataset: the demonstrator against the rival, per-tick arrays.

Races (car 0 = "ego", car 1 = "rival"): the scenario is drawn as the evaluation draws it
(`scenario.draw_scenario`: start, the rival's block weight ~ U[0, 30] and lane preference).
  rival  the evaluation's rival: a fixed-weight game player with its drawn weights
         (`planner_step.game_policy`), assuming the ego's default weights.
  ego    the expert (`expert.expert_policy`): it knows the rival's weights, solves the game
         once per option set every tick and commits, with hysteresis, to the plan that leads
         the rival most at the plan's end without coming close to it or to an edge.
Both plan with `RacingGame` (planner horizon 21, 15 ILQ iterations), warm-started from their
previous plans; a non-finite plan gives the minimal-risk control. In the noisy-partial variant
the ego also has the reaction delay and control noise (`config`).

Determinism: race i draws everything from fold_in(PRNGKey(seed), i), so a dataset is the same
for any number of workers.
"""
from __future__ import annotations

import functools

import jax
import numpy as np
from race_sim.timing import DT

from .config import CollectConfig, cost_params, race_game, race_track


def race_draws(cfg: CollectConfig, seed: int, index: int) -> dict:
    """The random draws of race `index` of dataset `seed` (host values; `key` for the race):
    the scenario (`scenario.draw_scenario`, as the evaluation draws it; every cfg.settled_every-th
    race's start made `scenario.settled_start`) and the reaction delay."""
    from ...scenario import draw_scenario, settled_start

    key = jax.random.fold_in(jax.random.PRNGKey(seed), index)
    k_scn, k_delay, k_run = jax.random.split(key, 3)
    track = race_track(cfg.track)
    sc = jax.tree_util.tree_map(np.asarray, draw_scenario(k_scn, track, 2, cfg.block_range))
    settled = bool(cfg.settled_every) and index % cfg.settled_every == 0
    if settled:
        sc["q0"] = np.asarray(settled_start(track, sc["q0"], v_scale=cfg.rival_v_scale))
    delay = int(jax.random.randint(k_delay, (), 0, cfg.noise.delay_max + 1)) if cfg.noisy else 0
    return dict(q0=sc["q0"], theta_r=sc["theta_r"], block=float(sc["block"]),
                side="inside" if bool(sc["inside"]) else "outside", lane=float(sc["lane"]), delay=delay, key=k_run,
                start="settled" if settled else "random")



def demonstrator(cfg: CollectConfig):
    """The recorded ego: the expert (`expert.expert_policy`) with the noisy variant's reaction
    delay and control noise. A race_sim.runner.Policy of car 0 with params (theta_r [N, K],
    delay [] int, key); info: the expert's."""
    import jax.numpy as jnp

    from race_sim.runner import Policy
    from race_sim.vehicle import VehicleParams, clip_controls

    from ..expert import expert_policy

    ex = expert_policy(race_game(cfg), cost_params(cfg), cfg.expert)
    D = cfg.noise.delay_max + 1
    u_sigma = jnp.asarray(cfg.noise.u_sigma)
    vp = VehicleParams()

    def init(params, q0, track):
        return ex.init(params[0], q0, track), jnp.full((D, 2), jnp.nan, q0.dtype)

    def act(params, mem, state, track):
        theta_r, delay, key = params
        m, fifo = mem
        u, m, info = ex.act(theta_r, m, state, track)
        fifo = jnp.concatenate([u[None], fifo[:-1]], 0)  # fifo[0]: the newest choice
        u_app = jnp.where(jnp.isfinite(fifo[delay]), fifo[delay], u)
        if cfg.noisy:
            u_app = u_app + u_sigma * jax.random.normal(jax.random.fold_in(key, state.t), (2,), u_app.dtype)
        return clip_controls(state.q[0], u_app, vp), (m, fifo), info

    return Policy(init, act)


@functools.lru_cache(maxsize=8)
def _policies(cfg: CollectConfig):
    from ...planner_step import game_policy

    return demonstrator(cfg), game_policy(race_game(cfg), 1, None, cost_params(cfg))


@functools.partial(jax.jit, static_argnums=0)
def _race(cfg: CollectConfig, track, q0, theta_r, delay, key):
    """One race of the demonstrator against the rival (race_sim.runner.run_race).
    theta_r [N, K] (the rival's game), delay [] int. Returns per-tick arrays (see
    `simulate`)."""
    import jax.numpy as jnp

    from race_sim import track as trk
    from race_sim.runner import run_race

    res = run_race(track, q0, _policies(cfg), cfg.steps, DT, params=((theta_r, delay, key), theta_r))
    st, info = res.states, res.info[0]
    pre = lambda a: a[:-1]  # the state each tick's control answers
    _, e = jax.vmap(lambda q: trk.frenet(track, q[:, :2]))(pre(st.q))
    out = dict(q=pre(st.q), s=pre(st.s), e=e, progress=pre(st.progress), collided=pre(st.collided),
               off_track=pre(st.off_track), u=res.u, theta=info.theta, option=info.option, J=info.J,
               fallback=jnp.stack([info.fallback, res.info[1].fallback], -1),
               iterations=jnp.stack([info.iterations, res.info[1].iterations], -1))
    last = res.final
    _, e_last = trk.frenet(track, last.q[:, :2])
    final = dict(q=last.q, s=last.s, e=e_last, progress=last.progress, collided=last.collided,
                 off_track=last.off_track)
    return out, final, last.position, st.position[0]


def simulate(cfg: CollectConfig, seed: int, index: int) -> dict:
    """Race `index` of dataset `seed`: numpy arrays q [S+1, N, 4], s, e, progress [S+1, N],
    status [S+1, N], u [S, N, 2], theta [S, N, K], option [S] (index into cfg.expert.options),
    and metadata."""
    import jax.numpy as jnp

    draws = race_draws(cfg, seed, index)
    track = race_track(cfg.track)
    out, final, pos_end, pos_start = _race(cfg, track, jnp.asarray(draws["q0"]), jnp.asarray(draws["theta_r"]),
                                           jnp.asarray(draws["delay"]), draws["key"])
    out = jax.tree_util.tree_map(np.asarray, out)
    final = jax.tree_util.tree_map(np.asarray, final)
    cat = lambda k: np.concatenate([out[k], final[k][None]], 0)
    status = (cat("collided").astype(np.int64) * 1) | (cat("off_track").astype(np.int64) * 2)
    names = [k for k, _ in cfg.expert.options]
    opt = out["option"].astype(int)
    pos_end, pos_start = np.asarray(pos_end), np.asarray(pos_start)
    meta = dict(
        index=index, q0=draws["q0"].tolist(), rival_block=draws["block"], rival_side=draws["side"],
        rival_lane=draws["lane"], delay=draws["delay"],
        ego_options={n: int(np.sum(opt == i)) for i, n in enumerate(names)},
        option_switches=int(np.sum(opt[1:] != opt[:-1])),
        first_option=names[opt[0]] if len(opt) else None,
        safe=bool(not (status[-1, 0] & 3)), start_gap_m=float(pos_start[1] - pos_start[0]),
        end_leading_distance_m=float(pos_end[0] - pos_end[1]),
        fallbacks=int(out["fallback"].sum()), finite=bool(np.isfinite(out["q"]).all()),
    )
    if cfg.settled_every:  # only then: datasets without settled starts stay as they were
        meta["start"] = draws["start"]
    return dict(q=cat("q"), s=cat("s"), e=cat("e"), progress=cat("progress"), status=status,
                u=out["u"], theta=out["theta"], option=opt, meta=meta)

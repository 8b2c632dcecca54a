"""DAgger for E2E-BC: the expert relabels the states the cloned policy visits.

Round r races the current policy (the parameters at the round's start) as the ego in `dagger_races`
scenarios of the dataset's own draw (`scenario.draw_scenario` with keys fold_in(PRNGKey(seed),
DAGGER_OFFSET + 1000 r + i): races the dataset never used) against the dataset's rival, with
the expert (`expert.expert_policy`, knowing the rival) shadowing it: at every visited state the
expert computes its own control, carrying its own memory, and that control becomes the label.
The ego's applied control is the policy's (pure DAgger, no mixing). The episodes (states of
both cars, the ego's expert controls; the rival's controls unlabelled) are saved as
<out>/dagger_r<r>.npz, so a resumed training reuses them.
"""
from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from race_sim.runner import Policy, run_race

from ..planner_step import game_policy
from ..scenario import draw_scenario
from .data.bags import Episode
from .data.config import cost_params, race_game, race_track
from .expert import expert_policy
from .learned_policy import model_policy

DAGGER_OFFSET = 1_000_000


def shadow(policy: Policy, expert: Policy) -> Policy:
    """Car 0 driven by `policy` while `expert` computes its control on the same states; params
    (policy params, theta_r); info: the expert's control [2]."""

    def init(params, q0, track):
        return policy.init(params[0], q0, track), expert.init(params[1], q0, track)

    def act(params, mem, state, track):
        u, m_p, _ = policy.act(params[0], mem[0], state, track)
        u_e, m_e, _ = expert.act(params[1], mem[1], state, track)
        return u, (m_p, m_e), u_e

    return Policy(init, act)


def relabelled_races(pred, params, ccfg, seed: int, round_: int, races: int, batch: int = 10) -> list[Episode]:
    """`races` races of the policy `pred`/`params` with the expert's labels -> Episodes."""
    track = race_track(ccfg.track)
    game, cost = race_game(ccfg), cost_params(ccfg)
    dt = jnp.result_type(float)
    ego = shadow(model_policy(pred, None, game, 0, cost), expert_policy(game, cost, ccfg.expert))
    rival = game_policy(game, 1, None, cost)
    keys = [jax.random.fold_in(jax.random.PRNGKey(seed), DAGGER_OFFSET + 1000 * round_ + i) for i in range(races)]
    sc = jax.vmap(lambda k: draw_scenario(k, track, 2, ccfg.block_range))(jnp.stack(keys))
    P = jax.tree_util.tree_map(lambda a: jnp.asarray(a, dt), params)

    @jax.jit
    def run(q0, th):
        def one(q, t):
            res = run_race(track, q, (ego, rival), ccfg.steps, params=((P, t), t))
            return res.q, res.info[0]
        return jax.vmap(one)(q0, th)

    eps = []
    for i in range(0, races, batch):
        Q, U_e = jax.tree_util.tree_map(np.asarray, run(sc["q0"][i:i + batch].astype(dt), sc["theta_r"][i:i + batch].astype(dt)))
        for j in range(Q.shape[0]):
            x = Q[j].reshape(Q.shape[1], -1)
            u = np.full((U_e.shape[1], 2, 2), np.nan)
            u[:, 0] = U_e[j]
            if not np.isfinite(x).all() or not np.isfinite(U_e[j]).all():
                continue  # (the simulator keeps states finite; a race that is not is left out)
            eps.append(Episode(f"dagger_r{round_}_{i + j}", x, np.isfinite(x), u, np.isfinite(u)))
    return eps


def dagger_episodes(out, round_: int, pred, params, ccfg, cfg, seed: int) -> list[Episode]:
    """Round `round_`'s relabelled episodes: from <out>/dagger_r<round>.npz if there, else raced
    now with `params` and saved."""
    path = Path(out) / f"dagger_r{round_}.npz"
    if path.is_file():
        z = np.load(path, allow_pickle=False)
        return [Episode(f"dagger_r{round_}_{k}", z["x"][k], z["mask_x"][k], z["u"][k], z["mask_u"][k])
                for k in range(z["x"].shape[0])]
    eps = relabelled_races(pred, params, ccfg, seed, round_, cfg.dagger_races)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, x=np.stack([e.x for e in eps]), mask_x=np.stack([e.mask_x for e in eps]),
             u=np.stack([e.u for e in eps]), mask_u=np.stack([e.mask_u for e in eps]))
    tmp.replace(path)
    return eps

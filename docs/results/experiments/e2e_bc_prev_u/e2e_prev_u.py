"""E2E-BC that also sees the ego's previous control, with DAgger (RULE.txt).

  .venv/bin/python docs/results/experiments/e2e_bc_prev_u/e2e_prev_u.py fit [ROUNDS] [RACES] [OUT]
  .venv/bin/python docs/results/experiments/e2e_bc_prev_u/e2e_prev_u.py eval BASE.json ROUND [OUT]

fit: round 0 on bags/expert, then ROUNDS DAgger rounds of RACES races (OUT/round<r>.npz, reused
by a rerun; OUT/r<r>.msgpack the clone after round r). eval: the clone of ROUND raced on the
trials of BASE.json (an nnod-eval run of the shipped e2e_bc) with its rival; writes BASE.json's
report with a method "prev_u" added to OUT/eval.json, for evaluation.compare.
"""
import json
import pathlib
import sys
import time
from typing import NamedTuple

from race_sim.jax_setup import configure

configure()
import flax.linen as nn  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402
from flax import serialization  # noqa: E402

from nnod_planner.costs import CostParams  # noqa: E402
from nnod_planner.defaults import SCENARIO_STALL_STOP  # noqa: E402
from nnod_planner.evaluation.metrics import race_metrics  # noqa: E402
from nnod_planner.evaluation.trials import draw_trials, evaluate  # noqa: E402
from nnod_planner.learning.data.bags import load_dataset  # noqa: E402
from nnod_planner.learning.data.config import CollectConfig, cost_params, race_game, race_track  # noqa: E402
from nnod_planner.learning.expert import expert_policy  # noqa: E402
from nnod_planner.learning.networks import features, std_floor  # noqa: E402
from nnod_planner.learning.train import split_episodes  # noqa: E402
from nnod_planner.planner_step import game_policy  # noqa: E402
from nnod_planner.racing_game import RacingGame  # noqa: E402
from nnod_planner.scenario import draw_scenario  # noqa: E402
from race_sim.runner import Policy, run_race  # noqa: E402
from race_sim.vehicle import VehicleParams  # noqa: E402

SIG = np.array([1.0, 0.02])  # E2E-BC's sigma_u (m/s^2, rad)
UP_SCALE = np.array([2.0, 0.05])  # scale of the previous-control input
OFFSET = 3_000_000
VP = VehicleParams()
LO, HI = np.array([VP.a_min, -VP.delta_max]), np.array([VP.a_max, VP.delta_max])


class Clone(nn.Module):
    @nn.compact
    def __call__(self, x):
        for _ in range(5):
            x = nn.relu(nn.Dense(256)(x))
        o = nn.Dense(2, kernel_init=nn.initializers.normal(1e-2))(x)
        return 0.5 * (HI + LO) + 0.5 * (HI - LO) * jnp.tanh(o)


class Info(NamedTuple):
    fallback: jax.Array
    u: jax.Array


def make_inputs(track, mu, sd):
    def inputs(q, u_prev):  # q [N, 4], u_prev [2] -> [F + 2]
        return jnp.concatenate([(features(track, q, True) - mu) / sd, u_prev / UP_SCALE])
    return inputs


def clone_policy(mu, sd, params=None):
    """Car 0; memory = its previous applied control [2]; params traced unless closed over."""
    mod = Clone()

    def init(_, q0, track):
        return jnp.zeros(2, q0.dtype)

    def act(p, mem, state, track):
        P = params if params is not None else p
        qs = jnp.where(jnp.isfinite(state.q), state.q, 0.0)
        u = mod.apply({"params": P}, make_inputs(track, mu, sd)(qs, mem))
        u = jnp.clip(jnp.where(jnp.isfinite(u), u, jnp.array([VP.a_min, 0.0])), LO, HI).astype(qs.dtype)
        return u, u, Info(jnp.zeros((), bool), u)

    return Policy(init, act)


def shadow(policy, expert):
    def init(params, q0, track):
        return policy.init(params[0], q0, track), expert.init(params[1], q0, track)

    def act(params, mem, state, track):
        u, m_p, _ = policy.act(params[0], mem[0], state, track)
        u_e, m_e, _ = expert.act(params[1], mem[1], state, track)
        return u, (m_p, m_e), (u, u_e)

    return Policy(init, act)


def fit(X, Y, Xva, Yva, seed=0, epochs=30, patience=5):
    mod = Clone()
    params = mod.init(jax.random.PRNGKey(seed), X[:1])["params"]
    tx = optax.adamw(1e-3, weight_decay=1e-4)
    opt = tx.init(params)
    sig = jnp.asarray(SIG)

    def loss(p, x, y):
        return 0.5 * jnp.mean(jnp.sum(((mod.apply({"params": p}, x) - y) / sig) ** 2, -1)) / 2

    @jax.jit
    def step(p, o, x, y):
        v, g = jax.value_and_grad(loss)(p, x, y)
        upd, o = tx.update(g, o, p)
        return optax.apply_updates(p, upd), o, v

    val = jax.jit(loss)
    rng = np.random.default_rng(seed)
    best, best_v, bad, hist = params, float(val(params, Xva, Yva)), 0, []
    for ep in range(1, epochs + 1):
        perm = rng.permutation(len(X))
        for k in range(0, len(perm) - 255, 256):
            b = perm[k:k + 256]
            params, opt, _ = step(params, opt, X[b], Y[b])
        v = float(val(params, Xva, Yva))
        hist.append(v)
        print(f"  epoch {ep}: val {v:.4f}", flush=True)
        if v < best_v:
            best, best_v, bad = params, v, 0
        else:
            bad += 1
            if bad >= patience:
                break
    return jax.device_get(best), best_v, hist


def expert_rows(track, episodes, ids, inputs):
    X, Y = [], []
    for i in ids:
        q = jnp.asarray(episodes[i].x[:-1].reshape(-1, 2, 4))
        u = episodes[i].u[:, 0]
        up = np.concatenate([np.zeros((1, 2)), u[:-1]])
        ok = np.isfinite(u).all(1) & np.isfinite(up).all(1) & np.isfinite(np.asarray(q)).all((1, 2))
        x = jax.vmap(inputs)(q, jnp.asarray(np.nan_to_num(up)))
        X.append(np.asarray(x)[ok]), Y.append(u[ok])
    return np.concatenate(X), np.concatenate(Y)


def norm_stats(track, episodes, ids):
    F = np.concatenate([np.asarray(jax.vmap(lambda q: features(track, q, True))(
        jnp.asarray(np.nan_to_num(episodes[i].x[:-1].reshape(-1, 2, 4))))) for i in ids])
    return F.mean(0), np.maximum(F.std(0), std_floor(2, True))


def main_fit(rounds, races, out):
    out.mkdir(parents=True, exist_ok=True)
    data = pathlib.Path("bags/expert")
    manifest, episodes = load_dataset(data)
    ccfg = CollectConfig.from_json(manifest["config"])
    track = race_track(ccfg.track)
    tr, va = split_episodes(len(episodes), 0.2, 0)
    mu, sd = norm_stats(track, episodes, tr)
    np.savez(out / "norm.npz", mu=mu, sd=sd)
    inputs = make_inputs(track, jnp.asarray(mu), jnp.asarray(sd))
    X, Y = expert_rows(track, episodes, tr, inputs)
    Xva, Yva = expert_rows(track, episodes, va, inputs)
    print(f"round 0: {len(X)} training ticks, {len(Xva)} validation ticks", flush=True)
    log = []
    game, cost = race_game(ccfg), cost_params(ccfg)
    ego = shadow(clone_policy(jnp.asarray(mu), jnp.asarray(sd)), expert_policy(game, cost, ccfg.expert))
    rival = game_policy(game, 1, None, cost)

    @jax.jit
    def run(P, q0, th):
        def one(q, t):
            res = run_race(track, q, (ego, rival), ccfg.steps, params=((P, t), t))
            return res.q, res.info[0][0], res.info[0][1], res.outcome.safe
        return jax.vmap(one)(q0, th)

    for r in range(rounds + 1):
        if r > 0:
            f = out / f"round{r}.npz"
            if not f.is_file():
                keys = jnp.stack([jax.random.fold_in(jax.random.PRNGKey(0), OFFSET + 1000 * r + i) for i in range(races)])
                sc = jax.vmap(lambda k: draw_scenario(k, track, 2, ccfg.block_range))(keys)
                Qs, Ucs, Ues, safe = [], [], [], []
                t0 = time.perf_counter()
                for i in range(0, races, 10):
                    Q, Uc, Ue, s = map(np.asarray, run(params, sc["q0"][i:i + 10], sc["theta_r"][i:i + 10]))
                    Qs.append(Q), Ucs.append(Uc), Ues.append(Ue), safe.append(s)
                    print(f"round {r}: races {i + 10}/{races} ({time.perf_counter() - t0:.0f} s)", flush=True)
                np.savez(f.with_name(f.name + ".tmp.npz"), Q=np.concatenate(Qs), Uc=np.concatenate(Ucs),
                         Ue=np.concatenate(Ues), safe=np.concatenate(safe))
                f.with_name(f.name + ".tmp.npz").replace(f)
            z = np.load(f)
            Q, Uc, Ue = z["Q"][:, :-1], z["Uc"], z["Ue"]
            up = np.concatenate([np.zeros_like(Uc[:, :1]), Uc[:, :-1]], 1)
            ok = np.isfinite(Q).all((2, 3)) & np.isfinite(Ue).all(2) & np.isfinite(up).all(2)
            x = np.asarray(jax.jit(jax.vmap(inputs))(jnp.asarray(Q[ok]), jnp.asarray(up[ok])))
            X, Y = np.concatenate([X, x]), np.concatenate([Y, Ue[ok]])
            log.append(dict(round=r, clone_safe_in_dagger_races=int(z["safe"].sum()), races=int(len(z["safe"]))))
        params, best_v, hist = fit(jnp.asarray(X), jnp.asarray(Y), jnp.asarray(Xva), jnp.asarray(Yva))
        (out / f"r{r}.msgpack").write_bytes(serialization.to_bytes(params))
        log.append(dict(round=r, train_ticks=int(len(X)), best_val=best_v, epochs=len(hist)))
        print(log[-1], flush=True)
        (out / "log.json").write_text(json.dumps(log, indent=1))


def main_eval(base, rnd, out):
    rep = json.loads(pathlib.Path(base).read_text())
    c = rep["config"]
    track = race_track(c["track"])
    z = np.load(out / "norm.npz")
    mu, sd = jnp.asarray(z["mu"]), jnp.asarray(z["sd"])
    tmpl = Clone().init(jax.random.PRNGKey(0), jnp.zeros(z["mu"].shape[0] + 2))["params"]
    params = serialization.from_bytes(tmpl, (out / f"r{rnd}.msgpack").read_bytes())
    params = jax.tree_util.tree_map(lambda a: jnp.asarray(a, jnp.result_type(float)), params)
    cost = CostParams(v_scale=jnp.array([c["ego_speed"], c["rival_speed"]]))
    game = RacingGame(n_cars=2, horizon=c["horizon"], dt=c["plan_dt"], stall_stop=SCENARIO_STALL_STOP)
    rival = game_policy(game, 1, None, cost)
    q0s, thetas, blocks = draw_trials(c["seed"], c["trials"], track, c["setting"])
    q0s = q0s.astype(jnp.result_type(float))
    res, timing = evaluate((clone_policy(mu, sd, params), rival), track, q0s, thetas.astype(q0s.dtype),
                           c["steps"], c["batch"], desc=f"prev_u r{rnd}")
    met = race_metrics(res, seed=c["seed"])
    rep["methods"]["prev_u"] = {"label": f"E2E-BC + previous control, DAgger round {rnd} (e2e_prev_u.py)",
                                "metrics": met, "timing": timing,
                                "trials": [{"trial": i, "block_weight": float(blocks[i]),
                                            **{k: (v[i].item() if hasattr(v[i], "item") else v[i]) for k, v in res.items()}}
                                           for i in range(c["trials"])]}
    path = out / f"eval_r{rnd}.json"
    path.write_text(json.dumps(rep, indent=1))
    print(f"prev_u r{rnd}: SR {met['SR']:.2f}, OR {met['OR']:.2f}, collided {met['n_collided']}, off {met['n_off_track']}; wrote {path}", flush=True)


if __name__ == "__main__":
    if sys.argv[1] == "fit":
        main_fit(int(sys.argv[2]) if len(sys.argv) > 2 else 2, int(sys.argv[3]) if len(sys.argv) > 3 else 40,
                 pathlib.Path(sys.argv[4] if len(sys.argv) > 4 else "runs/prev_u"))
    else:
        main_eval(sys.argv[2], int(sys.argv[3]), pathlib.Path(sys.argv[4] if len(sys.argv) > 4 else "runs/prev_u"))

"""Does the inverse-game loss prefer the expert's true weights? (2026-12-19)

Expert races of the training dataset (bags/expert: CollectConfig seed 0, 20 s; re-simulated,
so the expert's chosen game theta [S, N, K] per tick is known), cut into the training's
windows (10 observed ticks, horizon 21, stride 10). Every window's inverse-game NLL (the
training loss: forward solve, LQ rebuild, feedback rollout, masked Gaussian; planner solver
settings as nnod-train) is computed with fixed weights theta [N, K] from several sources:
  true        the expert's game at the window's first tick (ego option, the rival's true row)
  mlp         the shipped MLP-IG's theta = h(x_0)
  prior       the untrained models' weights (networks.prior_weights)
  true_ego+mlp_rival, mlp_ego+true_rival, zero_ego+true_rival   attributions
Writes weight_nll.json; the table in weight_nll.txt.

  .venv/bin/python docs/results/experiments/weight_nll.py [RACES [WINDOW]]
"""
import json
import pathlib
import sys

from race_sim.jax_setup import configure

configure()
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from nnod_planner.learning.data.config import CollectConfig, cost_params  # noqa: E402
from nnod_planner.learning.data.races import simulate  # noqa: E402
from nnod_planner.learning.inverse_game import (Sigma, Window, _filled, forward_solve, game_for,  # noqa: E402
                                                lq_policy_rollout, masked_gaussian)
from nnod_planner.learning.learned_policy import load_model  # noqa: E402
from nnod_planner.learning.networks import prior_weights  # noqa: E402
from race_sim import track as trk  # noqa: E402

HERE = pathlib.Path(__file__).parent
W, H, STRIDE = 10, 21, 10  # nnod-train's window, horizon, stride (argv 2 overrides the window)


def windows(sim, W=W):
    q, u = sim["q"], sim["u"]  # [S+1, N, 4], [S, N, 2]
    S = u.shape[0]
    out = []
    for k in range(0, S - W + 1, STRIDE):
        x = np.zeros((H + 1, 8)); mx = np.zeros((H + 1, 8), bool)
        uu = np.zeros((H, 2, 2)); mu = np.zeros((H, 2, 2), bool)
        x[:W + 1] = q[k:k + W + 1].reshape(W + 1, 8); mx[:W + 1] = True
        uu[:W] = u[k:k + W]; mu[:W] = True
        out.append((k, x, mx, uu, mu))
    return out


def main():
    races = int(sys.argv[1]) if len(sys.argv) > 1 else 6
    win = int(sys.argv[2]) if len(sys.argv) > 2 else W
    suffix = "" if win == W else f"_w{win}"
    cfg = CollectConfig(duration=20.0)
    track = trk.load_track(cfg.track)
    cost = cost_params(cfg)
    game = game_for("mlp_ig", 2, H, 15, 5e-3)
    sigma = Sigma()
    pm, parm, _ = load_model("mlp_ig")

    @jax.jit
    def nll(theta, x, mx, uu, mu):
        def one(th, x, mx, uu, mu):
            w = Window(x, mx, uu, mu)
            Qf, U0 = _filled(game, track, w)
            sol = forward_solve(game, track, cost, Qf[0], th, None, U0)
            Qp, Up = lq_policy_rollout(game, track, cost, sol, Qf[0], th, None)
            sse, n = masked_gaussian(Qp, Up, w, sigma)
            return sse / n
        return jax.vmap(one)(theta, x, mx, uu, mu)

    mlp_theta = jax.jit(jax.vmap(lambda q: pm.theta(parm, track, q)))
    rows, opts = {}, []
    for r in range(races):
        sim = simulate(cfg, 0, r)
        ws = windows(sim, win)
        k = np.array([w[0] for w in ws])
        x, mx, uu, mu = (jnp.asarray(np.stack([w[i] for w in ws])) for i in range(1, 5))
        true = np.asarray(sim["theta"][k])
        mlp = np.asarray(mlp_theta(jnp.asarray(sim["q"][k])))
        prior = np.broadcast_to(prior_weights(2), true.shape)
        mix = lambda ego, riv: np.concatenate([ego[:, :1], riv[:, 1:]], 1)
        cands = {"true": true, "mlp": mlp, "prior": prior, "true_ego+mlp_rival": mix(true, mlp),
                 "mlp_ego+true_rival": mix(mlp, true), "zero_ego+true_rival": mix(np.zeros_like(true), true)}
        for name, th in cands.items():
            rows.setdefault(name, []).extend(np.asarray(nll(jnp.asarray(th), x, mx, uu, mu)).tolist())
        opts.extend(sim["option"][k].tolist())
        print(f"race {r}: " + " ".join(f"{n} {np.mean(v[-len(k):]):.3f}" for n, v in rows.items()), flush=True)
    opts = np.array(opts)
    lines = [f"{races} expert races (dataset seed 0), {len(opts)} windows of {win} observed ticks; mean NLL per observed entry (training loss)"]
    for sel_name, sel in (("all", np.ones_like(opts, bool)), ("lane option", (opts == 1) | (opts == 2)),
                          ("race option", opts == 0), ("follow option", opts == 3)):
        if sel.any():
            lines.append(f"  {sel_name:12s} n={sel.sum():3d} " + "  ".join(
                f"{n} {np.mean(np.array(v)[sel]):.3f}" for n, v in rows.items()))
    best = {n: float(np.mean(np.array(v) <= np.array(rows["true"]) + 1e-12)) for n, v in rows.items()}
    lines.append("  share of windows where a source's NLL <= true's: " + "  ".join(f"{n} {b:.2f}" for n, b in best.items()))
    print("\n".join(lines))
    (HERE / f"weight_nll{suffix}.json").write_text(json.dumps({"rows": rows, "options": opts.tolist()}))
    (HERE / f"weight_nll{suffix}.txt").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()

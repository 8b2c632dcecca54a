"""Does the inverse game's training gradient point the way its loss falls, in the rival's block
weight? (stop 40)

block_profile.py found that the loss falls as the block rises from the learners' ~0.3 to ~5-10,
yet training leaves it near 0. This compares, on the same windows (the first RACES races, all
windows; training's solver: 15 iterations, tol 5e-3, restarts 1), the training gradient d loss /
d block (the forward solve under stop_gradient, the LQ rebuild differentiated: inverse_game.py)
with the central finite difference of the loss with the game re-solved at block +- H. The other
weights: the expert's recorded ego row and the true rival lanes ("recorded"), or the shipped
MLP-IG's theta(x_0) ("mlp_ig").

  .venv/bin/python docs/results/experiments/block_profile/grad_check.py [RACES] [recorded|mlp_ig] [RESTARTS] [SLOT]

SLOT "car,option" (default 1,0: the rival's block). For an ego lane slot (0,2 inside, 0,3
outside) only the windows that start on the expert's matching lane option are scored (there
the recorded weight is 3), and the weight is varied over LANE_VALUES instead.
"""
import json
import pathlib
import sys

from race_sim.jax_setup import configure

configure()
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(pathlib.Path(__file__).parent))
from block_profile import recorded_weights  # noqa: E402
from nnod_planner.learning.data.bags import load_dataset  # noqa: E402
from nnod_planner.learning.data.config import CollectConfig, cost_params  # noqa: E402
from nnod_planner.learning.data.windows import make_windows, pad_windows, ticks_per_step  # noqa: E402
from nnod_planner.learning.inverse_game import (Sigma, Window, _filled, forward_solve, game_for,  # noqa: E402
                                                lq_policy_rollout, masked_gaussian)
from nnod_planner.learning.learned_policy import load_model  # noqa: E402
from race_sim.track import load_track  # noqa: E402

HERE = pathlib.Path(__file__).parent
BLOCKS = (0.5, 2.0, 5.0, 10.0, 15.0, 20.0)
LANE_VALUES = (0.25, 0.5, 1.0, 2.0, 3.0, 4.0)


def main():
    n_races = int(sys.argv[1]) if len(sys.argv) > 1 else 30
    weights = sys.argv[2] if len(sys.argv) > 2 else "recorded"
    restarts = int(sys.argv[3]) if len(sys.argv) > 3 else 1
    car, opt = (int(v) for v in (sys.argv[4] if len(sys.argv) > 4 else "1,0").split(","))
    values, H = (BLOCKS, 0.5) if (car, opt) == (1, 0) else (LANE_VALUES, 0.1)
    data = pathlib.Path("bags/expert")
    manifest, episodes = load_dataset(data)
    ccfg = CollectConfig.from_json(manifest["config"])
    track, cost = load_track(ccfg.track), cost_params(ccfg)
    game = game_for("mlp_ig", 2, 21, 15, 5e-3, ccfg.plan_dt)
    sigma = Sigma()
    races = sorted(manifest["races"].values(), key=lambda r: r["index"])[:n_races]
    w = pad_windows(make_windows(episodes, 10, 10, list(range(n_races)), ticks_per_step(ccfg.plan_dt)), 21)
    S = episodes[0].u.shape[0]
    if weights == "recorded":
        th = {i: recorded_weights(data / r["bag"], S) for i, r in enumerate(races)}
        base = np.stack([th[e][s] for e, s in zip(w.episode, w.start)])
    else:
        pred, par, _ = load_model(weights, None)
        base = np.asarray(jax.jit(jax.vmap(lambda q: pred.theta(par, track, q)))(jnp.asarray(w.x[:, 0].reshape(-1, 2, 4))))
    if (car, opt) != (1, 0):  # windows on the expert's matching lane option
        th = {i: recorded_weights(data / r["bag"], S) for i, r in enumerate(races)}
        rec = np.stack([th[e][s] for e, s in zip(w.episode, w.start)])
        sel = np.flatnonzero(rec[:, car, opt] > 0)
        w, base = w.take(sel), base[sel]
    wj = Window(*(jnp.asarray(a) for a in (w.x, w.mask_x, w.u, w.mask_u)))
    base = jnp.asarray(base)

    def window_terms(win, th0, b, b_solve):
        """(sse, n) of one window: the forward solve at block b_solve (gradient stopped), the LQ
        rebuild and rollout at block b (differentiable)."""
        Qf, U0 = _filled(game, track, win)
        sol = forward_solve(game, track, cost, Qf[0], th0.at[car, opt].set(b_solve), None, U0, restarts)
        Qp, Up = lq_policy_rollout(game, track, cost, sol, Qf[0], th0.at[car, opt].set(b), None)
        return masked_gaussian(Qp, Up, win, sigma)

    def loss(b, b_solve):
        s, n = jax.vmap(window_terms, in_axes=(0, 0, None, None))(wj, base, b, b_solve)
        return jnp.sum(s) / jnp.sum(n)

    value_grad = jax.jit(lambda b: jax.value_and_grad(loss)(b, jax.lax.stop_gradient(b)))
    value = jax.jit(lambda b: loss(b, b))
    rows = []
    lines = [f"d loss / d weight ({car}, {opt}), {len(w)} windows of the first {n_races} races, other weights {weights}, "
             f"forward solve restarts {restarts}; finite difference +-{H}",
             "weight  loss     training grad   finite diff   sign agrees"]
    for b in values:
        v, g = value_grad(jnp.float64(b))
        fd = (float(value(jnp.float64(b + H))) - float(value(jnp.float64(b - H)))) / (2 * H)
        rows.append(dict(block=b, loss=float(v), grad=float(g), fd=fd))
        lines.append(f"{b:5.1f}  {float(v):.4f}   {float(g):+.5f}       {fd:+.5f}      {np.sign(g) == np.sign(fd)}")
        print(lines[-1], flush=True)
    print("\n".join(lines))
    tag = f"{weights}_r{restarts}" + ("" if (car, opt) == (1, 0) else f"_slot{car}{opt}")
    (HERE / f"grad_check_{tag}.json").write_text(json.dumps(rows))
    (HERE / f"grad_check_{tag}.txt").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()

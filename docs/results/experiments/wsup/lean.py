"""How far the models' ego rows lean to the expert's options (RULE.txt, descriptive): along the 20
validation races of bags/expert (nnod-train's split, seed 0), the mean predicted ego weights on the
ticks of each recorded option (MLP-IG: h(x_k); Neural NOD: the bounded map of its opinions carried
through the race, `opinion_unroll`), and how often the nearest option is the recorded one.

  .venv/bin/python docs/results/experiments/wsup/lean.py NAME=KIND:DIR ...
"""
import sys

from race_sim.jax_setup import configure

configure()
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from nnod_planner.costs import opinion_weights  # noqa: E402
from nnod_planner.learning.data.bags import load_dataset  # noqa: E402
from nnod_planner.learning.data.windows import filled_races  # noqa: E402
from nnod_planner.learning.expert import EXPERT_OPTIONS  # noqa: E402
from nnod_planner.learning.inverse_game import game_for  # noqa: E402
from nnod_planner.learning.learned_policy import load_model, opinion_unroll  # noqa: E402
from nnod_planner.learning.train import split_episodes  # noqa: E402
from race_sim.track import load_track  # noqa: E402

W = np.array([w for _, w in EXPERT_OPTIONS])
NAMES = [n for n, _ in EXPERT_OPTIONS]


def main():
    manifest, eps = load_dataset("bags/expert")
    track = load_track(manifest["config"].get("track", "default"))
    _, va = split_episodes(len(eps), 0.2, 0)
    races = filled_races([eps[i] for i in va])  # [E, S+1, N, 4]
    rec = np.stack([eps[i].theta for i in va])[..., 0, :4]  # [E, S, 4]
    opt = np.argmin(((rec[..., None, :] - W) ** 2).sum(-1), -1)  # the recorded option per tick
    ok = np.isfinite(rec).all(-1)
    print("ticks per recorded option:", {n: int(((opt == c) & ok).sum()) for c, n in enumerate(NAMES)})
    for arg in sys.argv[1:]:
        name, spec = arg.split("=")
        kind, path = spec.split(":")
        pred, params, _ = load_model(kind, path)
        if kind == "neural_nod":
            game = game_for(kind, 2, 21)
            Z = jax.jit(jax.vmap(lambda Q: opinion_unroll(pred, game, params, track, Q)))(jnp.asarray(races))
            th = np.asarray(opinion_weights(Z))[:, :-1, 0, :4]
        else:
            f = jax.jit(jax.vmap(jax.vmap(lambda q: pred.theta(params, track, q))))
            th = np.asarray(f(jnp.asarray(races[:, :-1])))[..., 0, :4]
        snap = np.argmin(((th[..., None, :] - W) ** 2).sum(-1), -1)
        print(f"{name}: snapped = recorded on {np.mean(snap[ok] == opt[ok]):.3f} of ticks")
        for c, n in enumerate(NAMES):
            m = ok & (opt == c)
            print(f"  {n:17s} mean ego row {np.round(th[m].mean(0), 2)}  snapped to it {np.mean(snap[m] == c):.2f}")


if __name__ == "__main__":
    main()

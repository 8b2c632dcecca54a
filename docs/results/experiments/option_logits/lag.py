"""Does the carried opinion lag the expert's option? (README, W = 100 diagnostic.) Along the 20
validation races of bags/expert, the carried ego opinions Z (`opinion_unroll`) of a model and the
recorded inside-lane slot (on = weight > 1): the fraction of inside-on ticks whose opinion is on
(z > 0) when the opinion is read k ticks later (k = 0, 5, 10, 20, 30: 0-3 s), and the same for
the other option slots.

  .venv/bin/python docs/results/experiments/option_logits/lag.py DIR
"""
import sys

from race_sim.jax_setup import configure

configure()
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from nnod_planner.learning.data.bags import load_dataset  # noqa: E402
from nnod_planner.learning.data.windows import filled_races  # noqa: E402
from nnod_planner.learning.inverse_game import OPTION_ON, game_for  # noqa: E402
from nnod_planner.learning.learned_policy import load_model, opinion_unroll  # noqa: E402
from nnod_planner.learning.train import split_episodes  # noqa: E402
from race_sim.track import load_track  # noqa: E402

SLOTS = ("overtake", "follow", "inside", "outside")


def main():
    manifest, eps = load_dataset("bags/expert")
    track = load_track(manifest["config"].get("track", "default"))
    _, va = split_episodes(len(eps), 0.2, 0)
    races = filled_races([eps[i] for i in va])
    rec = np.stack([eps[i].theta for i in va])[..., 0, :4]  # [E, S, 4]
    ok = np.isfinite(rec).all(-1)
    pred, params, _ = load_model("neural_nod", sys.argv[1])
    game = game_for("neural_nod", 2, 21)
    Z = np.asarray(jax.jit(jax.vmap(lambda Q: opinion_unroll(pred, game, params, track, Q)))(jnp.asarray(races)))
    z = Z[:, :-1, 0, :4]  # [E, S, 4] the opinion carried into tick k
    S = z.shape[1]
    print(f"{sys.argv[1]}: on-ticks whose opinion is on, read k ticks later (0.1 s per tick)")
    for l, name in enumerate(SLOTS):
        on = ok & (rec[..., l] > OPTION_ON)
        row = []
        for k in (0, 5, 10, 20, 30):
            m = on[:, :S - k]
            row.append(f"k={k:2d}: {np.mean(z[:, k:, l][m] > 0):.2f}")
        print(f"  {name:9s} ({int(on.sum())} on-ticks)  " + "  ".join(row))


if __name__ == "__main__":
    main()

"""The inside opinion and the attention lam along the 20 validation races (README, W = 100 diagnostic).

  .venv/bin/python docs/results/experiments/option_logits/zq.py DIR ...
"""
import sys
from race_sim.jax_setup import configure
configure()
import jax, jax.numpy as jnp, numpy as np
from nnod_planner.learning.data.bags import load_dataset
from nnod_planner.learning.data.windows import filled_races
from nnod_planner.learning.inverse_game import game_for
from nnod_planner.learning.learned_policy import load_model, opinion_eta, opinion_unroll
from nnod_planner.learning.train import split_episodes

from race_sim.track import load_track
manifest, eps = load_dataset("bags/expert")
track = load_track(manifest["config"].get("track", "default"))
_, va = split_episodes(len(eps), 0.2, 0)
races = jnp.asarray(filled_races([eps[i] for i in va]))
rec = np.stack([eps[i].theta for i in va])[..., 0, :4]
for d in sys.argv[1:]:
    pred, params, _ = load_model("neural_nod", d)
    game = game_for("neural_nod", 2, 21)
    Z = np.asarray(jax.jit(jax.vmap(lambda Q: opinion_unroll(pred, game, params, track, Q)))(races))[:, :-1, 0, 2]
    eta = jax.jit(jax.vmap(jax.vmap(lambda q: opinion_eta(pred, params, track, q))))(races[:, :-1])
    lam = np.asarray(eta.lam)
    on = rec[..., 2] > 1
    print(d, "z_inside on inside ticks: quantiles", np.round(np.quantile(Z[on], [0.1, 0.25, 0.5, 0.75, 0.9]), 2),
          "| on race ticks", np.round(np.quantile(Z[~on & np.isfinite(rec[..., 2])], [0.1, 0.5, 0.9]), 2),
          "| lam quantiles", np.round(np.quantile(lam.reshape(-1), [0.1, 0.5, 0.9]), 2), lam.shape)

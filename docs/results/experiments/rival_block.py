"""Do the learners know how hard the rival blocks? (2026-12-21)

The id rival's block weight is drawn U[0, 30] per race (trials.draw_trials); the expert plans
with the true value. Along the expert's own races on the first N id trials (seed 0, 20 s;
teacher forcing: every learner sees the states the expert saw), compare the rival row's block
weight each learner predicts (Neural NOD: costs.opinion_weights of the carried z; MLP-IG:
theta = h(x)), averaged over the race's ticks, with the truth. Writes rival_block[_TAG].json
and rival_block[_TAG].txt (CHECKPOINT_DIR: one with neural_nod/ and mlp_ig/; default the shipped).

  .venv/bin/python docs/results/experiments/rival_block.py [N] [CHECKPOINT_DIR TAG [PLAN_DT]]

PLAN_DT (s): the plan step of the expert's and the rival's games (default 0.1, the step of the
committed 2026-12-21 results; the planners' default since is defaults.PLAN_DT = 0.2).
"""
import json
import pathlib
import sys

from race_sim.jax_setup import configure

configure()
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from nnod_planner.costs import CostParams, opinion_weights  # noqa: E402
from nnod_planner.evaluation.trials import draw_trials  # noqa: E402
from nnod_planner.learning.expert import expert_policy  # noqa: E402
from nnod_planner.learning.learned_policy import load_model, opinion_unroll, runtime_game  # noqa: E402
from nnod_planner.planner_step import game_policy  # noqa: E402
from nnod_planner.racing_game import RacingGame  # noqa: E402
from race_sim import track as trk  # noqa: E402
from race_sim.runner import run_race  # noqa: E402

HERE = pathlib.Path(__file__).parent
STEPS = 200


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    ck = sys.argv[2] if len(sys.argv) > 2 else None
    tag = f"_{sys.argv[3]}" if len(sys.argv) > 3 else ""
    track = trk.load_track("default")
    cost = CostParams(v_scale=jnp.array([0.7, 0.55]))
    game = RacingGame(n_cars=2, horizon=21, dt=float(sys.argv[4]) if len(sys.argv) > 4 else 0.1)
    rival = game_policy(game, 1, None, cost)
    q0s, thetas, blocks = draw_trials(0, n, track, "id", 2)
    q0s, thetas = q0s.astype(jnp.float64), thetas.astype(jnp.float64)
    expert = expert_policy(game, cost)
    Q = jax.jit(jax.vmap(lambda q0, th: run_race(track, q0, (expert, rival), STEPS, params=(th, th)).q))(q0s, thetas)
    pred_nn, par_nn, _ = load_model("neural_nod", None if ck is None else pathlib.Path(ck) / "neural_nod")
    pred_mlp, par_mlp, _ = load_model("mlp_ig", None if ck is None else pathlib.Path(ck) / "mlp_ig")
    g_nn = runtime_game(game, "neural_nod")
    W = {"neural_nod": np.asarray(jax.jit(jax.vmap(
             lambda q: opinion_weights(opinion_unroll(pred_nn, g_nn, par_nn, track, q))))(Q))[:, :-1],
         "mlp_ig": np.asarray(jax.jit(jax.vmap(jax.vmap(lambda q: pred_mlp.theta(par_mlp, track, q))))(Q[:, :-1]))}
    true = np.asarray(blocks)
    out = {"true_block": true.tolist()}
    lines = [f"rival block weight: truth U[0, 30] per race vs each learner's prediction along the expert's races "
             f"(first {n} id trials, seed 0, 20 s; race means over ticks; checkpoints {ck or 'shipped'})"]
    for k, w in W.items():
        b = w[:, :, 1, 0].mean(axis=1)  # [n]: the rival row's block (overtake-column) weight
        out[k] = {"block_mean": b.tolist(), "ego_row_mean": w[:, :, 0].mean(axis=(0, 1)).tolist()}
        r = float(np.corrcoef(b, true)[0, 1])
        lines.append(f"  {k:10s} predicted block {b.min():6.2f} .. {b.max():6.2f} (mean {b.mean():5.2f}), "
                     f"truth {true.min():5.2f} .. {true.max():5.2f} (mean {true.mean():5.2f}); correlation {r:+.2f}; "
                     f"ego row mean {np.round(out[k]['ego_row_mean'], 2).tolist()}")
    print("\n".join(lines))
    (HERE / f"rival_block{tag}.json").write_text(json.dumps(out))
    (HERE / f"rival_block{tag}.txt").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()

"""The weight clone's ego row with the inverse-game MLP-IG's rival row (stop 40, RULE_wclone.txt).

The weight clone (wclone.py) learns the expert's option weights but also a realistic rival block
(~12), and an ego that models the rival as a strong blocker passes less (../assumed_block.txt).
This races an ego whose game takes its own row from the clone and the rival's row from the
inverse-game MLP-IG (which models a weak blocker, ~0.3): does the expert's option weights added to
the inverse-game learner make it pass more? Registers the method "mix" and runs nnod-eval.

  .venv/bin/python docs/results/experiments/block_profile/mix.py CLONE_DIR IG_DIR -- NNOD_EVAL_ARGS...
"""
import sys
from typing import NamedTuple

from race_sim.jax_setup import configure

configure()

from nnod_planner.evaluation import eval as nnod_eval  # noqa: E402
from nnod_planner.evaluation import methods  # noqa: E402
from nnod_planner.learning.learned_policy import load_model, model_policy  # noqa: E402


def main():
    clone, ig = sys.argv[1], sys.argv[2]
    rest = sys.argv[sys.argv.index("--") + 1:]

    def mix(game, car, ctx):
        p_e, w_e, _ = load_model("mlp_ig", clone, plan_dt=game.dt)
        p_r, w_r, _ = load_model("mlp_ig", ig, plan_dt=game.dt)

        class Mix(NamedTuple):
            kind: str = "mlp_ig"
            n_cars: int = 2

            def theta(self, params, track, q):
                te, tr = p_e.theta(params[0], track, q), p_r.theta(params[1], track, q)
                return te.at[1:].set(tr[1:])

        return model_policy(Mix(), (w_e, w_r), game, car, ctx.cost)

    methods.METHODS["mix"] = mix
    return nnod_eval.main(rest)


if __name__ == "__main__":
    sys.exit(main())

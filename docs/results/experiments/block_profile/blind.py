"""The expert without its privileged knowledge of the rival (stop 40, RULE_wclone.txt).

expert_blind30: the expert's option search (expert.expert_policy) with the rival modelled by the
fixed-weight game's row (costs.default_weights: block 30, no lane preference).
expert_blind_ig: the same with the rival's row predicted at the current state by the
inverse-game MLP-IG of IG_DIR. Neither sees the rival's drawn weights. Registers both methods
and runs nnod-eval.

  .venv/bin/python docs/results/experiments/block_profile/blind.py IG_DIR -- NNOD_EVAL_ARGS...
"""
import sys

from race_sim.jax_setup import configure

configure()
import jax.numpy as jnp  # noqa: E402

from nnod_planner.costs import default_weights  # noqa: E402
from nnod_planner.defaults import SCENARIO_STALL_STOP  # noqa: E402
from nnod_planner.evaluation import eval as nnod_eval  # noqa: E402
from nnod_planner.evaluation import methods  # noqa: E402
from nnod_planner.learning.expert import expert_policy  # noqa: E402
from nnod_planner.learning.learned_policy import load_model  # noqa: E402
from race_sim.runner import Policy  # noqa: E402


def main():
    ig = sys.argv[1]
    rest = sys.argv[sys.argv.index("--") + 1:]

    def expert(game, ctx):
        return expert_policy(game._replace(stall_stop=SCENARIO_STALL_STOP), ctx.cost)

    def blind30(game, car, ctx):
        ex = expert(game, ctx)
        th = default_weights(ctx.n_cars)
        return Policy(lambda _, q0, track: ex.init(jnp.asarray(th, q0.dtype), q0, track),
                      lambda _, mem, state, track: ex.act(jnp.asarray(th, state.q.dtype), mem, state, track))

    def blind_ig(game, car, ctx):
        ex = expert(game, ctx)
        p_r, w_r, _ = load_model("mlp_ig", ig, plan_dt=game.dt)

        def act(_, mem, state, track):
            qs = jnp.where(jnp.isfinite(state.q), state.q, 0.0)
            return ex.act(p_r.theta(w_r, track, qs), mem, state, track)

        return Policy(lambda _, q0, track: ex.init(None, q0, track), act)

    methods.METHODS.update(expert_blind30=blind30, expert_blind_ig=blind_ig)
    return nnod_eval.main(rest)


if __name__ == "__main__":
    sys.exit(main())

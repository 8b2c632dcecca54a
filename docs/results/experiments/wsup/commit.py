"""The wsup egos that commit (RULE.txt): a learned game model whose ego row is snapped to the
nearest expert option (Euclidean over the 4 ego slots) and played as one fixed-weight game per
tick through the product's game_step (warm start, fallbacks, stall recovery). The rival row is
the model's own: MLP-IG's h(x), Neural NOD's bounded map of its carried opinions, which its NOD
advances one control period per tick (as training's carried opinions do; h_z0 after a cold
start or a fallback). Registers the methods and runs nnod-eval:

  .venv/bin/python docs/results/experiments/wsup/commit.py NN_DIR IG_DIR -- NNOD_EVAL_ARGS...
  methods: nn_commit (NN_DIR's neural_nod), ig_commit (IG_DIR's mlp_ig)
"""
import sys

from race_sim.jax_setup import configure

configure()
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from nnod_planner import nod as nodm  # noqa: E402
from nnod_planner.costs import CostParams, opinion_weights, option_mask  # noqa: E402
from nnod_planner.evaluation import eval as nnod_eval  # noqa: E402
from nnod_planner.evaluation import methods  # noqa: E402
from nnod_planner.learning.expert import ExpertConfig  # noqa: E402
from nnod_planner.learning.learned_policy import initial_memory, load_model, opinion_eta  # noqa: E402
from nnod_planner.planner_step import StepArgs, command, game_step  # noqa: E402
from race_sim.runner import Policy  # noqa: E402
from race_sim.timing import DT  # noqa: E402


def committed_policy(pred, params, game, cost, cfg=ExpertConfig()):
    """Car 0 driven by `pred` with its ego row snapped to the nearest option of cfg; memory
    (planner Memory, z [N, K] carried opinions (Neural NOD; zeros for MLP-IG))."""
    g = game._replace(opinion="fixed", weight_map="identity")
    W = jnp.asarray([w for _, w in cfg.options])
    mask = jnp.asarray(option_mask(g.n_cars))
    nn = pred.kind == "neural_nod"

    def init(_, q0, track):
        return initial_memory(g, q0.dtype), jnp.zeros(mask.shape, q0.dtype)

    def act(_, mem, state, track):
        inner, z = mem
        q = state.q
        dt = q.dtype
        p = jax.tree_util.tree_map(lambda a: a.astype(dt), params)
        qs = jnp.where(jnp.isfinite(q), q, 0.0)
        if nn:
            z = jnp.where(inner.cold, pred.z0(p, track, qs), z)
            th = opinion_weights(z)
        else:
            th = pred.theta(p, track, qs)
        k = jnp.argmin(jnp.sum((W.astype(dt) - th[0, :4][None]) ** 2, -1))
        th = jnp.where(mask, th.at[0, :4].set(W[k].astype(dt)), 0.0)
        args = StepArgs(jnp.asarray(0), jax.tree_util.tree_map(lambda a: jnp.asarray(a, dt), cost), None, th,
                        jnp.asarray(2.0, dt))
        u, inner, info = game_step(g, track, args, inner._replace(z=th), q, 0.0)
        if nn:
            zn = nodm.nod_step(z, opinion_eta(pred, p, track, qs), option_mask(g.n_cars), DT, g.nod_method)
            z = jnp.where(inner.cold, pred.z0(p, track, qs), jnp.where(mask & jnp.isfinite(zn), zn, z))
        return command(u, info), (inner, z), info._replace(z=th)

    return Policy(init, act)


def main():
    nn_dir, ig_dir = sys.argv[1], sys.argv[2]
    rest = sys.argv[sys.argv.index("--") + 1:]

    def make(kind, path):
        def build(game, car, ctx):
            if car != 0:
                raise methods.MethodUnavailable("drives the ego only")
            pred, params, _ = load_model(kind, path, plan_dt=game.dt)
            return committed_policy(pred, params, game, ctx.cost or CostParams())
        return build

    methods.METHODS.update(nn_commit=make("neural_nod", nn_dir), ig_commit=make("mlp_ig", ig_dir))
    return nnod_eval.main(rest)


if __name__ == "__main__":
    sys.exit(main())

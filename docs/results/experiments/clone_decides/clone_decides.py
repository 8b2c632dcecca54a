"""The option search with the weight clone's decision (RULE.txt): every tick the expert's 4
warm-started option games are solved (the rival's row from the inverse-game MLP-IG of IG_DIR), and
the option played is the one whose ego weights are nearest to the weight clone's (CLONE_DIR)
predicted ego row. clone_snapped: one warm-started game per tick with that option's weights.
ig_snapped: the same with IG_DIR's own
ego row. Registers the methods and runs nnod-eval.

  .venv/bin/python docs/results/experiments/clone_decides/clone_decides.py IG_DIR CLONE_DIR -- NNOD_EVAL_ARGS...
"""
import sys

from race_sim.jax_setup import configure

configure()
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from nnod_planner.costs import option_mask  # noqa: E402
from nnod_planner.defaults import SCENARIO_STALL_STOP  # noqa: E402
from nnod_planner.evaluation import eval as nnod_eval  # noqa: E402
from nnod_planner.evaluation import methods  # noqa: E402
from nnod_planner.ilq_game import shift_controls  # noqa: E402
from nnod_planner.learning.expert import ExpertConfig, ExpertInfo  # noqa: E402
from nnod_planner.learning.learned_policy import load_model  # noqa: E402
from nnod_planner.planner_step import safe_first_control  # noqa: E402
from race_sim.runner import Policy  # noqa: E402
from race_sim.timing import DT  # noqa: E402


def clone_decides_policy(game, cost, rival_model, ego_model, cfg=ExpertConfig()):
    """expert.expert_policy's solves and control, its choice replaced by the option nearest to
    ego_model(track, q) [4]; memory (U [C, T, N, 2],)."""
    game = game._replace(opinion="fixed")
    C = len(cfg.options)
    mask = option_mask(game.n_cars)
    W = jnp.asarray([w for _, w in cfg.options])

    def init(_, q0, track):
        U = game.initial_controls(track, q0)
        return (jnp.broadcast_to(U, (C,) + U.shape),)

    def act(_, mem, state, track):
        (U,) = mem
        q = state.q
        qs = jnp.where(jnp.isfinite(q), q, 0.0)
        thetas = jnp.where(mask, cfg.thetas(rival_model(track, qs).astype(q.dtype)), 0.0)
        sols = jax.vmap(lambda th, U0: game.solve(track, q, th, U0, cost))(thetas, U)
        ok = jax.vmap(lambda X, Uc: jnp.all(jnp.isfinite(X)) & jnp.all(jnp.isfinite(Uc)))(sols.X, sols.U)
        d = jnp.sum((W.astype(q.dtype) - ego_model(track, qs).astype(q.dtype)[None]) ** 2, -1)
        new = jnp.argmin(jnp.where(ok, d, jnp.inf))
        sol = jax.tree_util.tree_map(lambda x: x[new], sols)
        u, fb = safe_first_control(game, track, q, sol, 0)
        cold = game.initial_controls(track, qs)
        U_next = jnp.where(ok[:, None, None, None], jax.vmap(lambda Uc: shift_controls(Uc, DT / game.dt))(sols.U),
                           cold[None])
        qp, _ = game.unpack(sol.X)
        zc = jnp.zeros((C,), q.dtype)
        info = ExpertInfo(new, thetas[new], zc, zc > 0, fb, sol.iterations, jnp.moveaxis(qp, 1, 0))
        return u, (U_next,), info

    return Policy(init, act)


def clone_snapped_policy(game, cost, rival_model, ego_model, cfg=ExpertConfig()):
    """One game per tick, warm-started from its own previous plan, with the weights of the option
    nearest to ego_model(track, q) [4] (the rival's row from rival_model); memory U [T, N, 2]."""
    game = game._replace(opinion="fixed")
    mask = option_mask(game.n_cars)
    W = jnp.asarray([w for _, w in cfg.options])

    def init(_, q0, track):
        return game.initial_controls(track, q0)

    def act(_, U, state, track):
        q = state.q
        qs = jnp.where(jnp.isfinite(q), q, 0.0)
        thetas = jnp.where(mask, cfg.thetas(rival_model(track, qs).astype(q.dtype)), 0.0)
        k = jnp.argmin(jnp.sum((W.astype(q.dtype) - ego_model(track, qs).astype(q.dtype)[None]) ** 2, -1))
        sol = game.solve(track, q, thetas[k], U, cost)
        u, fb = safe_first_control(game, track, q, sol, 0)
        ok = jnp.all(jnp.isfinite(sol.X)) & jnp.all(jnp.isfinite(sol.U))
        U_next = jnp.where(ok, shift_controls(sol.U, DT / game.dt), game.initial_controls(track, qs))
        qp, _ = game.unpack(sol.X)
        z1 = jnp.zeros((1,), q.dtype)
        return u, U_next, ExpertInfo(k, thetas[k], z1, z1 > 0, fb, sol.iterations, jnp.moveaxis(qp, 1, 0))

    return Policy(init, act)


def main():
    ig, clone = sys.argv[1], sys.argv[2]
    rest = sys.argv[sys.argv.index("--") + 1:]

    def clone_decides(game, car, ctx):
        p_r, w_r, _ = load_model("mlp_ig", ig, plan_dt=game.dt)
        p_c, w_c, _ = load_model("mlp_ig", clone, plan_dt=game.dt)
        return clone_decides_policy(game._replace(stall_stop=SCENARIO_STALL_STOP), ctx.cost,
                                    lambda track, q: p_r.theta(w_r, track, q),
                                    lambda track, q: p_c.theta(w_c, track, q)[0, :4])

    def clone_snapped(game, car, ctx):
        p_r, w_r, _ = load_model("mlp_ig", ig, plan_dt=game.dt)
        p_c, w_c, _ = load_model("mlp_ig", clone, plan_dt=game.dt)
        return clone_snapped_policy(game, ctx.cost, lambda track, q: p_r.theta(w_r, track, q),
                                    lambda track, q: p_c.theta(w_c, track, q)[0, :4])

    def ig_snapped(game, car, ctx):  # the inverse-game MLP-IG's own ego row, snapped
        p_r, w_r, _ = load_model("mlp_ig", ig, plan_dt=game.dt)
        return clone_snapped_policy(game, ctx.cost, lambda track, q: p_r.theta(w_r, track, q),
                                    lambda track, q: p_r.theta(w_r, track, q)[0, :4])

    methods.METHODS.update(clone_decides=clone_decides, clone_snapped=clone_snapped, ig_snapped=ig_snapped)
    return nnod_eval.main(rest)


if __name__ == "__main__":
    sys.exit(main())

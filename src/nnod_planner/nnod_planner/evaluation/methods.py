"""The methods nnod-eval races (METHODS: name -> `(game, car, ctx) -> Policy`, each listed in
nnod-eval's docstring, evaluation/eval.py) and what a method may read (EvalContext).

Trained methods read their checkpoint from <checkpoint_dir or the shipped models>/<subdir>/<kind>/
and raise MethodUnavailable without a usable one; PRIVILEGED methods (the expert) see the
rival's true weights.
"""
from __future__ import annotations
# JAX and the core are imported inside the functions that use them: nnod-eval's main() sets
# JAX's precision and cache (race_sim.jax_setup.configure) before the first JAX import.

import functools
import pathlib
from typing import Callable, NamedTuple

from ..defaults import RIVAL_BLOCK, SCENARIO_STALL_STOP

EGO_OVERTAKE_WEIGHT = 2.0
NOMINAL_BLOCK = RIVAL_BLOCK  # the ego's model of the rival's block weight
CHECKPOINT_HINT = "needs a trained checkpoint (nnod-train, docs/LEARNING.md)"
BC_RIVAL_FOLDER = "bc_rival"  # the bc_rival setting's rival: an e2e_bc checkpoint selected as a rival


class MethodUnavailable(RuntimeError):
    """A method or setting cannot run here (e.g. it needs a trained checkpoint)."""


class EvalContext(NamedTuple):
    """What a method builder may read."""

    n_cars: int = 2
    cost: object = None  # CostParams
    checkpoint_dir: str | None = None
    subdir: str = ""  # checkpoint sub-folder (e.g. "noisy" for the noisy_data setting)


# ----------------------------------------------------------------------------------------
# Policies.
# ----------------------------------------------------------------------------------------


def ego_weights(n_cars: int):
    """The ego's weights theta [N, K]: default weights, overtake 2 (rivals modelled blocking 30)."""
    from ..costs import default_weights

    theta = default_weights(n_cars, NOMINAL_BLOCK)
    theta[0, 0] = EGO_OVERTAKE_WEIGHT
    return theta


def method_checkpoint(kind: str, ctx: EvalContext) -> pathlib.Path:
    """The checkpoint folder of a trained `kind`; MethodUnavailable if there is none."""
    from ..learning.learned_policy import MODELS_DIR

    path = pathlib.Path(ctx.checkpoint_dir or MODELS_DIR) / ctx.subdir / kind
    if not path.is_dir():
        raise MethodUnavailable(f"method {kind!r} {CHECKPOINT_HINT}: no checkpoint folder {path}")
    return path


def learned_method(kind: str, game, car: int, ctx: EvalContext, guard: bool = True, folder: str | None = None):
    """The trained `kind` as car `car` (learning.learned_policy), from the checkpoint folder
    `folder` (default: the kind's name); MethodUnavailable without a usable checkpoint."""
    from ..costs import CostParams
    from ..learning.checkpoint import CheckpointError
    from ..learning.learned_policy import learned_policy

    try:
        return learned_policy(kind, method_checkpoint(folder or kind, ctx), game, car, ctx.cost or CostParams(),
                              guard=guard)
    except CheckpointError as e:
        raise MethodUnavailable(f"method {kind!r}: {e}") from None


def bc_rival(game, ctx: EvalContext):
    """The bc_rival setting's rival: an E2E-BC clone of the data's game rival (checkpoint folder
    BC_RIVAL_FOLDER, selected in the rival role, learning/select.py) as car 1."""
    return learned_method("e2e_bc", game, 1, ctx._replace(subdir=""), folder=BC_RIVAL_FOLDER)


def _game(game, car, ctx: EvalContext):
    from ..planner_step import game_policy

    return game_policy(game._replace(opinion="fixed"), car, ego_weights(ctx.n_cars), ctx.cost)


def _expert(game, car, ctx: EvalContext):
    from ..learning.expert import expert_policy

    if car != 0:
        raise MethodUnavailable("the expert drives the ego (car 0) only")
    # the demonstrator as it made the data: its solves keep the scenario's rule (with the ego
    # planners' stall stop 1 it collided in 6 of the first 30 id trials, against 1 at 0)
    return expert_policy(game._replace(stall_stop=SCENARIO_STALL_STOP), ctx.cost)


def _option_search(game, car, ctx: EvalContext):
    """The expert's option search (learning.expert.option_search_policy: one game per option set
    every tick, the plan that leads most without coming close) with the rival modelled by the
    trained MLP-IG at the current state, not by its true weights: no privileged information."""
    from ..learning.checkpoint import CheckpointError
    from ..learning.expert import option_search_policy
    from ..learning.learned_policy import load_model

    if car != 0:
        raise MethodUnavailable("the option search drives the ego (car 0) only")
    try:
        pred, params, _ = load_model("mlp_ig", method_checkpoint("mlp_ig", ctx), plan_dt=game.dt)
    except CheckpointError as e:
        raise MethodUnavailable(f"method 'option_search' (its rival model is MLP-IG): {e}") from None
    # the expert's solver rule (_expert), whatever the ego planners' --stall-stop
    return option_search_policy(game._replace(stall_stop=SCENARIO_STALL_STOP),
                                lambda track, q: pred.theta(params, track, q), ctx.cost)


def _nod_prior(game, car, ctx: EvalContext):
    """The untrained Neural NOD: its exact prior (`networks.prior_params`, output layers zero,
    so the network size and normalisation do not matter), opinions carried, guard on."""
    import jax

    from ..costs import CostParams
    from ..learning.learned_policy import model_policy
    from ..learning.networks import make_predictor, prior_params

    pred = make_predictor("neural_nod", ctx.n_cars, (8,))
    return model_policy(pred, prior_params(pred.init(jax.random.PRNGKey(0))), game, car, ctx.cost or CostParams())


METHODS: dict[str, Callable] = {
    "neural_nod": functools.partial(learned_method, "neural_nod"),
    "neural_nod_unguarded": functools.partial(learned_method, "neural_nod", guard=False),
    "mlp_ig": functools.partial(learned_method, "mlp_ig"),
    "e2e_bc": functools.partial(learned_method, "e2e_bc"),
    "game": _game,
    "nod_prior": _nod_prior,
    "expert": _expert,
    "option_search": _option_search,
}
# Methods whose policy params are the rival's true weights theta_r (privileged information);
# every other ego ignores its params.
PRIVILEGED = frozenset({"expert"})


def method_label(name: str, ctx: EvalContext) -> str:
    if name == "nod_prior":
        return "NOD game, untrained prior"
    if name == "game":
        return "game (fixed weights, overtake 2)"
    if name == "expert":
        return "expert (knows the rival's weights; the demonstrator)"
    where = ("shipped" if not ctx.checkpoint_dir else ctx.checkpoint_dir) + (f"/{ctx.subdir}" if ctx.subdir else "")
    if name == "option_search":
        return f"option search (the expert's, the rival modelled by MLP-IG, {where} checkpoint)"
    return f"{name} ({where} checkpoint)"

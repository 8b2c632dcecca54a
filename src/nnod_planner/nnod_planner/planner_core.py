"""PlannerCore: one agent's planner without ROS (what `planner_node` adapts to topics).

The per-cycle pure step of one car from the joint physical state, with its memory (warm start,
opinions) carried explicitly, so it can be jitted, vmapped and fuzzed. Policy kinds map to
their steps in STEP_BUILDERS (planner_step.game_step / idle_step / replay_step,
learning.learned_policy.learned_step); POLICIES lists them.
"""
from __future__ import annotations

import functools
import hashlib
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from nnod_msgs_py.bag import BagReader
from nnod_msgs_py.topics import topic_name
from nnod_msgs_py.wrappers import RaceState
from race_sim.race import minimal_risk_control
from race_sim.runner import grid_start
from race_sim.vehicle import clip_controls

from . import nod as nodm
from . import nod_guard
from .aot import aot_jit
from .costs import EGO_OPTIONS, K_OPTIONS, RIVAL_OPTIONS, CostParams, default_weights, option_labels, option_mask
from .defaults import CONTACT_GUARD, HORIZON, PLAN_DT, RIVAL_BLOCK, STALL_STOP
from .planner_step import Memory, StepArgs, game_step, idle_step, replay_step
from .racing_game import RacingGame, constant_nod, timing_problem


class PlannerConfigError(ValueError):
    """A parameter combination the planner refuses (bad policy, missing checkpoint, ...)."""


LEARNED = ("neural_nod", "mlp_ig", "e2e_bc")
NOD_PRIOR = "prior"  # neural_nod checkpoint value: NOD parameters from nod.* instead of a network


def check_policy(policy: str, checkpoint: str = "") -> None:
    """Raise PlannerConfigError for an unknown policy or a checkpoint it cannot take."""
    if policy not in POLICIES:
        raise PlannerConfigError(f"policy must be one of {POLICIES}, got {policy!r}")
    if checkpoint == NOD_PRIOR and policy != "neural_nod":
        raise PlannerConfigError(f"checkpoint {NOD_PRIOR!r} is for policy neural_nod only, not {policy!r}")
    if checkpoint and checkpoint != NOD_PRIOR and policy not in LEARNED:
        raise PlannerConfigError(f"policy {policy!r} takes no checkpoint (got {checkpoint!r})")


def uses_network(policy: str, checkpoint: str) -> bool:
    return policy in LEARNED and not (policy == "neural_nod" and checkpoint == NOD_PRIOR)


# ------------------------------------------------------------------ policy registry
# Policy kind -> the pure step `(track, args, mem, q, t) -> (u, mem, info)` of a built core.


def _game_fn(core: "PlannerCore", opts: dict):
    return functools.partial(game_step, core.game)


def _learned_fn(core: "PlannerCore", opts: dict):
    from .learning.learned_policy import learned_step  # flax: only planners that run a network load it

    return functools.partial(learned_step, core.game, core.predictor, bool(opts["break_indecision"]))


def _neural_nod_fn(core: "PlannerCore", opts: dict):
    """A trained checkpoint, or with checkpoint "prior" the opinion game with constant NOD parameters."""
    return (_game_fn if core.predictor is None else _learned_fn)(core, opts)


def _idle_fn(core: "PlannerCore", opts: dict):
    return functools.partial(idle_step, core.game)


def _replay_fn(core: "PlannerCore", opts: dict):
    if opts["replay"] is None:
        raise PlannerConfigError("policy replay needs a recording (param bag)")
    rec_t, rec_q = opts["replay"]
    return functools.partial(_replay_step, core.game, jnp.asarray(rec_t, core.dtype), jnp.asarray(rec_q, core.dtype),
                             float(opts["replay_lookahead"]))


STEP_BUILDERS = {"game": _game_fn, "neural_nod": _neural_nod_fn, "mlp_ig": _learned_fn, "e2e_bc": _learned_fn,
                 "replay": _replay_fn, "idle": _idle_fn}


def parse_weights(N: int, weights, block_weight: float, labels) -> np.ndarray:
    """The weights theta [N, K]: costs.default_weights(N, block_weight), or `weights` given as
    [N, K] row-major or one value per active option; inactive slots zeroed."""
    mask = option_mask(N)
    theta = default_weights(N, float(block_weight))
    if weights is not None and len(weights):
        w = np.asarray(weights, float)
        if w.size == N * K_OPTIONS:
            theta = w.reshape(N, K_OPTIONS)
        elif w.size == int(mask.sum()):
            theta = np.zeros((N, K_OPTIONS))
            theta[mask] = w
        else:
            raise PlannerConfigError(
                f"weights needs {N * K_OPTIONS} values ([N, K] row-major) or {int(mask.sum())} "
                f"(one per option {list(labels)}), got {w.size}")
    return np.where(mask, theta, 0.0)


def prior_nod_params(N: int, nod_params: dict | None, dtype, guard: bool):
    """NOD parameters of neural_nod with checkpoint "prior": nod.default_params with the given
    overrides (scalars or flat lists), through the Theorem-1 guard if `guard`."""
    p = nod_params or {}
    eta = nodm.default_params(N, K_OPTIONS, dtype=dtype, **{k: _nod_value(p[k], k, N) for k in p})
    if guard:
        eta = jax.jit(functools.partial(nod_guard.break_indecision, opt_mask=option_mask(N)))(eta)
    return eta


class PlannerCore:
    """Host side of one agent's planner: builds the game and the jitted step, holds Memory.

    step(q [N, 4], t) -> (u [2] numpy, info dict); `fn(track, args, mem, q, t)` is the pure
    step (jit/vmap it: `batch_fn`), built by STEP_BUILDERS[policy]."""

    def __init__(self, track, cars, agent, policy="game", *, horizon=HORIZON, plan_dt=PLAN_DT, contact_guard=CONTACT_GUARD,
                 max_iter=15, tol=5e-3, stall_stop=STALL_STOP,
                 block_weight=RIVAL_BLOCK, weights=None, cost=None, nod_params=None, nod_method="euler",
                 break_indecision=True, replay=None, replay_lookahead=0.6, diverge_margin=2.0,
                 checkpoint=""):
        check_policy(policy, checkpoint)
        cars = tuple(cars)
        if agent not in cars:
            raise PlannerConfigError(f"agent {agent!r} is not one of cars {list(cars)}")
        if int(horizon) < 1:
            raise PlannerConfigError(f"horizon must be >= 1, got {horizon}")
        if not 0 <= int(stall_stop) <= 100:
            raise PlannerConfigError(f"stall_stop must be a count in [0, 100] (0: off), got {stall_stop}")
        problem = timing_problem(float(plan_dt), float(contact_guard))
        if problem:
            raise PlannerConfigError(problem)
        self.track, self.cars, self.agent, self.policy = track, cars, agent, policy
        self.car = cars.index(agent)
        N = len(cars)
        dtype = self.dtype = track.xy.dtype
        self.mask = option_mask(N)
        self.labels = option_labels(cars)
        theta = self.theta = parse_weights(N, weights, block_weight, self.labels)
        opinion = "nod" if policy == "neural_nod" else "fixed"
        self.game = RacingGame(n_cars=N, horizon=int(horizon), dt=float(plan_dt), contact_guard=float(contact_guard),
                               opinion=opinion, nod_method=nod_method,
                               max_iter=int(max_iter), tol=float(tol), stall_stop=int(stall_stop))
        self.nod_params = nod_T = model = self.checkpoint = self.predictor = None
        if uses_network(policy, checkpoint):
            model = self._load_network(policy, checkpoint, N)
        elif opinion == "nod":
            self.nod_params = prior_nod_params(N, nod_params, dtype, break_indecision)
            nod_T = constant_nod(self.nod_params, int(horizon))
        cost = CostParams() if cost is None else cost
        cost = jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), cost)
        self.args = StepArgs(jnp.asarray(self.car), cost, nod_T, jnp.asarray(theta, dtype),
                             jnp.asarray(float(diverge_margin), dtype), model)
        opts = dict(break_indecision=break_indecision, replay=replay, replay_lookahead=replay_lookahead)
        self.fn = STEP_BUILDERS[policy](self, opts)  # (track, args, mem, q, t) -> (u, mem, info)
        self._step = self._compiled(policy, break_indecision)
        self._mrc = jax.jit(lambda track, q: _mrc(track, q))
        self._weights = jax.jit(self.game.weights)
        self.reset()

    def _load_network(self, policy, checkpoint, N):
        """Load a learned policy's checkpoint (self.predictor, self.checkpoint; the game in the
        kind's opinion mode) and return the network parameters."""
        from .learning.learned_policy import load_model, runtime_game  # flax: only planners that run a network load it
        from .learning.checkpoint import CheckpointError

        try:
            pred, model, path = load_model(policy, checkpoint or None, self.dtype, self.game.dt)
        except CheckpointError as e:
            raise PlannerConfigError(str(e)) from None
        if pred.n_cars != N:
            raise PlannerConfigError(f"checkpoint {path} is for {pred.n_cars} cars, not {N}")
        self.predictor, self.checkpoint, self.game = pred, path, runtime_game(self.game, policy)
        return model

    def _compiled(self, policy, break_indecision):
        """The jitted step: an AOT artefact keyed by the game, the checkpoint's hash and the
        guard (aot.aot_jit); replay closes over its recording, so it is plainly jitted."""
        if policy == "replay":  # closes over the recording: nothing to store
            return jax.jit(self.fn)
        ck = "" if self.checkpoint is None else hashlib.sha256(
            Path(self.checkpoint).with_suffix(".json").read_bytes()).hexdigest()
        return aot_jit(self.fn, f"planner_step.{policy}", key=f"{self.game!r}|{ck}|guard={bool(break_indecision)}")

    def init_memory(self) -> Memory:
        return Memory(self.game.zero_controls(self.dtype), jnp.asarray(self.theta, self.dtype), jnp.asarray(True))

    def reset(self) -> None:
        """Forget the warm start and reset the opinions (new race, respawned rival)."""
        self.mem = self.init_memory()

    def step(self, q, t: float):
        """One cycle from joint state q [N, 4] (numpy, may be non-finite) at sim time t (s).
        Returns (u [2] numpy, info dict with numpy values)."""
        q = np.asarray(q, np.float64).astype(self.dtype)
        u, self.mem, info = self._step(self.track, self.args, self.mem, q, np.asarray(t, self.dtype))
        u, info = jax.device_get((u, info))
        return np.asarray(u, np.float64), info._asdict()

    def cost_weights(self, z) -> np.ndarray:
        """The cost weights theta [N, K] the game gives opinions z [N, K] (`RacingGame.weights`)."""
        return np.asarray(self._weights(jnp.asarray(z, self.dtype)), np.float64)

    def minimal_risk(self, q_car) -> np.ndarray:
        """The bounded minimal-risk control of this car, q_car [4]."""
        return np.asarray(self._mrc(self.track, np.asarray(q_car, np.float64).astype(self.dtype)), np.float64)

    def warm_up(self, q0=None) -> float:
        """Compile the step on a plausible state (a grid start unless q0 [N, 4] is given), then
        reset the memory. Returns the seconds it took."""
        t0 = time.perf_counter()
        N = len(self.cars)
        if q0 is None:
            q0 = jax.jit(grid_start)(self.track, 0.0, np.arange(N) * 12.0, np.zeros(N), np.full(N, 15.0))
        for _ in range(2):
            self.step(np.asarray(q0), 0.0)
        self.minimal_risk(np.asarray(q0)[self.car])
        self.reset()
        return time.perf_counter() - t0

    def batch_fn(self):
        """jit(vmap) of the pure step over (mem, q, t): for fuzzing many states at once."""
        return jax.jit(jax.vmap(self.fn, in_axes=(None, None, 0, 0, 0)))

    # -- message layouts
    def nod_vector(self, eta=None):
        """(labels, values) of the active NOD parameters `eta` (default: the constant ones of
        neural_nod with checkpoint "prior"), or None."""
        eta = self.nod_params if eta is None else eta
        if eta is None:
            return None
        p = {k: np.asarray(v) for k, v in eta._asdict().items()}
        cars, m = self.cars, self.mask
        opt = lambda i, l: (EGO_OPTIONS if i == 0 else RIVAL_OPTIONS)[l]
        labels, values = [], []
        N, K = m.shape
        for i in range(N):
            for l in range(K):
                if not m[i, l]:
                    continue
                for f in ("d", "b", "alpha"):
                    labels.append(f"{f}/{cars[i]}/{opt(i, l)}")
                    values.append(p[f][i, l])
                for j in range(N):
                    if j != i and m[j, l]:
                        labels.append(f"gamma/{cars[i]}/{cars[j]}/{opt(i, l)}")
                        values.append(p["gamma"][i, j, l])
                for pp in range(K):
                    if pp != l and m[i, pp]:
                        labels.append(f"beta/{cars[i]}/{opt(i, l)}/{opt(i, pp)}")
                        values.append(p["beta"][i, l, pp])
                        for j in range(N):
                            if j != i and m[j, pp]:
                                labels.append(f"delta/{cars[i]}/{cars[j]}/{opt(i, l)}/{opt(j, pp)}")
                                values.append(p["delta"][i, j, l, pp])
        labels.append("lam")
        values.append(p["lam"])
        return tuple(labels), np.asarray(values, np.float64)


def _nod_value(v, name, N):
    """A NOD parameter from YAML: a scalar (broadcast) or a flat list reshaped to its leaf."""
    shapes = {"d": (N, K_OPTIONS), "b": (N, K_OPTIONS), "alpha": (N, K_OPTIONS), "gamma": (N, N, K_OPTIONS),
              "beta": (N, K_OPTIONS, K_OPTIONS), "delta": (N, N, K_OPTIONS, K_OPTIONS), "lam": ()}
    a = np.asarray(v, float)
    if a.size == 1:
        return float(a.reshape(()))
    shape = shapes[name]
    if a.size != int(np.prod(shape)):
        raise PlannerConfigError(f"nod.{name}: a scalar or {int(np.prod(shape))} values for shape {shape}, got {a.size}")
    return a.reshape(shape)


def _replay_step(game, rec_t, rec_q, lookahead, track, args, mem, q, t):
    return replay_step(game, track, args, mem, q, t, rec_t, rec_q, lookahead)


def _mrc(track, q_car):
    return clip_controls(q_car, minimal_risk_control(track, q_car))


def load_recording(bag: str, car: str):
    """(t [M] s, q [M, 4]) of `car` from the /race/state messages of an MCAP bag."""
    by_stamp = {}
    for m in BagReader(bag).messages(topics=topic_name("race_state")):
        try:
            st = RaceState.from_msg(m.msg)
        except ValueError:
            continue
        if car in st.cars:
            by_stamp[st.stamp_ns] = st.x[st.cars.index(car)]
    if len(by_stamp) < 2:
        raise PlannerConfigError(f"{bag}: fewer than two /race/state messages with car {car!r}")
    stamps = sorted(by_stamp)
    return np.asarray(stamps, np.float64) / 1e9, np.stack([by_stamp[s] for s in stamps])


POLICIES = tuple(STEP_BUILDERS)

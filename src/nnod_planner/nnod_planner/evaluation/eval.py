"""nnod-eval: the paper's randomised-race evaluation (SR, OR, AELD), headless and batched.

Example:
  nnod-eval --setting id --methods game,neural_nod --trials 100 --track default --seed 0 \
      --duration 10 --json docs/results/eval_id.json --batch 10

Each trial t draws, from the per-trial key fold_in(PRNGKey(seed), t), a randomised start
(race_sim.runner.random_start: the ego behind the rival) and the rival's block weight
theta^r_bl ~ U[0, 30] (setting "id") or U[60, 80] ("ood"). Every method races the same starts
against the same rivals. The rival plays the fixed-weight game; its weights are traced data
(part of the vmapped inputs), so one compile per method serves every trial. Races run B at a
time (vmap over trials inside one jit).

Methods (METHODS, each `(game, car, ctx) -> Policy`):
  game        fixed-weight game, ego default weights with overtake weight 2
  neural_nod  the trained Neural NOD (learning.learned_policy: h_z0, h_eta, Theorem-1 guard, game)
  neural_nod_unguarded  the same without the Theorem-1 guard (an ablation)
  mlp_ig      the trained MLP-IG (per-step weights theta_t = h(x_t), game)
  e2e_bc      the trained behaviour-cloning policy u = h(x)
  nod_prior   the untrained Neural NOD (its prior: the fixed-weight game's weights as a stable
              opinion equilibrium, networks.prior_params): what neural_nod is without learning
  expert      the demonstrator (learning.expert): it knows the rival's weights; the ceiling
With --ros every trial is a lockstep `nnod-race` instead (the trial's start as the sim's
initial_state, the same weights, checkpoints and speed scales as parameters): the same races
through the ROS nodes, one at a time, for checking that both paths give the same metrics.
Checkpoints come from --checkpoint-dir (<dir>/<method>/; noisy_data: <dir>/noisy/<method>/),
by default the shipped ones (nnod_planner/models). Setting "bc_rival" races the ego against the
E2E-BC policy; "noisy_data" uses the models trained on the noisy-partial dataset.
"""
from __future__ import annotations
# JAX and the core are imported inside the functions that use them: main() sets JAX's precision
# and cache (race_sim.jax_setup.configure) before the first JAX import.

import argparse
import functools
import json
import pathlib
import sys
import time
from typing import Callable, NamedTuple

from ..defaults import EGO_V_SCALE, HORIZON, RIVAL_BLOCK, RIVAL_V_SCALE
from ..defaults import BLOCK_RANGE as SCENARIO_BLOCK

SETTINGS = ("id", "ood", "bc_rival", "noisy_data")
BLOCK_RANGE = {"id": SCENARIO_BLOCK["id"], "ood": SCENARIO_BLOCK["ood"], "bc_rival": SCENARIO_BLOCK["id"],
               "noisy_data": SCENARIO_BLOCK["id"]}
EGO_OVERTAKE_WEIGHT = 2.0
NOMINAL_BLOCK = RIVAL_BLOCK  # the ego's model of the rival's block weight
CHECKPOINT_HINT = "needs a trained checkpoint (nnod-train, docs/LEARNING.md)"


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


def _checkpoint(kind: str, ctx: EvalContext) -> pathlib.Path:
    from ..learning.learned_policy import MODELS_DIR

    path = pathlib.Path(ctx.checkpoint_dir or MODELS_DIR) / ctx.subdir / kind
    if not path.is_dir():
        raise MethodUnavailable(f"method {kind!r} {CHECKPOINT_HINT}: no checkpoint folder {path}")
    return path


def _learned(kind: str, game, car: int, ctx: EvalContext, guard: bool = True):
    from ..costs import CostParams
    from ..learning.learned_policy import learned_policy
    from ..learning.train import CheckpointError

    try:
        return learned_policy(kind, _checkpoint(kind, ctx), game, car, ctx.cost or CostParams(), guard=guard)
    except CheckpointError as e:
        raise MethodUnavailable(f"method {kind!r}: {e}") from None


def _game(game, car, ctx: EvalContext):
    from ..planner_step import game_policy

    return game_policy(game._replace(opinion="fixed"), car, ego_weights(ctx.n_cars), ctx.cost)


def _expert(game, car, ctx: EvalContext):
    from ..learning.expert import expert_policy

    if car != 0:
        raise MethodUnavailable("the expert drives the ego (car 0) only")
    return expert_policy(game, ctx.cost)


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
    "neural_nod": functools.partial(_learned, "neural_nod"),
    "neural_nod_unguarded": functools.partial(_learned, "neural_nod", guard=False),
    "mlp_ig": functools.partial(_learned, "mlp_ig"),
    "e2e_bc": functools.partial(_learned, "e2e_bc"),
    "game": _game,
    "nod_prior": _nod_prior,
    "expert": _expert,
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
    where = "shipped" if not ctx.checkpoint_dir else ctx.checkpoint_dir
    return f"{name} ({where}{'/' + ctx.subdir if ctx.subdir else ''} checkpoint)"


# ----------------------------------------------------------------------------------------
# Batched races.
# ----------------------------------------------------------------------------------------


def race_with_theta(track, q0, theta, policies: tuple, steps: int):
    """One race of (ego, rival) policies (race_sim.runner.run_race) with the rival's weights
    theta [N, K] as both cars' traced params (an ego that must not see them is `closed`,
    `build_egos`). Returns (RaceOutcome, ego mean speed [], ego fallback
    count [])."""
    import jax.numpy as jnp

    from race_sim.runner import run_race

    res = run_race(track, q0, policies, steps, params=(theta, theta))
    return res.outcome, res.q[1:, 0, 3].mean(), jnp.sum(res.info[0].fallback)


@functools.lru_cache(maxsize=None)
def _batched(policies: tuple, steps: int):
    import jax

    def run(track, q0s, thetas):
        return jax.vmap(lambda q0, th: race_with_theta(track, q0, th, policies, steps))(q0s, thetas)

    return jax.jit(run)


def draw_trials(seed: int, trials: int, track, setting: str, n_cars: int = 2):
    """Per-trial starts q0 [n, N, 4] and rival weights theta_r [n, N, K], block weights [n]:
    trial t is `scenario.draw_scenario` of the key fold_in(PRNGKey(seed), t) (so trial t is the
    same for any n, and the rival is drawn as in the training data)."""
    import jax
    import jax.numpy as jnp

    from ..scenario import draw_scenario

    base = jax.random.PRNGKey(seed)
    sc = jax.vmap(lambda t: draw_scenario(jax.random.fold_in(base, t), track, n_cars, BLOCK_RANGE[setting]))(
        jnp.arange(trials))
    return sc["q0"], sc["theta_r"], sc["block"]


def build_egos(methods, game, ctx: EvalContext) -> dict:
    """{method: ego Policy}; non-privileged egos are `closed` (they never see theta_r)."""
    from race_sim.runner import closed

    return {m: (METHODS[m](game, 0, ctx) if m in PRIVILEGED else closed(METHODS[m](game, 0, ctx))) for m in methods}


def evaluate(policies: tuple, track, q0s, thetas, steps: int, batch: int, desc: str = "", progress: bool = True,
             done: dict | None = None, on_batch=None, log=None):
    """Race every trial (B at a time) -> (outcome dict of numpy arrays [n], timing dict).

    done: {first trial of a batch: {field: per-trial values}} of batches already raced (a
    resumed run; they are not raced again); on_batch(first trial, {field: numpy [k]}) is called
    after each batch that is raced (partial results); log(text) gets one line per batch."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    from tqdm import tqdm

    n = q0s.shape[0]
    batch = max(1, min(batch, n))
    done = done or {}
    starts = list(range(0, n, batch))
    todo = [i for i in starts if i not in done]
    compile_s, compiled = 0.0, None
    if todo:
        fn = _batched(policies, steps)
        t0 = time.perf_counter()
        compiled = fn.lower(track, q0s[:batch], thetas[:batch]).compile()
        compile_s = time.perf_counter() - t0
    chunks = {i: {f: np.asarray(v) for f, v in done[i].items()} for i in starts if i in done}
    t0 = time.perf_counter()
    for b, i in enumerate(tqdm(todo, desc=desc, disable=not progress, unit="batch")):
        q, th = q0s[i:i + batch], thetas[i:i + batch]
        k = q.shape[0]
        if k < batch:  # pad the last batch (same compiled shapes), drop the padding after
            q = jnp.concatenate([q, jnp.repeat(q[-1:], batch - k, 0)])
            th = jnp.concatenate([th, jnp.repeat(th[-1:], batch - k, 0)])
        out = jax.block_until_ready(compiled(track, q, th))
        o, v, fb = jax.tree_util.tree_map(lambda a: np.asarray(a)[:k], out)
        chunk = {f: np.asarray(getattr(o, f)) for f in o._fields}
        chunk["ego_mean_speed"] = v
        chunk["ego_fallbacks"] = fb
        chunks[i] = chunk
        if on_batch is not None:
            on_batch(i, chunk)
        if log is not None:
            log(f"{desc}: batch {starts.index(i) + 1}/{len(starts)} done (trials {i}-{i + k - 1}, "
                f"{time.perf_counter() - t0:.1f} s)")
    run_s = time.perf_counter() - t0
    res = {f: np.concatenate([chunks[i][f] for i in starts]) for f in chunks[starts[0]]}
    raced = sum(min(batch, n - i) for i in todo)
    return res, {"compile_s": compile_s, "run_s": run_s, "resumed_trials": n - raced,
                 "races_per_s": raced / run_s if run_s > 0 else float("inf")}


# ----------------------------------------------------------------------------------------
# The same trials through the ROS stack (--ros).
# ----------------------------------------------------------------------------------------

ROS_POLICY = {"game": "game", "neural_nod": "neural_nod", "mlp_ig": "mlp_ig", "e2e_bc": "e2e_bc",
              "neural_nod_unguarded": "neural_nod"}
OUTCOME_KEYS = {"safe": "safe", "overtook": "overtook", "leading_distance": "leading_distance_m",
                "collided": "collided", "off_track": "off_track", "overtakes": "overtakes"}


def ros_trial_params(method: str, ctx: EvalContext, q0, cost, horizon: int, float32: bool, bc_rival: bool,
                     theta_r=None) -> dict:
    """The params YAML document of one --ros trial: the trial's start for the sim, the ego's
    weights / checkpoint, the rival's drawn weights theta_r [N, K] (its game) and every
    planner's cost (per-car speed scales) and horizon."""
    import numpy as np

    common = {"horizon": int(horizon), "float32": bool(float32),
              "cost": {"v_scale": np.asarray(cost.v_scale, float).reshape(-1).tolist()}}
    ego = {"weights": ego_weights(ctx.n_cars).reshape(-1).tolist()}
    if method in ("neural_nod", "mlp_ig", "e2e_bc", "neural_nod_unguarded"):
        ego["checkpoint"] = str(_checkpoint(ROS_POLICY[method], ctx))
    if method == "neural_nod_unguarded":
        ego["nod"] = {"break_indecision": False}
    doc = {"/**": {"ros__parameters": common},
           # a planner that is slow to answer (e.g. compiling under load) is waited for, not braked
           "/nnod_sim": {"ros__parameters": {"initial_state": np.asarray(q0, float).reshape(-1).tolist(),
                                             "lockstep_timeout": 120.0}},
           "/ego_planner": {"ros__parameters": ego}}
    if bc_rival:
        doc["/rival_planner"] = {"ros__parameters": {"checkpoint": str(_checkpoint("e2e_bc", ctx._replace(subdir="")))}}
    elif theta_r is not None:
        doc["/rival_planner"] = {"ros__parameters": {"weights": np.asarray(theta_r, float).reshape(-1).tolist()}}
    return doc


def ros_evaluate(method: str, ctx: EvalContext, q0s, blocks, cost, args, bc_rival: bool, thetas=None, progress: bool = True,
                 done: dict | None = None, on_batch=None, log=None):
    """Race every trial as a lockstep nnod-race (sim, two planners, separate processes over DDS)
    -> (outcome dict of numpy arrays [n], timing dict), as `evaluate` (done / on_batch / log
    per trial: a batch of one)."""
    import os
    import subprocess
    import tempfile

    import numpy as np
    import yaml
    from tqdm import tqdm

    exe = pathlib.Path(sys.executable).parent / "nnod-race"
    done = done or {}
    chunks = {i: {f: np.asarray(v) for f, v in done[i].items()} for i in range(len(q0s)) if i in done}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="nnod-eval-ros-") as work:
        for i in tqdm([i for i in range(len(q0s)) if i not in done], desc=f"{method} (ros)",
                      disable=not progress, unit="race"):
            doc = ros_trial_params(method, ctx, q0s[i], cost, args.horizon, args.float32, bc_rival,
                                   None if thetas is None else thetas[i])
            pfile = os.path.join(work, f"trial{i}.yaml")
            with open(pfile, "w") as f:
                yaml.safe_dump(doc, f)
            cmd = [str(exe), "--ego", ROS_POLICY[method], "--rival", "e2e_bc" if bc_rival else "game",
                   "--rival-block-weight", repr(float(blocks[i])), "--track", args.track, "--duration",
                   repr(args.duration), "--lockstep", "--params", pfile, "--work-dir", os.path.join(work, f"t{i}"),
                   "--timeout", "600", "--no-stagger", "--log-dir", os.path.join(work, f"t{i}", "logs")]
            out = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
            line = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")]
            if out.returncode != 0 or not line:
                raise RuntimeError(f"trial {i}: nnod-race exited {out.returncode}:\n{(out.stdout + out.stderr)[-3000:]}")
            row = json.loads(line[-1][7:])
            if row.get("stale_events") or any((row.get("rejected_controls") or {}).values()):
                logs = "".join(p.read_text()[-1500:] for p in pathlib.Path(work, f"t{i}", "logs").glob("*.log"))
                print(f"nnod-eval: warning: trial {i} had stale or rejected controls "
                      f"({row.get('stale_events')} stale, {row.get('rejected_controls')}):\n{logs}", file=sys.stderr)
            chunk = {k: np.asarray([row[src]]) for k, src in OUTCOME_KEYS.items()}
            chunk["leading_distance"] = chunk["leading_distance"].astype(float)
            chunk["ego_mean_speed"] = np.full(1, np.nan)  # not in the race summary
            chunk["ego_fallbacks"] = np.zeros(1, int)
            chunks[i] = chunk
            if on_batch is not None:
                on_batch(i, chunk)
            if log is not None:
                log(f"{method} (ros): trial {i + 1}/{len(q0s)} done ({time.perf_counter() - t0:.1f} s)")
    run_s = time.perf_counter() - t0
    res = {f: np.concatenate([chunks[i][f] for i in range(len(q0s))]) for f in chunks[0]}
    raced = len(q0s) - len(done)
    return res, {"compile_s": 0.0, "run_s": run_s, "resumed_trials": len(done),
                 "races_per_s": raced / run_s if run_s > 0 else float("inf")}


# ----------------------------------------------------------------------------------------
# CLI.
# ----------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="nnod-eval", description=__doc__.split("\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n", 2)[2])
    ap.add_argument("--setting", choices=SETTINGS, default="id")
    ap.add_argument("--methods", default="neural_nod,game", help=f"comma-separated, of {', '.join(METHODS)}")
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--track", default="default", help="default | thunderhill | a TUMFTM name | CSV path")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=20.0, help="race length (s; 20: docs/RESULTS.md, protocol)")
    ap.add_argument("--batch", type=int, default=10, help="races run at once (vmap)")
    ap.add_argument("--horizon", type=int, default=HORIZON)
    ap.add_argument("--ego-speed", type=float, default=EGO_V_SCALE, help="ego's reference-speed scale")
    ap.add_argument("--rival-speed", type=float, default=RIVAL_V_SCALE, help="rival's reference-speed scale")
    ap.add_argument("--checkpoint-dir", help="trained checkpoints (<dir>/<method>/, noisy_data: <dir>/noisy/<method>/); "
                    "default: the shipped nnod_planner/models")
    ap.add_argument("--float32", action="store_true", help="run in float32 (default float64)")
    ap.add_argument("--json", help="write config, per-method metrics and per-trial outcomes here "
                                   "(default: runs/eval_<setting>_seed<seed>/eval.json)")
    ap.add_argument("--no-progress", action="store_true", help="no tqdm bar")
    ap.add_argument("--ros", action="store_true",
                    help="race each trial through the ROS stack (nnod-race --lockstep: sim and planners as "
                         "separate processes over DDS) instead of the batched headless core")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    prog = "nnod-eval"
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        print(f"{prog}: unknown method(s) {unknown}; choose from {', '.join(METHODS)}", file=sys.stderr)
        return 2
    if args.ros and any(m not in ROS_POLICY for m in methods):
        print(f"{prog}: --ros races {', '.join(ROS_POLICY)} only (the expert and the untrained prior run "
              f"headless)", file=sys.stderr)
        return 2

    from race_sim.jax_setup import configure

    configure(float64=not args.float32)
    import jax.numpy as jnp
    import numpy as np

    from ..cli import load_track_or_none
    from race_sim.runner import closed

    from ..costs import CostParams
    from ..planner_step import game_policy
    from ..racing_game import RacingGame
    from .metrics import TABLE_HEADER, format_row, mcnemar, race_metrics

    track = load_track_or_none(prog, args.track)
    if track is None:
        return 2
    n_cars = 2
    cost = CostParams(v_scale=jnp.array([args.ego_speed, args.rival_speed]))
    ctx = EvalContext(n_cars, cost, args.checkpoint_dir, "noisy" if args.setting == "noisy_data" else "")
    game = RacingGame(n_cars=n_cars, horizon=args.horizon)
    try:
        if args.setting == "bc_rival":
            rival = closed(_learned("e2e_bc", game, 1, ctx._replace(subdir="")))  # the drawn theta unused
        else:
            rival = game_policy(game, 1, None, cost)
        egos = build_egos(methods, game, ctx)
    except MethodUnavailable as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return 2

    steps = int(round(args.duration / game.dt))
    q0s, thetas, blocks = draw_trials(args.seed, args.trials, track, args.setting, n_cars)
    q0s = q0s.astype(jnp.result_type(float))
    thetas = thetas.astype(q0s.dtype)
    config = {k: v for k, v in vars(args).items() if k not in ("json", "no_progress")}
    config.update(steps=steps, dt=game.dt, n_cars=n_cars, block_range=BLOCK_RANGE[args.setting],
                  ego_weights=ego_weights(n_cars).tolist(), rival="fixed-weight game" if args.setting != "bc_rival" else "e2e_bc")
    report = {"config": config, "methods": {}}
    out_path = pathlib.Path(args.json) if args.json else (
        pathlib.Path("runs") / f"eval_{args.setting}_seed{args.seed}" / "eval.json")
    partial = Partial(out_path.with_name(out_path.name + ".partial"), config)
    try:
        partial.load()
    except ValueError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return 2
    print(f"nnod-eval: setting={args.setting} track={args.track} trials={args.trials} duration={args.duration}s "
          f"seed={args.seed} batch={args.batch}; results to {out_path} (partial results per batch in "
          f"{partial.path}{'; resuming: ' + partial.describe() if partial.batches else ''})", flush=True)
    say = None if not args.no_progress else (lambda text: print(f"nnod-eval: {text}", flush=True))
    rows, results = [], {}
    for m in methods:
        label = method_label(m, ctx)
        if args.ros:
            res, timing = ros_evaluate(m, ctx, np.asarray(q0s), np.asarray(blocks), cost, args,
                                       args.setting == "bc_rival", np.asarray(thetas), progress=not args.no_progress,
                                       done=partial.batches.get(m), on_batch=functools.partial(partial.add, m),
                                       log=say)
        else:
            res, timing = evaluate((egos[m], rival), track, q0s, thetas, steps, args.batch, desc=m,
                                   progress=not args.no_progress, done=partial.batches.get(m),
                                   on_batch=functools.partial(partial.add, m), log=say)
        met = race_metrics(res, seed=args.seed)
        per_trial = [{"trial": i, "block_weight": float(blocks[i]),
                      **{k: (v[i].item() if hasattr(v[i], "item") else v[i]) for k, v in res.items()}}
                     for i in range(args.trials)]
        report["methods"][m] = {"label": label, "metrics": met, "timing": timing, "trials": per_trial}
        results[m] = res
        rows.append(format_row(m, met) + f"   {timing['races_per_s']:.2f} races/s  ({label})")
    print(TABLE_HEADER)
    for r in rows:
        print(r)
    if "neural_nod" in results:  # paired trials: exact McNemar tests of every method against Neural NOD
        ref = results["neural_nod"]
        report["mcnemar_vs_neural_nod"] = {
            m: {k: mcnemar(ref[f], r[f]) for k, f in (("SR", "safe"), ("OR", "overtook"))}
            for m, r in results.items() if m != "neural_nod"}
        for m, t in report["mcnemar_vs_neural_nod"].items():
            print(f"McNemar neural_nod vs {m}: SR p = {t['SR']['p']:.3g} ({t['SR']['b10']} only neural_nod safe, "
                  f"{t['SR']['b01']} only {m}), OR p = {t['OR']['p']:.3g}")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_path.with_name(out_path.name + ".tmp")
    with open(tmp, "w") as f:
        json.dump(report, f, indent=1)
    tmp.replace(out_path)
    partial.path.unlink(missing_ok=True)
    print(f"wrote {out_path}")
    return 0


class Partial:
    """Per-batch results of an unfinished run (JSON at `path`, rewritten atomically after each
    batch): {"config": ..., "methods": {method: {first trial: {field: values}}}}. A run with the
    same config resumes from it; another config refuses to run over it."""

    def __init__(self, path: pathlib.Path, config: dict):
        self.path, self.config = path, json.loads(json.dumps(config))
        self.batches: dict[str, dict[int, dict]] = {}

    def load(self) -> None:
        if not self.path.is_file():
            return
        try:
            doc = json.loads(self.path.read_text())
        except ValueError:
            raise ValueError(f"{self.path}: unreadable partial results; delete it to start afresh") from None
        if doc.get("config") != self.config:
            diff = sorted(k for k in set(self.config) | set(doc.get("config") or {})
                          if (doc.get("config") or {}).get(k) != self.config.get(k))
            raise ValueError(f"{self.path} holds partial results of another configuration (differs in "
                             f"{', '.join(diff)}); delete it or choose another --json")
        self.batches = {m: {int(i): v for i, v in b.items()} for m, b in doc.get("methods", {}).items()}

    def describe(self) -> str:
        return ", ".join(f"{m} {sum(len(next(iter(v.values()))) for v in b.values())} trials"
                         for m, b in self.batches.items())

    def add(self, method: str, first: int, chunk: dict) -> None:
        self.batches.setdefault(method, {})[first] = {f: v.tolist() for f, v in chunk.items()}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(json.dumps({"config": self.config, "methods": {
            m: {str(i): v for i, v in b.items()} for m, b in self.batches.items()}}))
        tmp.replace(self.path)


if __name__ == "__main__":
    sys.exit(main())

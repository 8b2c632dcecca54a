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
  option_search  the expert's option search without its knowledge: the rival's rows from the
              trained MLP-IG at the current state (learning.expert.option_search_policy)
--start settled keeps each trial's rival and weights but starts the ego settled behind it (10 m,
both on the racing line at the rival's speed: scenario.settled_start), which measures passing from
following, the endurance lap's skill; --ego-circles N gives every ego planner's game N collision
circles per car (costs.footprint_cover) instead of 2.
With --ros every trial is a lockstep `nnod-race` instead (the trial's start as the sim's
initial_state, the same weights, checkpoints and speed scales as parameters): the same races
through the ROS nodes, one at a time, for checking that both paths give the same metrics.
Checkpoints come from --checkpoint-dir (<dir>/<method>/; noisy_data: <dir>/noisy/<method>/),
by default the shipped ones (nnod_planner/models). Setting "bc_rival" races the ego against an
E2E-BC clone of the game rival (<dir>/bc_rival/: trained on the expert data like e2e_bc, selected
as a rival, `nnod-train --select-role rival`); "noisy_data" uses the models trained on the
noisy-partial dataset.
"""
from __future__ import annotations
# JAX and the core are imported inside the functions that use them: main() sets JAX's precision
# and cache (race_sim.jax_setup.configure) before the first JAX import.

import argparse
import functools
import json
import math
import pathlib
import sys

from race_sim.timing import DT

from ..defaults import CONTACT_GUARD, EGO_V_SCALE, HORIZON, PLAN_DT, RIVAL_V_SCALE, SCENARIO_STALL_STOP, STALL_STOP
from .methods import METHODS, EvalContext, MethodUnavailable, bc_rival, ego_weights, method_label
from .ros_trials import ROS_POLICY, ros_evaluate
from .trials import BLOCK_RANGE, SETTINGS, STARTS, build_egos, draw_trials, evaluate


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
    ap.add_argument("--plan-dt", type=float, default=PLAN_DT, metavar="S",
                    help=f"seconds per plan step of every planner's game (default {PLAN_DT}; 0.1 is the control "
                         "period); a longer step looks further ahead at the same solve cost (with --ros: the nodes' "
                         "plan_dt)")
    ap.add_argument("--contact-guard", type=float, default=CONTACT_GUARD, metavar="S",
                    help="the ego's game planners check the first S s of their plans for contact with a car ahead "
                         f"and then stop closing in (planner_step.planned_contact; default {CONTACT_GUARD}; 0: off; "
                         "the rival's game keeps it off)")
    ap.add_argument("--ego-speed", type=float, default=EGO_V_SCALE, help="ego's reference-speed scale")
    ap.add_argument("--rival-speed", type=float, default=RIVAL_V_SCALE, help="rival's reference-speed scale")
    ap.add_argument("--alat-dev", default="0", metavar="W[,W_RIVAL]",
                    help="weight of the smooth lateral-acceleration term of every planner (costs.CostParams.alat_dev; "
                         "0: off, the default); two values: the ego's planners, then the rival's")
    ap.add_argument("--stall-stop", type=int, default=STALL_STOP, metavar="K",
                    help="the ego's game planners end a solve, not converged, after K consecutive short line-search "
                         f"steps that raised the summed cost (ilq_game.solve_game; default {STALL_STOP}; 0: off; "
                         "docs/results/experiments/stall_stop/); the rival and the expert keep the data's scenario, "
                         f"{SCENARIO_STALL_STOP}")
    ap.add_argument("--lane-toll", nargs="?", const="all", choices=("all", "ego"), default=None,
                    help="take each car's unavoidable lane toll out of the planners' costs (costs.racing_cost's toll; "
                         "off by default): all (the flag alone): every planner (ego, rival, expert); ego: the ego's planners only "
                         "(docs/results/experiments/lane_toll/README.txt)")
    ap.add_argument("--rival-lane", default=None, metavar="LO,HI",
                    help="the rival's lane-preference weight ~ U[LO, HI] (default: the data's, 0,1; 0,0: a rival "
                         "that holds the racing line; starts and block weights unchanged)")
    ap.add_argument("--start", choices=STARTS, default="random",
                    help="random: the drawn start (default); settled: the ego 10 m behind the rival, both on the "
                         "racing line at the rival's speed (scenario.settled_start; the same rivals): passing from "
                         "following, as in the endurance lap")
    ap.add_argument("--ego-circles", type=int, default=2, metavar="N",
                    help="collision circles per car in the ego planners' games (costs.footprint_cover: an exact "
                         "cover of the footprint with the same margin; 2, the default, is today's planner); the "
                         "rival's game keeps 2")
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
        print(f"{prog}: --ros races {', '.join(ROS_POLICY)} only (the expert, the option search and the "
              f"untrained prior run headless)", file=sys.stderr)
        return 2

    from race_sim.jax_setup import configure

    configure(float64=not args.float32)
    import jax.numpy as jnp
    import numpy as np

    from ..cli import load_track_or_none
    from race_sim.runner import closed

    from ..costs import CostParams, footprint_cover
    from ..planner_step import game_policy
    from ..racing_game import RacingGame, timing_problem
    from .metrics import TABLE_HEADER, format_row, mcnemar, race_metrics

    track = load_track_or_none(prog, args.track)
    if track is None:
        return 2
    n_cars = 2
    try:
        alat_dev = [float(w) for w in args.alat_dev.split(",")]
        if len(alat_dev) not in (1, 2) or not all(math.isfinite(w) and w >= 0 for w in alat_dev):
            raise ValueError
    except ValueError:
        print(f"{prog}: --alat-dev wants one or two non-negative numbers, got {args.alat_dev!r}", file=sys.stderr)
        return 2
    lane_range = None
    if args.rival_lane is not None:
        try:
            lane_range = tuple(float(w) for w in args.rival_lane.split(","))
            if len(lane_range) != 2 or not all(math.isfinite(w) for w in lane_range) \
                    or not 0 <= lane_range[0] <= lane_range[1]:
                raise ValueError
        except ValueError:
            print(f"{prog}: --rival-lane wants LO,HI with 0 <= LO <= HI, got {args.rival_lane!r}", file=sys.stderr)
            return 2
    if not 2 <= args.ego_circles <= 6:
        print(f"{prog}: --ego-circles wants 2..6, got {args.ego_circles}", file=sys.stderr)
        return 2
    if args.ros and args.lane_toll:
        print(f"{prog}: --lane-toll runs headless only (the planner nodes play the game without it)", file=sys.stderr)
        return 2
    if args.ros and args.ego_circles != 2:
        print(f"{prog}: --ego-circles runs headless only (the planner node plays 2 circles)", file=sys.stderr)
        return 2
    problem = timing_problem(args.plan_dt, args.contact_guard)
    if problem:
        print(f"{prog}: {problem} (--plan-dt / --contact-guard)", file=sys.stderr)
        return 2
    if not 0 <= args.stall_stop <= 100:
        print(f"{prog}: --stall-stop wants a count in [0, 100] (0: off), got {args.stall_stop}", file=sys.stderr)
        return 2
    cost = CostParams(v_scale=jnp.array([args.ego_speed, args.rival_speed]),
                      alat_dev=jnp.array(alat_dev * (3 - len(alat_dev)))[:n_cars])
    game = RacingGame(n_cars=n_cars, horizon=args.horizon, dt=args.plan_dt, stall_stop=SCENARIO_STALL_STOP,
                      lane_toll=args.lane_toll == "all")  # the rival's
    ego_cost, ego_game = cost, game._replace(contact_guard=args.contact_guard, stall_stop=args.stall_stop,
                                             lane_toll=args.lane_toll is not None)
    if args.ego_circles != 2:
        off, rad = footprint_cover(args.ego_circles, game.vehicle)
        ego_cost = cost._replace(prox_offset=off, prox_radius=rad)
        ego_game = ego_game._replace(prox_circles=args.ego_circles)
    ctx = EvalContext(n_cars, ego_cost, args.checkpoint_dir, "noisy" if args.setting == "noisy_data" else "")
    try:
        if args.setting == "bc_rival":
            rival = closed(bc_rival(game, ctx))  # the drawn theta unused
        else:
            rival = game_policy(game, 1, None, cost)
        egos = build_egos(methods, ego_game, ctx)
    except MethodUnavailable as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return 2

    steps = int(round(args.duration / DT))
    q0s, thetas, blocks = draw_trials(args.seed, args.trials, track, args.setting, n_cars, lane_range, args.start,
                                      args.rival_speed)
    q0s = q0s.astype(jnp.result_type(float))
    thetas = thetas.astype(q0s.dtype)
    config = {k: v for k, v in vars(args).items() if k not in ("json", "no_progress")}
    config.update(steps=steps, dt=DT, n_cars=n_cars, block_range=BLOCK_RANGE[args.setting],
                  ego_weights=ego_weights(n_cars).tolist(), rival="fixed-weight game" if args.setting != "bc_rival" else "e2e_bc",
                  scenario_stall_stop=SCENARIO_STALL_STOP)  # the rival's and the expert's rule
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

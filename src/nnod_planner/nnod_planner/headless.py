"""nnod-headless-race: a race of game-playing cars on the pure-JAX core, no ROS.

Example: nnod-headless-race --track default --duration 20 --seed 0
The ego plays the game with its option weights (or NOD opinions with --opinion nod); every
rival plays a fixed-weight game with block weight --rival-block-weight. Prints the paper's
per-race outcomes and, with --json, writes them with the trajectories' summary.
"""
from __future__ import annotations
# JAX and the core are imported inside the functions that use them: main() sets JAX's precision
# and cache (race_sim.jax_setup.configure) before the first JAX import.

import argparse
import sys
import time

from race_sim.timing import DT

from .defaults import CONTACT_GUARD, EGO_V_SCALE, HORIZON, PLAN_DT, RIVAL_BLOCK, RIVAL_V_SCALE, SCENARIO_STALL_STOP, STALL_STOP


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="nnod-headless-race", description=__doc__.split("\n")[0])
    ap.add_argument("--track", default="default", help="default | thunderhill | a TUMFTM name | CSV path")
    ap.add_argument("--duration", type=float, default=20.0, help="race length (s)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the randomised start")
    ap.add_argument("--rivals", type=int, default=1, help="number of rivals")
    ap.add_argument("--rival-block-weight", type=float, default=RIVAL_BLOCK)
    ap.add_argument("--ego-speed", type=float, default=EGO_V_SCALE, help="ego's reference-speed scale")
    ap.add_argument("--rival-speed", type=float, default=RIVAL_V_SCALE, help="rivals' reference-speed scale")
    ap.add_argument("--opinion", choices=("fixed", "nod"), default="fixed")
    ap.add_argument("--horizon", type=int, default=HORIZON)
    ap.add_argument("--plan-dt", type=float, default=PLAN_DT, metavar="S", help="seconds per plan step of every game")
    ap.add_argument("--contact-guard", type=float, default=CONTACT_GUARD, metavar="S",
                    help="s of each ego plan checked for contact with a car ahead (0: off; the rivals': off)")
    ap.add_argument("--float32", action="store_true", help="run in float32 (default float64)")
    ap.add_argument("--json", help="write the outcome to this JSON file")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from race_sim.jax_setup import configure

    configure(float64=not args.float32)
    import jax
    import jax.numpy as jnp
    import numpy as np

    from race_sim.runner import random_start, run_race

    from . import nod as nodm
    from . import nod_guard
    from .cli import emit_summary, load_track_or_none
    from .costs import CostParams, default_weights
    from .planner_step import game_policy
    from .racing_game import RacingGame, timing_problem

    problem = timing_problem(args.plan_dt, args.contact_guard)
    if problem:
        print(f"nnod-headless-race: {problem} (--plan-dt / --contact-guard)", file=sys.stderr)
        return 2
    track = load_track_or_none("nnod-headless-race", args.track)
    if track is None:
        return 2
    n = 1 + args.rivals
    v_scale = jnp.array([args.ego_speed] + [args.rival_speed] * args.rivals)
    cost = CostParams(v_scale=v_scale)
    theta = jnp.asarray(default_weights(n, args.rival_block_weight))
    rival_game = RacingGame(n_cars=n, horizon=args.horizon, dt=args.plan_dt, stall_stop=SCENARIO_STALL_STOP)
    ego_game = rival_game._replace(opinion=args.opinion, contact_guard=args.contact_guard, stall_stop=STALL_STOP)
    nod_p = None
    if args.opinion == "nod":
        from .costs import option_mask

        nod_p = nod_guard.break_indecision(nodm.default_params(n, 4), option_mask(n))
    policies = (game_policy(ego_game, 0, theta, cost, nod_p),) + tuple(
        game_policy(rival_game, k, theta, cost) for k in range(1, n))
    q0 = random_start(jax.random.PRNGKey(args.seed), track, n)
    steps = int(round(args.duration / DT))
    t0 = time.perf_counter()
    res = run_race(track, q0, policies, steps)
    jax.block_until_ready(res.q)
    wall = time.perf_counter() - t0
    o = res.outcome
    out = {
        "track": args.track, "seed": args.seed, "duration_s": args.duration, "cars": n,
        "safe": bool(o.safe), "overtook": bool(o.overtook),
        "end_leading_distance_m": float(o.leading_distance),
        "collided": bool(o.collided), "off_track": bool(o.off_track), "overtakes": int(o.overtakes),
        "start_gap_m": float(res.position[0, 1] - res.position[0, 0]),
        "ego_mean_speed_mps": float(np.mean(np.asarray(res.q[:, 0, 3]))),
        "wall_s": round(wall, 2),
    }
    emit_summary(out, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())

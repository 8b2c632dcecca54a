"""Passing from a settled following state (2026-12-22).

In the endurance lap no game-based ego ever passes a rival it has settled behind, while in the
20 s races it passes 30-60 % of the same kind of rival (those start with the cars at random
speeds and offsets). This measures the skill the endurance lap rewards: the rival is drawn as
in the id evaluation (trials.draw_trials: block U[0, 30], one lane preference) but the start is
settled: the rival on the racing line at its own target speed (0.55 v_ref), the ego
`follow_gap` (10 m) behind it on the racing line at the rival's speed. Races of DURATION s;
a pass = safe and ahead at the end (the paper's overtake). Variants change only the ego's
planner (its game's cost parameters / horizon / the rival block it assumes); the rival is the
same in every variant.

  .venv/bin/python docs/results/experiments/follow_pass.py TRACK N [VARIANT ...]
"""
import json
import pathlib
import sys
import time

from race_sim.jax_setup import configure

configure()
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from nnod_planner.costs import CostParams, default_weights, footprint_cover  # noqa: E402
from nnod_planner.defaults import RIVAL_V_SCALE  # noqa: E402
from nnod_planner.evaluation.methods import EGO_OVERTAKE_WEIGHT  # noqa: E402
from nnod_planner.evaluation.trials import draw_trials  # noqa: E402
from nnod_planner.planner_step import game_policy  # noqa: E402
from nnod_planner.racing_game import RacingGame  # noqa: E402
from nnod_planner.scenario import settled_start  # noqa: E402
from race_sim import track as trk  # noqa: E402
from race_sim.runner import closed, run_race  # noqa: E402
from race_sim.timing import DT  # noqa: E402

HERE = pathlib.Path(__file__).parent
SEED = 21  # not an evaluation (0), validation (7) or dev (11) seed
DURATION = 30.0
BASE = CostParams(v_scale=jnp.array([0.7, RIVAL_V_SCALE]))

VARIANTS = {
    "base": dict(),
    "circles3.0": dict(cost=dict(prox_radius=1.2, prox_offset=1.5)),  # d_safe 3.8 -> 3.0 m (not a cover)
    "cover3": dict(circles=3),  # an exact cover by 3 circles, the same 0.6 m margin: d_safe 3.2 m
    "cover4": dict(circles=4),  # 4 circles: d_safe 2.96 m
    "assume_block3": dict(block=3.0),
    "h31": dict(horizon=31),
    "overtake4": dict(overtake=4.0),
    "gap6.3": dict(gap=6.3),  # the start already on the proximity hinge, as a long-settled follower
    "gap6.3_60s": dict(gap=6.3, duration=60.0),
    "h41_gap6.3_60s": dict(horizon=41, gap=6.3, duration=60.0),  # a 4.1 s plan: long enough to see a pass end
    "block3_gap6.3_60s": dict(block=3.0, gap=6.3, duration=60.0),
    # 21 plan steps of 0.2 s: horizon 41's 4.1 s of preview at horizon 21's solve cost
    "dt0.2_gap6.3_60s": dict(plan_dt=0.2, gap=6.3, duration=60.0),
    "dt0.2_guard1_gap6.3_60s": dict(plan_dt=0.2, guard=1.0, gap=6.3, duration=60.0),  # + planner_step.planned_contact
}


def settled_starts(track, n, gap=None):
    """q0 [n, 2, 4]: trial t's rival from draw_trials, the start made settled `gap` m behind it
    (scenario.settled_start; None: its 10 m)."""
    q0s, thetas, blocks = draw_trials(SEED, n, track, "id", 2)
    q0s = jax.vmap(lambda q: settled_start(track, q, gap, RIVAL_V_SCALE))(q0s)
    return q0s, thetas, np.asarray(blocks)


def run_variant(track, n, name):
    spec = VARIANTS[name]
    q0s, thetas, _ = settled_starts(track, n, spec.get("gap"))
    cost = BASE._replace(**spec.get("cost", {}))
    n_c = spec.get("circles", 2)
    if n_c != 2:
        off, rad = footprint_cover(n_c)
        cost = cost._replace(prox_offset=off, prox_radius=rad)
    game = RacingGame(n_cars=2, horizon=spec.get("horizon", 21), dt=spec.get("plan_dt", DT), prox_circles=n_c,
                      contact_guard=spec.get("guard", 0.0))
    theta = default_weights(2, spec.get("block", 30.0))
    theta[0, 0] = spec.get("overtake", EGO_OVERTAKE_WEIGHT)
    ego = closed(game_policy(game, 0, theta, cost))
    rival = game_policy(RacingGame(n_cars=2, horizon=21), 1, None, BASE)
    steps = int(round(spec.get("duration", DURATION) / DT))
    t0 = time.time()
    out = jax.jit(jax.vmap(lambda q0, th: run_race(track, q0, (ego, rival), steps, params=(th, th))))(q0s, thetas)
    o = jax.tree.map(np.asarray, out.outcome)
    lead = np.asarray(out.position[:, :, 0] - out.position[:, :, 1])  # [n, steps+1]
    first = [int(np.argmax(l > 0)) if (l > 0).any() else -1 for l in lead]
    return dict(safe=o.safe.tolist(), overtook=o.overtook.tolist(), collided=o.collided.tolist(),
                off_track=o.off_track.tolist(), lead_end=o.leading_distance.round(2).tolist(),
                first_ahead_tick=first, wall_s=round(time.time() - t0, 1))


def main():
    name, n = sys.argv[1], int(sys.argv[2])
    variants = sys.argv[3:] or list(VARIANTS)
    track = trk.load_track(name)
    blocks = settled_starts(track, n)[2]
    path = HERE / f"follow_pass_{name}.json"
    res = json.loads(path.read_text()) if path.exists() else {}
    res["blocks"] = blocks.round(2).tolist()
    for v in variants:
        r = run_variant(track, n, v)
        res[v] = r
        print(f"{name} {v:14s} SR {np.mean(r['safe']):.2f} OR {np.mean(r['overtook']):.2f} "
              f"coll {sum(r['collided'])} off {sum(r['off_track'])} mean lead {np.mean(r['lead_end']):6.1f} m "
              f"({r['wall_s']} s)", flush=True)
        path.write_text(json.dumps(res))


if __name__ == "__main__":
    main()

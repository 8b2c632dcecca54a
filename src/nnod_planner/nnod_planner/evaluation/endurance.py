"""nnod-endurance: the paper's endurance race, one full lap against a stream of rivals.

Example: nnod-endurance --track thunderhill --method neural_nod

The ego starts on the start line with one rival `--spawn-gap` m ahead. Whenever the ego
leads the rival by more than `--pass-margin` m (an overtake), the rival is removed and a new
one spawns `--spawn-gap` m ahead of the ego on the racing line; the ego's opinions and warm
start are reset then (policy init; with a trained Neural NOD that is the z_0 network). The lap
ends when the ego has driven one lap length. Reports lap time, overtakes and crashes (rising
edges of ego collisions and of ego off-track) and writes a speed-profile PNG: into --out-dir
if given, else beside --json, else into a new run folder runs/endurance_<track>_<method>_<UTC
time>/ under the cwd (never over the shipped docs/results figures by default; `make eval` names
docs/results explicitly). A lap that ends early says why (`ended`: lap, stalled or max_time); `crash_events` lists when (sim s) and where
(progress, m) each crash began; and,
for a stall, where and how (`stall`: sim time, progress, speed, lateral offset, collided /
off-track, gap to the rival). The race is race_sim.runner.run_race in chunks of CHUNK ticks (each continuing
the last), respawning with race_sim.race.respawn_passed between ticks (the sim node's rule),
until the lap is done, the ego stalls or --max-time passes.

The rivals: by default every one plays the fixed-weight game blocking with
--rival-block-weight and no lane preference (the hardest rival of the in-distribution range).
With --rival-draw SEED rival k (k = 0 the first, then each respawn) is drawn as the
evaluation's in-distribution rival (`scenario.draw_scenario`: block ~ U[0, 30], one lane
preference), from fold_in(PRNGKey(SEED), k); the summary lists the draws raced.
"""
from __future__ import annotations
# JAX and the core are imported inside the functions that use them: main() sets JAX's precision
# and cache (race_sim.jax_setup.configure) before the first JAX import.

import argparse
import pathlib
import sys
import time

import numpy as np

from ..defaults import CONTACT_GUARD, EGO_V_SCALE, HORIZON, PLAN_DT, RIVAL_BLOCK, RIVAL_V_SCALE, SCENARIO_STALL_STOP, STALL_STOP

CHUNK = 100  # ticks per run_race call
MAX_RIVALS = 64  # --rival-draw: draws made (rival k >= MAX_RIVALS plays the last one)
RESPAWN_JUMP = 20.0  # m: a rival that moves this far in one tick was respawned (it drives < 5 m per tick)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="nnod-endurance", description=__doc__.split("\n")[0])
    ap.add_argument("--track", default="thunderhill", help="default | thunderhill | a TUMFTM name | CSV path")
    ap.add_argument("--method", default="neural_nod", help="a method of nnod_planner.evaluation.methods.METHODS")
    ap.add_argument("--checkpoint-dir")
    ap.add_argument("--horizon", type=int, default=HORIZON)
    ap.add_argument("--plan-dt", type=float, default=PLAN_DT, metavar="S",
                    help=f"seconds per plan step of both games (default {PLAN_DT}; 0.1 is the control period)")
    ap.add_argument("--contact-guard", type=float, default=CONTACT_GUARD, metavar="S",
                    help="the ego's game checks the first S s of its plans for contact with a car ahead "
                         f"(planner_step.planned_contact; default {CONTACT_GUARD}; 0: off; the rivals' games keep it off)")
    ap.add_argument("--spawn-gap", type=float, default=30.0, help="m ahead of the ego where a rival spawns")
    ap.add_argument("--pass-margin", type=float, default=10.0, help="m the ego must lead to retire a rival")
    ap.add_argument("--rival-block-weight", type=float, default=RIVAL_BLOCK)
    ap.add_argument("--rival-draw", type=int, metavar="SEED",
                    help="draw each rival's weights as the in-distribution evaluation does, from SEED "
                         "(default: every rival blocks with --rival-block-weight, no lane preference)")
    ap.add_argument("--lane-toll", nargs="?", const="all", choices=("all", "ego"), default=None,
                    help="take each car's unavoidable lane toll out of the planners' costs (costs.racing_cost's toll; "
                         "off by default): all (the flag alone): every planner (ego and rivals); ego: the ego's planners only "
                         "(docs/results/experiments/lane_toll/README.txt)")
    ap.add_argument("--ego-speed", type=float, default=EGO_V_SCALE)
    ap.add_argument("--rival-speed", type=float, default=RIVAL_V_SCALE)
    ap.add_argument("--start-speed", type=float, default=15.0, help="m/s of both cars at (re)spawn")
    ap.add_argument("--max-time", type=float, default=400.0, help="s; give up after this")
    ap.add_argument("--stall-time", type=float, default=5.0, help="s below 1 m/s after which the lap is a DNF")
    ap.add_argument("--out-dir", help="folder for the PNG (default: beside --json, else a new run "
                                      "folder runs/endurance_<track>_<method>_<time>/)")
    ap.add_argument("--json", help="also write the summary here")
    return ap


def drawn_rivals(inner, track, seed: int, n: int = MAX_RIVALS):
    """(Policy of car 1, draws): rival k is `inner` (a policy of car 1 whose params are its
    weights theta [N, K], e.g. `planner_step.game_policy(game, 1)`) with the weights of draw k,
    `scenario.draw_scenario(fold_in(PRNGKey(seed), k))`. The policy counts respawns itself (a
    jump of its track position by more than RESPAWN_JUMP m) and then starts `inner` afresh, so
    the race must not reset it. draws: dict of arrays [n] (block, lane, inside)."""
    import jax
    import jax.numpy as jnp

    from race_sim.runner import Policy

    from ..scenario import draw_scenario

    sc = jax.vmap(lambda k: draw_scenario(jax.random.fold_in(jax.random.PRNGKey(seed), k), track, 2))(jnp.arange(n))
    thetas = sc["theta_r"].astype(jnp.result_type(float))

    def init(_, q0, track):
        return inner.init(thetas[0], q0, track), jnp.array(0), jnp.asarray(jnp.nan, q0.dtype)

    def act(_, mem, state, track):
        m, k, prev = mem
        pos = state.position[1]
        jumped = jnp.abs(pos - prev) > RESPAWN_JUMP  # False on the first tick (prev NaN)
        k = jnp.minimum(k + jumped.astype(k.dtype), n - 1)
        m = jax.tree_util.tree_map(lambda a, b: jnp.where(jumped, a, b), inner.init(thetas[k], state.q, track), m)
        u, m, info = inner.act(thetas[k], m, state, track)
        return u, (m, k, pos), info

    return Policy(init, act), {k: sc[k] for k in ("block", "lane", "inside")}


def speed_profile_png(path, s, v, t, passes, lap_time, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    a1.plot(s, v, lw=1.2, label="ego speed")
    for k, sp in enumerate(passes):
        a1.axvline(sp, color="tab:green", lw=0.8, alpha=0.7, label="overtake" if k == 0 else None)
    a1.set_ylabel("speed (m/s)")
    a1.legend(loc="lower right")
    a1.set_title(title)
    a2.plot(s, t, lw=1.2)
    a2.set_xlabel("ego progress along the lap (m)")
    a2.set_ylabel("time (s)")
    a2.set_title(f"lap time {lap_time:.1f} s" if lap_time is not None else "lap not finished (DNF)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from race_sim.jax_setup import configure

    configure(float64=True)
    import jax.numpy as jnp

    from race_sim.race import init_race, lap_fraction, respawn_passed, rising
    from race_sim.runner import grid_start, run_race
    from race_sim.timing import DT

    from ..cli import emit_summary, load_track_or_none
    from ..costs import CostParams, default_weights
    from ..planner_step import game_policy
    from ..racing_game import RacingGame, timing_problem
    from .methods import METHODS, EvalContext, MethodUnavailable, method_label

    prog = "nnod-endurance"
    if args.method not in METHODS:
        print(f"{prog}: unknown method {args.method!r}; choose from {', '.join(METHODS)}", file=sys.stderr)
        return 2
    problem = timing_problem(args.plan_dt, args.contact_guard)
    if problem:
        print(f"{prog}: {problem} (--plan-dt / --contact-guard)", file=sys.stderr)
        return 2
    track = load_track_or_none(prog, args.track)
    if track is None:
        return 2
    cost = CostParams(v_scale=jnp.array([args.ego_speed, args.rival_speed]))
    ctx = EvalContext(2, cost, args.checkpoint_dir)
    game = RacingGame(n_cars=2, horizon=args.horizon, dt=args.plan_dt, stall_stop=SCENARIO_STALL_STOP,
                      lane_toll=args.lane_toll == "all")  # the rivals'
    try:
        ego = METHODS[args.method](game._replace(contact_guard=args.contact_guard, stall_stop=STALL_STOP,
                                                 lane_toll=args.lane_toll is not None), 0, ctx)
    except MethodUnavailable as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return 2
    if args.rival_draw is None:
        rival, draws = game_policy(game, 1, default_weights(2, args.rival_block_weight), cost), None
    else:
        rival, draws = drawn_rivals(game_policy(game, 1, None, cost), track, args.rival_draw)
    pols = (ego, rival)

    def between(track, state):  # a passed rival respawns ahead; both policies start afresh then
        state, moved = respawn_passed(track, state, args.pass_margin, args.spawn_gap, args.start_speed)
        # (a drawn rival starts afresh by itself, with the next draw)
        return state, jnp.stack([moved.any(), moved.any() & (draws is None)])

    dt = DT  # the control period (the plan's steps may be longer)
    q0 = grid_start(track, 0.0, jnp.array([0.0, args.spawn_gap]), jnp.zeros(2), jnp.full(2, args.start_speed))
    state = init_race(track, q0)
    mems = tuple(p.init(None, q0, track) for p in pols)
    lap_len = float(track.length)
    n_max = int(args.max_time / dt)
    prog_ego, v_ego, coll, off, resets = [np.zeros(1)], [np.asarray(q0[:1, 3])], [], [], []
    t0 = time.perf_counter()
    done = None  # index of the last tick raced
    for _ in range(0, n_max, CHUNK):
        res = run_race(track, state.q, pols, CHUNK, dt, game.vehicle, start=state, memory=mems, between=between)
        state, mems = res.final, res.memory
        prog_ego.append(np.asarray(res.states.progress[1:, 0]))
        v_ego.append(np.asarray(res.states.q[1:, 0, 3]))
        coll.append(np.asarray(res.events.collision[:, 0]))
        off.append(np.asarray(res.events.off_track[:, 0]))
        resets.append(np.asarray(res.resets[:, 0]))
        s_all, v_all = np.concatenate(prog_ego), np.concatenate(v_ego)
        slow = v_all[1:] < 1.0
        run = np.zeros(len(slow), int)  # consecutive slow ticks up to each tick
        for k in range(len(slow)):
            run[k] = (run[k - 1] + 1 if k else 1) if slow[k] else 0
        ends = np.nonzero((s_all[1:] >= lap_len) | (run * dt >= args.stall_time))[0]
        if len(ends) or len(s_all) - 1 >= n_max:
            done = min(ends[0] if len(ends) else n_max - 1, n_max - 1)
            break
    n = done + 1  # ticks raced
    log_s, log_v = s_all[:n + 1], v_all[:n + 1]
    log_t = np.arange(n + 1) * dt
    lap_time = None
    if log_s[-1] >= lap_len:  # the crossing, interpolated within the last tick
        lap_time = (done + lap_fraction(log_s[-2], log_s[-1], lap_len)) * dt
    stalled = lap_time is None and bool(run[done] * dt >= args.stall_time)
    stall = None
    if stalled:
        from race_sim import track as trk

        e_end = round(float(trk.frenet(track, state.q[0, :2])[1]), 2)  # stalled: where it stands
        stall = {"at_s": round(float((done + 1) * dt), 2), "since_s": round(float((done + 1 - int(run[done])) * dt), 2),
                 "progress_m": round(float(s_all[done + 1]), 1), "speed_mps": round(float(v_all[done + 1]), 3),
                 "lateral_offset_m": e_end, "collided": bool(np.concatenate(coll)[done]),
                 "off_track": bool(np.concatenate(off)[done]),
                 "gap_to_rival_m": round(float(state.position[1] - state.position[0]), 1)}
    c, o = np.concatenate(coll)[:n], np.concatenate(off)[:n]
    c_on, o_on = rising(c, np.r_[False, c[:-1]]), rising(o, np.r_[False, o[:-1]])
    crashes, offs = int(c_on.sum()), int(o_on.sum())
    events = sorted([{"t_s": round(float((k + 1) * dt), 1), "progress_m": round(float(log_s[k + 1]), 1), "kind": kind}
                     for kind, on in (("collision", c_on), ("off_track", o_on)) for k in np.flatnonzero(on)],
                    key=lambda e: e["t_s"])
    passes = [float(x) for x in log_s[1:][np.concatenate(resets)[:n] & (np.arange(n) < done)]]
    wall = time.perf_counter() - t0
    label = method_label(args.method, ctx)
    out = {
        "track": args.track, "method": args.method, "label": label, "lap_length_m": lap_len,
        "lap_time_s": None if lap_time is None else round(float(lap_time), 2),
        "finished": lap_time is not None, "stalled": stalled,
        "ended": "lap" if lap_time is not None else ("stalled" if stalled else "max_time"),
        "stall": stall, "sim_time_s": round(float(log_t[-1]), 1),
        "progress_m": round(float(log_s[-1]), 1), "overtakes": len(passes),
        "crashes": crashes + offs, "collisions": crashes, "off_tracks": offs, "crash_events": events,
        "ego_mean_speed_mps": float(np.mean(log_v)), "wall_s": round(wall, 1), "plan_dt": args.plan_dt,
        "stall_stop": STALL_STOP, "rival_stall_stop": game.stall_stop, "lane_toll": args.lane_toll or "off",
        "rivals": ({"block_weight": args.rival_block_weight, "lane_weight": 0.0} if draws is None else
                   {"draw_seed": args.rival_draw, "raced": [
                       {"block_weight": round(float(draws["block"][k]), 3), "lane_weight": round(float(draws["lane"][k]), 3),
                        "lane": "inside" if bool(draws["inside"][k]) else "outside"}
                       for k in range(min(len(passes) + 1, MAX_RIVALS))]}),
    }
    if args.out_dir:
        out_dir = pathlib.Path(args.out_dir)
    elif args.json:
        out_dir = pathlib.Path(args.json).resolve().parent
    else:
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        out_dir = pathlib.Path("runs") / f"endurance_{pathlib.Path(args.track).stem}_{args.method}_{stamp}"
    if stalled:
        print(f"{prog}: stalled: ego below 1 m/s since sim {stall['since_s']} s (at {stall['progress_m']} m of "
              f"{lap_len:.0f} m, e = {stall['lateral_offset_m']} m, collided={stall['collided']}, "
              f"off_track={stall['off_track']}, rival {stall['gap_to_rival_m']} m ahead)", file=sys.stderr)
    out_dir.mkdir(parents=True, exist_ok=True)
    drawn = "" if args.rival_draw is None else f"_draw{args.rival_draw}"
    png = out_dir / f"endurance_{pathlib.Path(args.track).stem}_{args.method}{drawn}.png"
    speed_profile_png(png, log_s, log_v, log_t, passes, lap_time,
                      f"endurance lap, {args.track}: {label}, {len(passes)} overtakes, {crashes + offs} crashes")
    out["figure"] = str(png)
    emit_summary(out, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())

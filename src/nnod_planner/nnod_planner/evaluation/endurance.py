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
docs/results explicitly). A lap that ends early says why (`ended`: lap, stalled or max_time) and,
for a stall, where and how (`stall`: sim time, progress, speed, lateral offset, collided /
off-track, gap to the rival). A Python loop over jitted policy acts and race steps, since respawns change the
race state.
"""
from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="nnod-endurance", description=__doc__.split("\n")[0])
    ap.add_argument("--track", default="thunderhill", help="default | thunderhill | a TUMFTM name | CSV path")
    ap.add_argument("--method", default="neural_nod", help="a method of nnod_planner.evaluation.eval.METHODS")
    ap.add_argument("--checkpoint-dir")
    ap.add_argument("--horizon", type=int, default=21)
    ap.add_argument("--spawn-gap", type=float, default=30.0, help="m ahead of the ego where a rival spawns")
    ap.add_argument("--pass-margin", type=float, default=10.0, help="m the ego must lead to retire a rival")
    ap.add_argument("--rival-block-weight", type=float, default=30.0)
    ap.add_argument("--ego-speed", type=float, default=0.7)
    ap.add_argument("--rival-speed", type=float, default=0.55)
    ap.add_argument("--start-speed", type=float, default=15.0, help="m/s of both cars at (re)spawn")
    ap.add_argument("--max-time", type=float, default=400.0, help="s; give up after this")
    ap.add_argument("--stall-time", type=float, default=5.0, help="s below 1 m/s after which the lap is a DNF")
    ap.add_argument("--out-dir", help="folder for the PNG (default: beside --json, else a new run "
                                      "folder runs/endurance_<track>_<method>_<time>/)")
    ap.add_argument("--json", help="also write the summary here")
    return ap


def spawn_rival(track, state, gap: float, speed: float):
    """A new rival `gap` m ahead of the ego on the racing line: returns a RaceState whose rival
    entries are fresh (its position = ego position + gap) and whose ego entries are kept."""
    import jax.numpy as jnp

    from race_sim import track as trk

    s_new = jnp.mod(state.s[0] + gap, track.length)
    tp = trk.lookup(track, s_new)
    xy = trk.to_xy(track, s_new, tp.e_race)
    q1 = jnp.stack([xy[0], xy[1], tp.heading, jnp.asarray(speed, xy.dtype)])
    pos_ego = state.position[0]
    return state._replace(
        q=state.q.at[1].set(q1), s=state.s.at[1].set(s_new), progress=state.progress.at[1].set(0.0),
        s_init=state.s_init.at[1].set(pos_ego + gap), collided=state.collided.at[1].set(False),
        off_track=state.off_track.at[1].set(False), overtakes=state.overtakes.at[1].set(0))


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
    import jax
    import jax.numpy as jnp

    from race_sim import track as trk
    from race_sim.race import init_race, race_step
    from race_sim.runner import grid_start

    from ..cli import emit_summary, load_track_or_none
    from ..costs import CostParams, default_weights
    from ..policies import game_policy
    from ..racing_game import RacingGame
    from .eval import METHODS, EvalContext, MethodUnavailable, method_label

    prog = "nnod-endurance"
    if args.method not in METHODS:
        print(f"{prog}: unknown method {args.method!r}; choose from {', '.join(METHODS)}", file=sys.stderr)
        return 2
    track = load_track_or_none(prog, args.track)
    if track is None:
        return 2
    cost = CostParams(v_scale=jnp.array([args.ego_speed, args.rival_speed]))
    ctx = EvalContext(2, cost, args.checkpoint_dir)
    game = RacingGame(n_cars=2, horizon=args.horizon)
    try:
        ego = METHODS[args.method](game, 0, ctx)
    except MethodUnavailable as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return 2
    rival = game_policy(game, 1, default_weights(2, args.rival_block_weight), cost)
    ego_act, rival_act = jax.jit(ego.act), jax.jit(rival.act)
    ego_init, rival_init = jax.jit(ego.init), jax.jit(rival.init)
    step = jax.jit(race_step, static_argnums=(3,))
    respawn = jax.jit(spawn_rival, static_argnums=(2, 3))

    dt = game.dt
    q0 = grid_start(track, 0.0, jnp.array([0.0, args.spawn_gap]), jnp.zeros(2), jnp.full(2, args.start_speed))
    state = init_race(track, q0)
    m_ego, m_riv = ego_init(q0, track), rival_init(q0, track)
    lap_len = float(track.length)
    n_max = int(args.max_time / dt)
    log_s, log_v, log_t, passes = [0.0], [float(q0[0, 3])], [0.0], []
    crashes = offs = 0
    prev_coll = prev_off = False
    lap_time = None
    slow_ticks, stalled = 0, False
    stall = None
    t0 = time.perf_counter()
    for k in range(n_max):
        u0, m_ego = ego_act(m_ego, state, track)
        u1, m_riv = rival_act(m_riv, state, track)
        state, ev = step(track, state, jnp.stack([u0, u1]), dt)
        coll, off = bool(ev.collision[0]), bool(ev.off_track[0])
        crashes += int(coll and not prev_coll)
        offs += int(off and not prev_off)
        prev_coll, prev_off = coll, off
        prog_ego = float(state.progress[0])
        log_s.append(prog_ego)
        log_v.append(float(state.q[0, 3]))
        log_t.append((k + 1) * dt)
        if prog_ego >= lap_len:
            # interpolate the crossing within the last step
            frac = (lap_len - log_s[-2]) / max(prog_ego - log_s[-2], 1e-9)
            lap_time = (k + frac) * dt
            break
        slow_ticks = slow_ticks + 1 if log_v[-1] < 1.0 else 0
        if slow_ticks * dt >= args.stall_time:
            stalled = True
            s_e, e_e = (float(x) for x in trk.frenet(track, state.q[0, :2]))
            stall = {"at_s": round((k + 1) * dt, 2), "since_s": round((k + 1 - slow_ticks) * dt, 2),
                     "progress_m": round(prog_ego, 1), "speed_mps": round(log_v[-1], 3),
                     "lateral_offset_m": round(e_e, 2), "collided": coll, "off_track": off,
                     "gap_to_rival_m": round(float(state.position[1] - state.position[0]), 1),
                     "ego_control": [round(float(c), 3) for c in u0]}
            break
        pos = state.position
        if float(pos[0] - pos[1]) > args.pass_margin:
            passes.append(prog_ego)
            state = respawn(track, state, args.spawn_gap, args.start_speed)
            m_ego, m_riv = ego_init(state.q, track), rival_init(state.q, track)  # opinions reset
    wall = time.perf_counter() - t0
    label = method_label(args.method, ctx)
    out = {
        "track": args.track, "method": args.method, "label": label, "lap_length_m": lap_len,
        "lap_time_s": None if lap_time is None else round(lap_time, 2),
        "finished": lap_time is not None, "stalled": stalled,
        "ended": "lap" if lap_time is not None else ("stalled" if stalled else "max_time"),
        "stall": stall, "sim_time_s": round(log_t[-1], 1),
        "progress_m": round(log_s[-1], 1), "overtakes": len(passes),
        "crashes": crashes + offs, "collisions": crashes, "off_tracks": offs,
        "ego_mean_speed_mps": float(np.mean(log_v)), "wall_s": round(wall, 1),
    }
    if args.out_dir:
        out_dir = pathlib.Path(args.out_dir)
    elif args.json:
        out_dir = pathlib.Path(args.json).resolve().parent
    else:
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        out_dir = pathlib.Path("runs") / f"endurance_{pathlib.Path(args.track).stem}_{args.method}_{stamp}"
    out_dir.mkdir(parents=True, exist_ok=True)
    png = out_dir / f"endurance_{pathlib.Path(args.track).stem}_{args.method}.png"
    speed_profile_png(png, log_s, log_v, log_t, passes, lap_time,
                      f"endurance lap, {args.track}: {label}, {len(passes)} overtakes, {crashes + offs} crashes")
    out["figure"] = str(png)
    if stalled:
        print(f"{prog}: stalled: ego below 1 m/s since sim {stall['since_s']} s (at {stall['progress_m']} m of "
              f"{lap_len:.0f} m, e = {stall['lateral_offset_m']} m, collided={stall['collided']}, "
              f"off_track={stall['off_track']}, rival {stall['gap_to_rival_m']} m ahead)", file=sys.stderr)
    emit_summary(out, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())

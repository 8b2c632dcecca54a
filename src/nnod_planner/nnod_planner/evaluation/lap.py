"""nnod-lap: a headless solo lap (or laps), timed against the car's own limit on the track.

Example: nnod-lap --track thunderhill --method game --json runs/lap/thunderhill.json

The ego starts on the racing line at s = 0 at `--start-speed` and drives `--laps` laps with
the method's policy (nnod_planner.evaluation.methods.METHODS). With `--rivals K`, K fixed-weight
game rivals start 30 m apart ahead of it at `--rival-speed`. The learned methods' networks
take both cars' states, so with --rivals 0 they race a ghost: a game rival half a lap ahead
at the rival speed, which the ego never reaches in a lap.

The limit lap time is the car's physical reference: the track's feasible speed profile
(race_sim.reference: turning radius, |a_lat| <= 5 m/s^2, accel and brake limits) scaled by
`--speed` (the ego's reference-speed scale) and integrated over the racing line. Reports lap
time, its ratio to the limit, mean and minimum speed, off-tracks, stalls (the ego below
0.5 m/s for 1 s or more), minimal-risk fallbacks and stall recoveries (ticks the planner
crept forward: `nnod_planner.stall`), and the sectors (50 m of the centre line) where the
most time was lost, with their likely reason; writes a speed/lap figure.
"""
from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

from ..defaults import PLAN_DT, SCENARIO_STALL_STOP, STALL_STOP

SECTOR_M = 50.0  # m
STALL_SPEED = 0.5  # m/s
STALL_TICKS = 10  # 1 s at 10 Hz


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="nnod-lap", description=__doc__.split("\n")[0])
    ap.add_argument("--track", default="thunderhill",
                    help="default | random:SEED | thunderhill | a TUMFTM name | CSV path")
    ap.add_argument("--method", default="game", help="a method of nnod_planner.evaluation.methods.METHODS")
    ap.add_argument("--rivals", type=int, default=0, help="game rivals ahead of the ego (0: solo)")
    ap.add_argument("--laps", type=int, default=1)
    ap.add_argument("--speed", type=float, default=0.7, help="ego's reference-speed scale")
    ap.add_argument("--rival-speed", type=float, default=0.55)
    ap.add_argument("--start-speed", type=float, default=10.0, help="m/s at the start")
    ap.add_argument("--budget", type=float, default=1.3,
                    help="simulate at most this many times the limit lap time (+ 20 s)")
    ap.add_argument("--checkpoint-dir")
    ap.add_argument("--plan-dt", type=float, default=PLAN_DT, metavar="S",
                    help=f"seconds per plan step of every game (default {PLAN_DT}; 0.1 is the control period)")
    ap.add_argument("--out-dir", default="runs/lap", help="folder of the figure (created)")
    ap.add_argument("--no-figure", action="store_true")
    ap.add_argument("--json", help="also write the summary here")
    return ap


def limit_profile(track, v_scale: float = 1.0):
    """(s [M] centre arc length, v [M] m/s, t_lim [M+1] s) of the car's limit along the
    racing line: the feasible speed scaled by v_scale, and the limit time to reach each
    centre sample (t_lim[M] = the limit lap time)."""
    from race_sim.reference import path_geometry

    _, _, seg = path_geometry(np.asarray(track.xy), np.asarray(track.heading), np.asarray(track.e_race))
    v = v_scale * np.asarray(track.v_ref)
    vm = 0.5 * (v + np.roll(v, -1))
    t = np.concatenate([[0.0], np.cumsum(seg / np.maximum(vm, 1e-6))])
    return np.arange(len(v)) * float(track.ds), v, t


def start_state(track, rivals: int, start_speed: float, ghost: bool):
    """q0 [N, 4]: the ego on the racing line at s = 0, rivals 30 m apart ahead (or a ghost
    half a lap ahead); every car on the racing line, along its heading."""
    import jax.numpy as jnp

    from race_sim import track as trk

    n = 1 + max(rivals, int(ghost))
    gaps = 30.0 * np.arange(n) if rivals else np.array([0.0, 0.5 * float(track.length)])[:n]
    s = jnp.mod(jnp.asarray(gaps), track.length)
    tp = trk.lookup(track, s)
    xy = trk.to_xy(track, s, tp.e_race)
    return jnp.concatenate([xy, tp.heading[:, None], jnp.full((n, 1), start_speed, xy.dtype)], 1)


def _episodes(flags: np.ndarray, min_len: int = 1) -> list[tuple[int, int]]:
    """(start, end) tick ranges where flags [T] is True for at least min_len ticks."""
    out, start = [], None
    for k, f in enumerate(list(flags) + [False]):
        if f and start is None:
            start = k
        elif not f and start is not None:
            if k - start >= min_len:
                out.append((start, k))
            start = None
    return out


def analyse(track, res, v_scale: float, laps: int, dt: float = 0.1) -> dict:
    """Lap metrics of a RaceResult (car 0): lap time vs the limit, speeds, off-tracks,
    stalls, and the sectors with the largest time loss."""
    from race_sim import track as trk

    from ..planner_step import REASONS

    L = float(track.length)
    pos = np.asarray(res.position[:, 0]) - float(res.position[0, 0])
    q = np.asarray(res.q[:, 0])
    v = q[:, 3]
    s_lim, v_lim, t_lim = limit_profile(track, v_scale)
    target = laps * L
    done = np.flatnonzero(pos >= target)
    lap_time = None
    if len(done):
        k = int(done[0])
        frac = (target - pos[k - 1]) / max(pos[k] - pos[k - 1], 1e-9)
        lap_time = (k - 1 + frac) * dt
        end = k
    else:
        end = len(pos) - 1
    limit = laps * float(t_lim[-1])
    off = np.asarray(res.events.off_track[:, 0])[:end]
    stalls = _episodes(v[1:end + 1] < STALL_SPEED, STALL_TICKS)
    offs = _episodes(off)
    s0 = float(res.position[0, 0]) % L
    # Sector analysis on the first lap driven (centre arc length from the start).
    t_car = np.arange(len(pos)) * dt
    mono = np.maximum.accumulate(pos[: end + 1])
    edges = np.arange(0.0, min(mono[-1], L) + 1e-9, SECTOR_M)
    sectors = []
    if len(edges) > 1:
        tc = np.interp(edges, mono, t_car[: end + 1])
        sl = np.interp(np.mod(s0 + edges, L), np.append(s_lim, L), t_lim)
        sl = np.unwrap(sl, period=t_lim[-1])
        s_e, e_e = trk.frenet(track, res.q[: end + 1, 0, :2])
        e_err = np.abs(np.asarray(e_e) - np.asarray(trk.lookup(track, s_e).e_race))
        steer = np.abs(np.asarray(res.u[:end, 0, 1]))
        for a in range(len(edges) - 1):
            ks = np.flatnonzero((mono >= edges[a]) & (mono < edges[a + 1]))
            if len(ks) == 0:
                continue
            loss = float((tc[a + 1] - tc[a]) - (sl[a + 1] - sl[a]))
            mid = np.mod(s0 + 0.5 * (edges[a] + edges[a + 1]), L)
            vl = float(np.interp(mid, s_lim, v_lim, period=L))
            reason = ("stall" if any(st <= ks[-1] and en >= ks[0] for st, en in stalls) else
                      "off track" if off[ks[ks < end]].any() else
                      "off the racing line" if e_err[ks].mean() > 1.0 else
                      "steering at its limit" if (steer[ks[ks < end]] > 0.24).mean() > 0.3 else
                      "below the limit speed" if v[ks].mean() < 0.95 * vl else "")
            sectors.append({"s_m": round(float(mid), 1), "loss_s": round(loss, 2),
                            "mean_speed_mps": round(float(v[ks].mean()), 2),
                            "limit_speed_mps": round(vl, 2),
                            "min_speed_mps": round(float(v[ks].min()), 2), "reason": reason})
    worst = sorted(sectors, key=lambda d: -d["loss_s"])[:5]
    info = res.info[0] if res.info else None  # the ego policy's per-tick StepInfo
    reason = np.asarray(getattr(info, "reason", np.zeros(end, int)))[:end]
    fallbacks = int(np.asarray(getattr(info, "fallback", np.zeros(end, bool)))[:end].sum())
    return {
        "finished": lap_time is not None,
        "lap_time_s": None if lap_time is None else round(lap_time, 2),
        "limit_lap_time_s": round(limit, 2),
        "ratio_to_limit": None if lap_time is None else round(lap_time / limit, 4),
        "progress_m": round(float(pos[end]), 1),
        "mean_speed_mps": round(float(v[: end + 1].mean()), 2),
        "min_speed_mps": round(float(v[20: end + 1].min()) if end > 20 else float(v.min()), 2),
        "off_tracks": len(offs), "stalls": len(stalls), "fallbacks": fallbacks,
        "stall_recoveries": int((reason == REASONS.index("stall_recovery")).sum()),
        "reverse_recoveries": int((reason == REASONS.index("reverse_recovery")).sum()),
        "no_way_forward": int((reason == REASONS.index("no_way_forward")).sum()),
        "stall_at_m": [round(float(pos[st]), 1) for st, _ in stalls],
        "collisions": int(np.asarray(res.events.collision[:end, 0]).sum() > 0),
        "worst_sectors": worst, "_sectors": sectors,
        "_trace": (pos[: end + 1], v[: end + 1], s0),
    }


def figure(path, track, summary: dict, v_scale: float, title: str) -> None:
    """Speed along the lap against the limit profile, and the time lost per sector."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pos, v, s0 = summary["_trace"]
    L = float(track.length)
    s_lim, v_lim, _ = limit_profile(track, v_scale)
    x = np.linspace(0.0, pos[-1], 2000)
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    a1.plot(x, np.interp(np.mod(s0 + x, L), s_lim, v_lim, period=L), lw=1.0, color="0.5",
            label=f"limit x {v_scale:g} (lap {summary['limit_lap_time_s']:.1f} s)")
    lt = summary["lap_time_s"]
    a1.plot(pos, v, lw=1.2, color="tab:blue", label=f"ego ({'lap %.1f s' % lt if lt else 'DNF'})")
    for st in summary["stall_at_m"]:
        a1.axvline(st, color="tab:red", lw=1.0, label="stall")
    a1.set_ylabel("speed (m/s)")
    a1.set_title(title)
    a1.legend(loc="upper right", fontsize=8)
    sec = summary["_sectors"]
    if sec:
        xs = np.arange(len(sec)) * SECTOR_M + 0.5 * SECTOR_M
        a2.bar(xs, [d["loss_s"] for d in sec], width=0.9 * SECTOR_M,
               color=["tab:red" if d["loss_s"] > 0 else "tab:green" for d in sec])
    a2.axhline(0.0, color="k", lw=0.6)
    a2.set_ylabel("time lost (s)")
    a2.set_xlabel("distance driven (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_lap(track, method: str, *, v_scale: float = 0.7, rivals: int = 0, laps: int = 1,
            rival_speed: float = 0.55, start_speed: float = 10.0, budget: float = 1.3,
            checkpoint_dir: str | None = None, horizon: int = 21, plan_dt: float = PLAN_DT):
    """Drive the lap (module docstring). Returns (summary dict, RaceResult, label)."""
    import jax
    import jax.numpy as jnp

    from race_sim.runner import run_race
    from race_sim.timing import DT

    from ..costs import CostParams, default_weights
    from ..planner_step import game_policy
    from ..racing_game import RacingGame
    from .methods import METHODS, EvalContext, MethodUnavailable, method_label

    if method not in METHODS:
        raise MethodUnavailable(f"unknown method {method!r}; choose from {', '.join(METHODS)}")
    ghost = rivals == 0 and method not in ("game", "nod_prior")
    q0 = start_state(track, rivals, start_speed, ghost)
    n = q0.shape[0]
    cost = CostParams(v_scale=jnp.array([v_scale] + [rival_speed] * (n - 1)))
    ctx = EvalContext(n, cost, checkpoint_dir)
    game = RacingGame(n_cars=n, horizon=horizon, dt=plan_dt, stall_stop=SCENARIO_STALL_STOP)  # the rivals'
    ego = METHODS[method](game._replace(stall_stop=STALL_STOP), 0, ctx)
    others = tuple(game_policy(game, k, default_weights(n), cost) for k in range(1, n))
    steps = int(np.ceil((budget * laps * limit_profile(track, v_scale)[2][-1] + 20.0) / DT))
    res = run_race(track, q0, (ego,) + others, steps)
    jax.block_until_ready(res.q)
    return analyse(track, res, v_scale, laps, DT), res, method_label(method, ctx)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from race_sim.jax_setup import configure

    configure(float64=True)
    from ..cli import emit_summary, load_track_or_none
    from .methods import MethodUnavailable

    prog = "nnod-lap"
    if args.laps < 1 or args.rivals < 0 or not (0.0 < args.speed <= 1.0):
        print(f"{prog}: need --laps >= 1, --rivals >= 0 and 0 < --speed <= 1", file=sys.stderr)
        return 2
    from ..racing_game import timing_problem

    problem = timing_problem(args.plan_dt)
    if problem:
        print(f"{prog}: {problem} (--plan-dt)", file=sys.stderr)
        return 2
    track = load_track_or_none(prog, args.track)
    if track is None:
        return 2
    t0 = time.perf_counter()
    try:
        summ, _, label = run_lap(track, args.method, v_scale=args.speed, rivals=args.rivals, laps=args.laps,
                                 rival_speed=args.rival_speed, start_speed=args.start_speed,
                                 budget=args.budget, checkpoint_dir=args.checkpoint_dir, plan_dt=args.plan_dt)
    except MethodUnavailable as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return 2
    out = {"track": args.track, "method": args.method, "label": label, "speed_scale": args.speed,
           "rivals": args.rivals, "laps": args.laps, "lap_length_m": round(float(track.length), 1)}
    out.update({k: v for k, v in summ.items() if not k.startswith("_")})
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    if not args.no_figure:
        d = pathlib.Path(args.out_dir)
        d.mkdir(parents=True, exist_ok=True)
        png = d / f"lap_{pathlib.Path(args.track.replace(':', '_')).stem}_{args.method}_{args.speed:g}.png"
        figure(png, track, summ, args.speed, f"{args.track}: {label}, speed scale {args.speed:g}")
        out["figure"] = str(png)
    emit_summary(out, args.json)
    return 0 if out["finished"] and out["stalls"] == 0 and out["off_tracks"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())

"""Planner benchmark: receding-horizon solves of the opinion-augmented 2-car game on Thunderhill.

Writes docs/benchmarks.json and a table in docs/BENCHMARKS.md. Figures are medians and p99 of
per-solve wall times (block_until_ready), in float64 and float32, with a same-process baseline:
the same game with fixed weights (no NOD) solved by the same code, so the ratio shows what the
opinion states cost. compile_s comes from fresh subprocesses with an empty and then a warm
persistent compilation cache.
Usage: python benchmarks/bench_planner.py --out docs/benchmarks.json --md docs/BENCHMARKS.md
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import subprocess
import sys
import tempfile
import time

from common import merge_json, write_section

ROOT = pathlib.Path(__file__).resolve().parents[1]

FIRST_SOLVE = r"""
import sys, time, os
t0 = time.perf_counter()
from race_sim.jax_setup import configure
configure(float64=True)
import jax, jax.numpy as jnp
from race_sim import track as trk
from race_sim.runner import grid_start
from nnod_planner import nod as nodm
from nnod_planner.costs import default_weights, CostParams
from nnod_planner.racing_game import RacingGame, constant_nod
th = trk.load_track(sys.argv[1])
g = RacingGame(n_cars=2, horizon=21, opinion="nod")
q = grid_start(th, 600.0, jnp.array([0.0, 12.0]), jnp.array([0.5, -0.5]), jnp.array([20.0, 15.0]))
p = nodm.default_params(2, 4)
nod = constant_nod(p._replace(b=jnp.asarray(default_weights(2)) * p.d), 21)
t1 = time.perf_counter()
sol = g.solve(th, q, jnp.asarray(default_weights(2)), g.initial_controls(th, q), CostParams(), nod)
jax.block_until_ready(sol.X)
print("FIRST_SOLVE_S", time.perf_counter() - t1, "IMPORT_S", t1 - t0)
"""


def first_solve_seconds(cache: str, track: str) -> float:
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=cache)
    out = subprocess.run([sys.executable, "-c", FIRST_SOLVE, track], env=env, capture_output=True, text=True, check=True)
    line = [l for l in out.stdout.splitlines() if l.startswith("FIRST_SOLVE_S")][-1]
    return float(line.split()[1])


def stats(xs):
    import numpy as np

    a = np.asarray(xs, float)
    return {"median": round(float(np.median(a)), 3), "p99": round(float(np.percentile(a, 99)), 3),
            "max": round(float(a.max()), 3)}


# (s_ego m, rival gap m, lateral offsets m, speeds m/s) of the benchmark's starts: "moving"
# entering the straight after turn 5, "klgame" the start of KLGame's racing notebook on
# Thunderhill (near s = 2278 m, both cars at rest), where the old planner stalled.
STARTS = {"moving": (600.0, 12.0, (0.5, -0.5), (20.0, 15.0)),
          "klgame": (2278.0, 10.0, (0.0, 0.0), (0.0, 0.0))}


def receding(track, opinion: str, float64: bool, steps: int, start: str = "moving", max_iter: int = 15,
             alat_dev: float = 0.0, stall_stop: int = 0, lane_toll: bool = False):
    """200 receding-horizon solves (at most max_iter ILQ iterations each); the cars move by each
    solve's first controls. alat_dev: the smooth a_lat term's weight, stall_stop the solver's
    stall stop, lane_toll the cost less the lanes' toll (0 / False: the shipped planner, all)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from nnod_planner import nod as nodm
    from nnod_planner.costs import CostParams, default_weights
    from nnod_planner.ilq_game import shift_controls
    from nnod_planner.defaults import PLAN_DT
    from nnod_planner.racing_game import RacingGame, constant_nod
    from race_sim import track as trk
    from race_sim.runner import grid_start
    from race_sim.vehicle import clip_controls, step as joint_step

    dt = jnp.float64 if float64 else jnp.float32
    g = RacingGame(n_cars=2, horizon=21, opinion=opinion, max_iter=max_iter, dt=PLAN_DT,  # the planners' default step
                   stall_stop=stall_stop, lane_toll=lane_toll)
    r = 0.1 / g.dt  # one control period of the plan's steps
    s0, gap, e0, v0 = STARTS[start]
    q = grid_start(track, s0, jnp.array([0.0, gap]), jnp.array(e0), jnp.array(v0)).astype(dt)
    z = jnp.asarray(default_weights(2), dt)
    p = nodm.default_params(2, 4, dtype=dt)
    nod = constant_nod(p._replace(b=z * p.d), 21) if opinion == "nod" else None
    cost = CostParams(v_scale=jnp.array([0.7, 0.5], dt), alat_dev=alat_dev)
    U = g.initial_controls(track, q)
    sol = g.solve(track, q, z, U, cost, nod)  # compile
    jax.block_until_ready(sol.X)
    times, iters, conv = [], [], []
    step = jax.jit(lambda q, u: joint_step(q, clip_controls(q, u), 0.1))
    for _ in range(steps):
        t0 = time.perf_counter()
        sol = g.solve(track, q, z, U, cost, nod)
        jax.block_until_ready(sol.X)
        times.append(1e3 * (time.perf_counter() - t0))
        iters.append(int(sol.iterations))
        conv.append(bool(sol.converged))
        q = step(q, sol.U[0])
        if opinion == "nod":
            zp = g.unpack(sol.X)[1]
            z = zp[0] + r * (zp[1] - zp[0])
        U = shift_controls(sol.U, r)
    assert np.isfinite(np.asarray(q)).all()
    if start == "klgame":
        receding.klgame_end_speed = float(q[0, 3])
    return times, iters, conv


def measure(track, f64: bool, steps: int) -> dict:
    """Opinion-augmented game and the fixed-weight baseline, in one process."""
    import numpy as np

    t_nod, it_nod, cv = receding(track, "nod", f64, steps)
    t_fix, _, _ = receding(track, "fixed", f64, steps)
    t_kl, it_kl, cv_kl = receding(track, "nod", f64, steps, "klgame")
    kl_speed = receding.klgame_end_speed
    t_sm, it_sm, cv_sm = receding(track, "nod", f64, steps, alat_dev=1.0)
    t_ss, it_ss, cv_ss = receding(track, "nod", f64, steps, stall_stop=1)
    t_lt, it_lt, cv_lt = receding(track, "nod", f64, steps, "klgame", lane_toll=True)
    return {
        "klgame_lane_toll_ms": stats(t_lt),
        "klgame_lane_toll_iterations": {"median": float(np.median(it_lt)), "max": int(max(it_lt))},
        "klgame_lane_toll_converged_fraction": round(float(np.mean(cv_lt)), 3),
        "klgame_lane_toll_ego_speed_after_mps": round(receding.klgame_end_speed, 2),
        "stall_stop_1_ms": stats(t_ss),
        "stall_stop_1_iterations": {"median": float(np.median(it_ss)), "max": int(max(it_ss))},
        "stall_stop_1_converged_fraction": round(float(np.mean(cv_ss)), 3),
        "alat_dev_1_ms": stats(t_sm),
        "alat_dev_1_iterations": {"median": float(np.median(it_sm)), "max": int(max(it_sm))},
        "alat_dev_1_converged_fraction": round(float(np.mean(cv_sm)), 3),
        "klgame_start_ms": stats(t_kl),
        "klgame_start_iterations": {"median": float(np.median(it_kl)), "max": int(max(it_kl))},
        "klgame_start_converged_fraction": round(float(np.mean(cv_kl)), 3),
        "klgame_start_ego_speed_after_mps": round(kl_speed, 2),
        "planner_step_ms": stats(t_nod),
        "iterations": {"median": float(np.median(it_nod)), "max": int(max(it_nod))},
        "converged_fraction": round(float(np.mean(cv)), 3),
        "baseline_fixed_weights_ms": stats(t_fix),
        "ratio_to_baseline_median": round(float(np.median(t_nod) / np.median(t_fix)), 3),
    }


def projection_us(track, n=100_000, reps=20):
    import jax
    import jax.numpy as jnp
    import numpy as np

    from race_sim import track as trk

    key = jax.random.PRNGKey(0)
    s = jax.random.uniform(key, (n,), maxval=float(track.length))
    e = jax.random.uniform(jax.random.PRNGKey(1), (n,), minval=-3.0, maxval=3.0)
    xy = trk.to_xy(track, s, e)
    f = jax.jit(lambda xy: trk.frenet(track, xy))
    jax.block_until_ready(f(xy))
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(f(xy))
        ts.append((time.perf_counter() - t0) / n * 1e6)
    return float(np.median(ts))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.json"))
    ap.add_argument("--md", default=str(ROOT / "docs" / "BENCHMARKS.md"))
    ap.add_argument("--track", default="thunderhill")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--precision-only", choices=("float32", "float64"),
                    help="internal: measure one precision in this process and print JSON")
    args = ap.parse_args(argv)
    if args.precision_only:
        f64 = args.precision_only == "float64"
        from race_sim.jax_setup import configure

        configure(float64=f64)
        from race_sim import track as trk

        print("RESULT", json.dumps(measure(trk.load_track(args.track), f64, args.steps)))
        return

    with tempfile.TemporaryDirectory() as cache:
        cold = first_solve_seconds(cache, args.track)
        cached = first_solve_seconds(cache, args.track)

    from race_sim.jax_setup import configure

    configure(float64=True)
    import numpy as np

    from race_sim import track as trk

    track = trk.load_track(args.track)
    res = {"machine": f"{platform.machine()}, {os.cpu_count()} cores", "track": args.track,
           "date": time.strftime("%Y-%m-%d"), "game": "2 cars, horizon 21, max 15 ILQ iterations, warm start",
           "receding_steps": args.steps}
    res["float64"] = measure(track, True, args.steps)
    out = subprocess.run([sys.executable, __file__, "--precision-only", "float32", "--track", args.track,
                          "--steps", str(args.steps)], capture_output=True, text=True, check=True)
    res["float32"] = json.loads([l for l in out.stdout.splitlines() if l.startswith("RESULT")][-1][7:])
    res["planner_step_ms"] = res["float64"]["planner_step_ms"]
    res["iterations"] = res["float64"]["iterations"]
    res["compile_s"] = {"cold": round(cold, 2), "cached": round(cached, 2)}
    res["projection_us"] = round(projection_us(track), 4)
    merge_json(res, args.out)
    rows = ["| figure | float64 | float32 | target |", "|---|---|---|---|"]
    for key, tgt in (("planner_step_ms", "median <= 2, p99 <= 10"), ("baseline_fixed_weights_ms", "-"),
                     ("klgame_start_ms", "-")):
        a, b = res["float64"][key], res["float32"][key]
        rows.append(f"| {key} median / p99 / max | {a['median']} / {a['p99']} / {a['max']} | "
                    f"{b['median']} / {b['p99']} / {b['max']} | {tgt} |")
    rows.append(f"| iterations median / max | {res['float64']['iterations']['median']} / {res['float64']['iterations']['max']} | "
                f"{res['float32']['iterations']['median']} / {res['float32']['iterations']['max']} | <= 15 |")
    rows.append(f"| converged fraction | {res['float64']['converged_fraction']} | {res['float32']['converged_fraction']} | |")
    a, b = res["float64"], res["float32"]
    rows.append(f"| KLGame start (both at rest): iterations median / max, converged, ego speed after | "
                f"{a['klgame_start_iterations']['median']} / {a['klgame_start_iterations']['max']}, "
                f"{a['klgame_start_converged_fraction']}, {a['klgame_start_ego_speed_after_mps']} m/s | "
                f"{b['klgame_start_iterations']['median']} / {b['klgame_start_iterations']['max']}, "
                f"{b['klgame_start_converged_fraction']}, {b['klgame_start_ego_speed_after_mps']} m/s | |")
    rows.append(f"| lane_toll on, KLGame start (not the default: docs/results/experiments/lane_toll/) ms median / p99 / max, "
                f"iterations median, converged, ego speed after | "
                f"{a['klgame_lane_toll_ms']['median']} / {a['klgame_lane_toll_ms']['p99']} / {a['klgame_lane_toll_ms']['max']}, "
                f"{a['klgame_lane_toll_iterations']['median']}, {a['klgame_lane_toll_converged_fraction']}, "
                f"{a['klgame_lane_toll_ego_speed_after_mps']} m/s | "
                f"{b['klgame_lane_toll_ms']['median']} / {b['klgame_lane_toll_ms']['p99']} / {b['klgame_lane_toll_ms']['max']}, "
                f"{b['klgame_lane_toll_iterations']['median']}, {b['klgame_lane_toll_converged_fraction']}, "
                f"{b['klgame_lane_toll_ego_speed_after_mps']} m/s | |")
    rows.append(f"| alat_dev = 1 (not the default: fewer passes, costs.py) ms median / p99 / max, iterations median, converged | "
                f"{a['alat_dev_1_ms']['median']} / {a['alat_dev_1_ms']['p99']} / {a['alat_dev_1_ms']['max']}, "
                f"{a['alat_dev_1_iterations']['median']}, {a['alat_dev_1_converged_fraction']} | "
                f"{b['alat_dev_1_ms']['median']} / {b['alat_dev_1_ms']['p99']} / {b['alat_dev_1_ms']['max']}, "
                f"{b['alat_dev_1_iterations']['median']}, {b['alat_dev_1_converged_fraction']} | |")
    rows.append(f"| stall_stop = 1 (not the default: docs/results/experiments/stall_stop/) ms median / p99 / max, iterations median, converged | "
                f"{a['stall_stop_1_ms']['median']} / {a['stall_stop_1_ms']['p99']} / {a['stall_stop_1_ms']['max']}, "
                f"{a['stall_stop_1_iterations']['median']}, {a['stall_stop_1_converged_fraction']} | "
                f"{b['stall_stop_1_ms']['median']} / {b['stall_stop_1_ms']['p99']} / {b['stall_stop_1_ms']['max']}, "
                f"{b['stall_stop_1_iterations']['median']}, {b['stall_stop_1_converged_fraction']} | |")
    rows.append(f"| NOD / fixed-weight median ratio | {res['float64']['ratio_to_baseline_median']} | {res['float32']['ratio_to_baseline_median']} | |")
    rows.append(f"| compile_s cold / cached (first solve, fresh process) | {cold:.2f} / {cached:.2f} | | <= 10 / <= 2 |")
    rows.append(f"| projection_us per query (10^5 vmapped) | {res['projection_us']} | | |")
    md = (f"## Planner (`benchmarks/bench_planner.py`, {res['date']}, {res['machine']}, track {args.track})\n\n"
          f"Game: {res['game']}, {args.steps} receding-horizon solves; times are wall-clock per solve.\n\n"
          + "\n".join(rows) + "\n")
    write_section("planner", md, args.md)
    print(md)


if __name__ == "__main__":
    main()

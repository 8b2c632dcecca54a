"""The lap table: solo laps of every named track and of seeded random circuits.

Example: python -m nnod_planner.evaluation.lap_table --methods game --scales 0.7,1.0 \
    --random 20 --json docs/results/laps.json

One row per (track, method, speed scale): `lap.run_lap` with --rivals 0. Rows are written to
the JSON file as they finish, and a rerun skips the rows already there (resumable). Each
track has its own array shapes, so each row compiles its own executables; they are freed
after the row (a long table once ran out of JIT code memory).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

from ..defaults import PLAN_DT, STALL_STOP


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="nnod-lap-table", description=__doc__.split("\n")[0])
    ap.add_argument("--methods", default="game")
    ap.add_argument("--scales", default="0.7,1.0", help="ego reference-speed scales")
    ap.add_argument("--tracks", default="named", help="'named' (every track load_track knows by name) or a comma list")
    ap.add_argument("--random", type=int, default=20, help="also random:0 .. random:N-1")
    ap.add_argument("--json", required=True, help="rows file (read first: finished rows are skipped)")
    ap.add_argument("--plan-dt", type=float, default=PLAN_DT, metavar="S",
                    help=f"seconds per plan step of every game (default {PLAN_DT}; 0.1 is the control period); "
                         "rows record it")
    ap.add_argument("--no-progress", action="store_true")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from race_sim.jax_setup import configure

    configure(float64=True)
    import jax
    from race_sim.track import known_tracks, load_track
    from tqdm import tqdm

    from .methods import MethodUnavailable
    from .lap import run_lap

    tracks = known_tracks() if args.tracks == "named" else args.tracks.split(",")
    tracks += [f"random:{k}" for k in range(args.random)]
    methods = args.methods.split(",")
    scales = [float(x) for x in args.scales.split(",")]
    path = pathlib.Path(args.json)
    rows = json.loads(path.read_text())["rows"] if path.is_file() else []
    # a row is done for this run only if it was raced at the same plan step and stall stop (rows
    # without them: 0.1 s, 0)
    done = {(r["track"], r["method"], r["speed_scale"]) for r in rows
            if (r.get("plan_dt", 0.1), r.get("stall_stop", 0)) == (args.plan_dt, STALL_STOP)}
    todo = [(t, m, v) for m in methods for v in scales for t in tracks if (t, m, v) not in done]
    path.parent.mkdir(parents=True, exist_ok=True)
    for t, m, v in tqdm(todo, desc="laps", disable=args.no_progress):
        t0 = time.perf_counter()
        try:
            summ, _, label = run_lap(load_track(t), m, v_scale=v, plan_dt=args.plan_dt)
        except MethodUnavailable as e:
            print(f"nnod-lap-table: {t} {m}: {e}", file=sys.stderr)
            continue
        row = {"track": t, "method": m, "label": label, "speed_scale": v, "plan_dt": args.plan_dt, "stall_stop": STALL_STOP}
        row.update({k: x for k, x in summ.items() if not k.startswith("_")})
        row["wall_s"] = round(time.perf_counter() - t0, 1)
        rows.append(row)
        path.write_text(json.dumps({"rows": rows}, indent=1))
        jax.clear_caches()  # every track's shapes compile anew: free the old executables
        if args.no_progress:
            print(f"{t} {m} {v}: lap {row['lap_time_s']} s (limit {row['limit_lap_time_s']} s), "
                  f"stalls {row['stalls']}, off-tracks {row['off_tracks']}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Evaluation benchmark: `eval_100_races_s`, the wall time of 100 batched 10 s races.

nnod-eval's headless harness (setting id, default track, batch 10, float64) for one method
(default `game`). The compile of the batched race is timed apart (`compile_s`). Merges
`eval_100_races_s` into docs/benchmarks.json and writes its section of docs/BENCHMARKS.md.
Usage: python benchmarks/bench_eval.py [--method game] [--trials 100]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time

from common import merge_json, write_section


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--method", default="game")
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--batch", type=int, default=10)
    args = ap.parse_args(argv)
    from nnod_planner.evaluation.eval import main as eval_main

    with tempfile.TemporaryDirectory() as d:
        out = os.path.join(d, "eval.json")
        cmd = ["--setting", "id", "--methods", args.method, "--trials", str(args.trials), "--batch",
               str(args.batch), "--duration", "10", "--seed", "0", "--json", out, "--no-progress"]
        t0 = time.perf_counter()
        if eval_main(cmd) != 0:
            raise SystemExit("nnod-eval failed")
        total = time.perf_counter() - t0
        rep = json.loads(open(out).read())
    t = rep["methods"][args.method]["timing"]
    scale = 100.0 / args.trials
    res = {"eval_100_races_s": round(t["run_s"] * scale, 1),
           "eval_bench": {"method": args.method, "setting": "id", "trials": args.trials, "batch": args.batch,
                          "race_s": 10.0, "compile_s": round(t["compile_s"], 1), "total_s": round(total, 1),
                          "races_per_s": round(t["races_per_s"], 3), "extrapolated": args.trials != 100,
                          "date": time.strftime("%Y-%m-%d"), "machine": f"{platform.machine()}, {os.cpu_count()} cores",
                          "command": "nnod-eval " + " ".join(cmd[:-3])}}
    merge_json(res)
    write_section("eval", f"## Evaluation (`benchmarks/bench_eval.py`, {res['eval_bench']['date']})\n\n"
                  f"| figure | value | target |\n|---|---|---|\n"
                  f"| eval_100_races_s ({args.method}, id, batch {args.batch}, 10 s races) | {res['eval_100_races_s']} | <= 300 |\n"
                  f"| compile of the batched race (s) | {res['eval_bench']['compile_s']} | |\n"
                  f"| whole command incl. compile (s) | {res['eval_bench']['total_s']} | |")
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()

"""Training-step benchmark: `train_step_ms` of Neural NOD and MLP-IG (issue: learning).

One optimiser step (inverse-game loss, gradient, Adam) on a batch of 16 real expert windows of 10
observed steps (bags/expert, or the two races shipped in benchmarks/data/expert_sample) played over the planners' 21-step horizon
with the paper's 5 x 256 networks (benchmarks/train_step.py), data-parallel over the host
devices `nnod-train` uses here (one per core, `train.host_devices`), with the one-device step
of the game models and E2E-BC (no game, the ratios' baseline) in the same process. Merges `train_step_ms` into
docs/benchmarks.json and writes its section of docs/BENCHMARKS.md.
Usage: python benchmarks/bench_train.py [--repeats 10]
"""
from __future__ import annotations

import argparse
import os
import platform
import time

from common import merge_json, write_section

# Two races of `make models`' expert dataset (nnod-collect --races 2 --seed 0 --duration 20: races
# 0 and 1 of bags/expert), shipped so that a fresh clone measures real windows
SAMPLE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "expert_sample")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--window", type=int, default=10)
    ap.add_argument("--horizon", type=int, default=21)
    ap.add_argument("--data", default=None,
                    help="nnod-collect dataset of real expert windows (default: bags/expert where `make models` "
                         f"made it, else the shipped sample {SAMPLE})")
    args = ap.parse_args(argv)
    if args.data is None:
        args.data = "bags/expert" if os.path.isfile("bags/expert/manifest.json") else SAMPLE
    from race_sim.jax_setup import configure, split_host
    from nnod_planner.learning.steps import host_devices

    n_dev = host_devices(args.batch)  # as nnod-train does: one host device per core
    split_host(n_dev)
    configure(float64=True)
    from train_step import train_step_ms

    kw = dict(batch=args.batch, window=args.window, horizon=args.horizon, repeats=args.repeats, data=args.data)
    r = train_step_ms(models=("neural_nod", "mlp_ig", "e2e_bc"), devices=n_dev, **kw)
    one = train_step_ms(models=("neural_nod", "mlp_ig"), devices=1, **kw) if n_dev > 1 else {}
    base = r["e2e_bc"]["median_ms"]
    res = {}
    for k, v in r.items():
        res[k] = {"median": round(v["median_ms"], 1), "p99": round(v["p99_ms"], 1),
                  "compile_s": round(v["compile_s"], 1), "ratio_to_e2e_bc": round(v["median_ms"] / base, 1)}
        if "warm_median_ms" in v:
            res[k]["warm_start"] = {"median": round(v["warm_median_ms"], 1), "p99": round(v["warm_p99_ms"], 1)}
        if k in one:
            res[k]["one_device"] = {"median": round(one[k]["median_ms"], 1), "p99": round(one[k]["p99_ms"], 1)}
    cfg = r["neural_nod"]
    merge_json({"train_step_ms": {**res, "config": {
        "batch": args.batch, "window": args.window, "horizon": args.horizon, "windows": cfg["windows"],
        "hidden": cfg["hidden"], "max_iter": cfg["max_iter"],
        "restarts": cfg["restarts"], "devices": cfg["devices"], "repeats": args.repeats, "float64": True,
        "date": time.strftime("%Y-%m-%d"), "machine": f"{platform.machine()}, {os.cpu_count()} cores"}}})
    rows = [f"| model | median / p99 ms ({n_dev} device{'s' * (n_dev > 1)}) | with --warm-start | one device, same "
            "process | compile s | median / E2E-BC | target |", "|---|---|---|---|---|---|---|"]
    for k, v in res.items():
        w, o = v.get("warm_start"), v.get("one_device")
        warm = f"{w['median']} / {w['p99']}" if w else "-"
        single = f"{o['median']} / {o['p99']}" if o else "-"
        target = "median <= 180" if k != "e2e_bc" else "baseline"
        rows.append(f"| {k} | {v['median']} / {v['p99']} | {warm} | {single} | {v['compile_s']} | "
                    f"{v['ratio_to_e2e_bc']} | {target} |")
    write_section("train", f"## Training step (`benchmarks/bench_train.py`, {time.strftime('%Y-%m-%d')})\n\n"
                  f"One Adam step on {args.batch} windows ({cfg['windows']}) of {args.window} observed steps over a "
                  f"{args.horizon}-step horizon, 5 x 256 networks, float64, "
                  f"data-parallel over {n_dev} XLA host device(s) (`nnod-train`'s default here: one per core), "
                  f"forward ILQ solve of at most {cfg['max_iter']} iterations x {cfg['restarts']} restarts; "
                  f"{args.repeats} repeats after the compile. Warm start: every window's forward solve "
                  "starts from its equilibrium of the previous step (`nnod-train --warm-start`).\n\n"
                  + "\n".join(rows))
    print("\n".join(rows))


if __name__ == "__main__":
    main()

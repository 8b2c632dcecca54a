"""nnod-collect: randomised expert races recorded as MCAP bags, and the dataset reader.

Example:
  nnod-collect --races 16 --out bags/expert --seed 0 --duration 15 --workers 2
  nnod-collect --races 16 --out bags/noisy --seed 0 --duration 15 --noisy

Race i of dataset `seed` (`races.simulate`) is written as one bag beside the manifest
(`bags`: topics, manifest, the reader); --noisy is the noisy-partial variant (`config`).
Determinism: race i draws everything from fold_in(PRNGKey(seed), i) (and numpy's
default_rng([seed, i]) for the observation model), so a dataset is the same for any
--workers. Resumable: a race whose bag and manifest entry exist is skipped; bags are written
under a temporary name and renamed when complete. Workers are spawned processes (each
compiles once; the persistent JAX cache makes later starts fast).
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Sequence

from race_sim.timing import DT

from ...defaults import HORIZON, PLAN_DT, SCENARIO_STALL_STOP, STALL_STOP
from .bags import bag_name, manifest_path, read_manifest, sha256, write_bag, write_manifest
from .config import CARS, FORMAT, VERSION, CollectConfig
from .races import simulate


def worker_init() -> None:
    from race_sim.jax_setup import configure

    configure(float64=True)


def collect_one(job: tuple) -> dict:
    """Simulate and write race `index`; returns its manifest entry. job = (cfg json, seed,
    index, out dir). Top level so that spawned workers can run it."""
    cfg_json, seed, index, out = job
    cfg = CollectConfig.from_json(cfg_json)
    out = Path(out)
    race = simulate(cfg, seed, index)
    final = out / bag_name(index)
    tmp = out / (bag_name(index) + ".tmp")
    counts = write_bag(tmp, race, cfg, seed, index)
    os.replace(tmp, final)
    return dict(race["meta"], bag=final.name, messages=counts, sha256=sha256(final))


def collect(out: Path, races: int, seed: int, cfg: CollectConfig, workers: int = 1, progress: bool = True) -> dict:
    """Collect races 0..races-1 into `out` (skipping finished ones). Returns the manifest."""
    from tqdm import tqdm

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    m = read_manifest(out)
    cj = cfg.to_json()
    if m is None:
        m = dict(format=FORMAT, version=VERSION, seed=seed, config=cj, cars=list(CARS), dt=DT, races={})
    elif m["seed"] != seed or m["config"] != cj:
        raise ValueError(f"{manifest_path(out)} was made with another seed/config; collect into a new --out "
                         f"(have seed {m['seed']}, asked {seed})")
    todo = [i for i in range(races) if not ((out / bag_name(i)).exists() and bag_name(i) in m["races"])]
    skipped = races - len(todo)
    jobs = [(cj, seed, i, str(out)) for i in todo]
    bar = tqdm(total=races, initial=skipped, desc="nnod-collect", unit="race", disable=not progress)

    def done(entry):
        m["races"][entry["bag"]] = entry
        m["races"] = dict(sorted(m["races"].items()))
        write_manifest(out, m)
        bar.update(1)

    if workers <= 1 or not jobs:
        for j in jobs:
            done(collect_one(j))
    else:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(min(workers, len(jobs)), initializer=worker_init) as pool:
            for entry in pool.imap_unordered(collect_one, jobs):
                done(entry)
    bar.close()
    write_manifest(out, m)
    m["_skipped"] = skipped
    return m


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="nnod-collect", description=__doc__.split("\n")[0])
    ap.add_argument("--races", type=int, required=True, help="number of races (indices 0..N-1)")
    ap.add_argument("--out", required=True, help="dataset folder (bags + manifest.json)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=15.0, help="race length (s)")
    ap.add_argument("--noisy", action="store_true", help="the noisy-partial variant (learning/data/config.py)")
    ap.add_argument("--workers", type=int, default=1, help="parallel processes (spawned)")
    ap.add_argument("--horizon", type=int, default=HORIZON, help="planning horizon of both players (steps)")
    ap.add_argument("--track", default="default")
    ap.add_argument("--plan-dt", type=float, default=PLAN_DT, metavar="S",
                    help="seconds per plan step of both players' games, a whole number of control periods "
                         f"(default {PLAN_DT}; {DT} is the control period)")
    ap.add_argument("--settled-every", type=int, default=0, metavar="K",
                    help="start every K-th race (i %% K == 0) settled: the ego 10 m behind the rival, both on the "
                         "racing line at the rival's speed (scenario.settled_start; default 0: none)")
    ap.add_argument("--stall-stop", type=int, default=SCENARIO_STALL_STOP, metavar="K",
                    help="both players' solves end, not converged, after K consecutive short line-search steps that "
                         f"raised the summed cost (RacingGame.stall_stop; default {SCENARIO_STALL_STOP}, "
                         "defaults.SCENARIO_STALL_STOP: the rule the shipped datasets were collected with and the "
                         f"evaluation's rivals and expert play; the ego planners' default is {STALL_STOP})")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    if a.races < 0 or a.duration <= 0 or a.horizon < 1 or a.settled_every < 0 or not 0 <= a.stall_stop <= 100:
        print("nnod-collect: --races >= 0, --duration > 0, --horizon >= 1, --settled-every >= 0 and --stall-stop "
              "in [0, 100] required",
              file=sys.stderr)
        return 2
    worker_init()
    from ...racing_game import timing_problem
    from .windows import ticks_per_step

    problem = timing_problem(a.plan_dt)
    if problem is None:
        try:
            ticks_per_step(a.plan_dt)
        except ValueError as exc:
            problem = str(exc)
    if problem:
        print(f"nnod-collect: --plan-dt: {problem}", file=sys.stderr)
        return 2
    cfg = CollectConfig(track=a.track, duration=a.duration, horizon=a.horizon, noisy=a.noisy,
                        settled_every=a.settled_every, plan_dt=a.plan_dt, stall_stop=a.stall_stop)
    try:
        m = collect(Path(a.out), a.races, a.seed, cfg, a.workers, progress=not a.quiet)
    except ValueError as exc:
        print(f"nnod-collect: {exc}", file=sys.stderr)
        return 2
    n_safe = sum(r["safe"] for r in m["races"].values())
    print(f"nnod-collect: {len(m['races'])} races in {a.out} ({m['_skipped']} skipped as done), "
          f"{n_safe} safe")
    return 0

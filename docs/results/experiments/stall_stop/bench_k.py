"""Receding solves (bench_planner.receding: 200 solves, float64, Thunderhill, the NOD game) per
ego stall stop K, both benchmark starts, in one process (read the ratios to K = 0).
Usage: python docs/results/experiments/stall_stop/bench_k.py"""
import pathlib
import sys

from race_sim.jax_setup import configure

configure(float64=True)
import numpy as np  # noqa: E402

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[4] / "benchmarks"))
import bench_planner as bp  # noqa: E402
from race_sim import track as trk  # noqa: E402

track = trk.load_track("thunderhill")
for start in ("moving", "klgame"):
    for k in (0, 1, 2, 3):
        t, it, cv = bp.receding(track, "nod", True, 200, start, stall_stop=k)
        end = f", ego speed after {bp.receding.klgame_end_speed:.2f} m/s" if start == "klgame" else ""
        print(f"{start:6s} K={k}: median {np.median(t):.2f} ms, p99 {np.percentile(t, 99):.2f} ms, "
              f"iterations median {np.median(it):.0f} (mean {np.mean(it):.1f}), converged {np.mean(cv):.2f}{end}")

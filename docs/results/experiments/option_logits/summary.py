"""The option-logits probe's table (RULE.txt): per arm, pooled over dev seeds 25-26, safe races and
passes, and the paired won / lost (exact McNemar) against the reference.

  .venv/bin/python docs/results/experiments/option_logits/summary.py
"""
import json
import pathlib

import numpy as np

from nnod_planner.evaluation.metrics import mcnemar

HERE = pathlib.Path(__file__).parent
SEEDS = (25, 26)


def outcomes(arm):
    t = [r for s in SEEDS for r in json.loads((HERE / f"dev{s}_{arm}.json").read_text())["methods"]["neural_nod"]["trials"]]
    return np.array([r["safe"] for r in t]), np.array([r["overtook"] for r in t])


def main():
    ref_safe, ref_over = outcomes("ref")
    print(f"seeds {SEEDS} ({len(ref_safe)} paired trials); passes = races ended ahead")
    for arm in ("ref", "neutral", "game"):
        safe, over = outcomes(arm)
        line = f"  {arm:8s} safe {int(safe.sum()):3d}  passes {int(over.sum()):3d}"
        if arm != "ref":
            mo, ms = mcnemar(ref_over, over), mcnemar(ref_safe, safe)
            line += (f"   passes won {mo['b01']} / lost {mo['b10']} (p = {mo['p']:.2g})"
                     f"   safe won {ms['b01']} / lost {ms['b10']}")
        print(line)


if __name__ == "__main__":
    main()

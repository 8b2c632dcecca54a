"""The option-logits probe's tables (RULE.txt): per arm, pooled over the round's dev seeds (W = 1:
25-26, W = 10: 27-28, W = 100: 29-30, margin: 31-32), safe races and passes, and the paired won / lost (exact McNemar) against
the reference raced on the same trials.

  .venv/bin/python docs/results/experiments/option_logits/summary.py
"""
import json
import pathlib

import numpy as np

from nnod_planner.evaluation.metrics import mcnemar

HERE = pathlib.Path(__file__).parent
ROUNDS = (("W = 1", (25, 26), ("ref", "neutral", "game")), ("W = 10", (27, 28), ("ref", "w10_neutral", "w10_game")),
          ("W = 100 (diagnostic)", (29, 30), ("ref", "w100_neutral")),
          ("margin, W = 10", (31, 32), ("ref", "margin_neutral")))


def outcomes(seeds, arm):
    t = [r for s in seeds for r in json.loads((HERE / f"dev{s}_{arm}.json").read_text())["methods"]["neural_nod"]["trials"]]
    return np.array([r["safe"] for r in t]), np.array([r["overtook"] for r in t])


def main():
    for name, seeds, arms in ROUNDS:
        if all((HERE / f"dev{s}_{a}.json").is_file() for s in seeds for a in arms):
            table(name, seeds, arms)


def table(name, seeds, arms):
    ref_safe, ref_over = outcomes(seeds, "ref")
    print(f"{name}: seeds {seeds} ({len(ref_safe)} paired trials); passes = races ended ahead")
    for arm in arms:
        safe, over = outcomes(seeds, arm)
        line = f"  {arm:12s} safe {int(safe.sum()):3d}  passes {int(over.sum()):3d}"
        if arm != "ref":
            mo, ms = mcnemar(ref_over, over), mcnemar(ref_safe, safe)
            line += (f"   passes won {mo['b01']} / lost {mo['b10']} (p = {mo['p']:.2g})"
                     f"   safe won {ms['b01']} / lost {ms['b10']}")
        print(line)


if __name__ == "__main__":
    main()

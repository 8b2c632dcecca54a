"""The wsup tables (RULE.txt): per dev seed and pooled over seeds 21-22, every ego's SR / passes and
its paired won / lost (exact McNemar) against nn_ref and, for nn_commit, against ig_commit.

  .venv/bin/python docs/results/experiments/wsup/summary.py
"""
import json
import pathlib

import numpy as np

from nnod_planner.evaluation.metrics import mcnemar

HERE = pathlib.Path(__file__).parent
EGOS = [  # (name, file stem, method in it)
    ("nn_ref", "ref", "neural_nod"), ("nn_wsup (W 1)", "wsup", "neural_nod"), ("ig_wsup (W 1)", "wsup", "mlp_ig"),
    ("nn_wsup (W 10)", "wsup10", "neural_nod"), ("ig_wsup (W 10)", "wsup10", "mlp_ig"),
    ("nn_ref_commit", "commit_ref", "nn_commit"),
    ("nn_commit (W 1)", "commit", "nn_commit"), ("ig_commit (W 1)", "commit", "ig_commit"),
    ("nn_commit (W 10)", "commit10", "nn_commit"), ("ig_commit (W 10)", "commit10", "ig_commit"),
]


def outcomes(seed, stem, method):
    p = HERE / f"dev{seed}_{stem}.json"
    if not p.is_file():
        return None
    t = json.loads(p.read_text())["methods"][method]["trials"]
    return np.array([r["safe"] for r in t]), np.array([r["overtook"] for r in t])


def table(seeds):
    got = {}
    for name, stem, m in EGOS:
        runs = [outcomes(s, stem, m) for s in seeds]
        if all(r is not None for r in runs):
            got[name] = tuple(np.concatenate(x) for x in zip(*runs))
    print(f"seeds {', '.join(map(str, seeds))} ({len(seeds) * 50} paired trials)")
    ref = got.get("nn_ref")
    for name, (safe, over) in got.items():
        line = f"  {name:18s} SR {safe.mean():5.0%}  passes {int(over.sum()):3d}"
        if ref is not None and name != "nn_ref":
            s, o = mcnemar(ref[0], safe), mcnemar(ref[1], over)
            line += (f"   vs nn_ref: safe {s['b01']} won / {s['b10']} lost, passes {o['b01']} won / {o['b10']} lost"
                     f" (p = {o['p']:.2g})")
        ig = got.get(name.replace("nn_", "ig_"))
        if name.startswith("nn_commit") and ig is not None:
            o = mcnemar(ig[1], over)
            line += f"; vs {name.replace('nn_', 'ig_')}: passes {o['b01']} / {o['b10']} (p = {o['p']:.2g})"
        print(line)


if __name__ == "__main__":
    table([20])
    table([21, 22])

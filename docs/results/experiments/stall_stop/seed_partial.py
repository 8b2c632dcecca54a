"""Seed an nnod-eval partial with the per-trial results of an earlier run for methods whose races
are unchanged (same config except the ego game planners' stall stop, which these methods do not
use: the expert and the rival keep the scenario's rule, E2E-BC solves nothing). Batch 0 is left
to run afresh: it checks the claim (its trials must equal the old ones).
Usage: seed_partial.py OLD.json NEW.json.partial m1,m2"""
import json, sys
old, part, methods = sys.argv[1], sys.argv[2], sys.argv[3].split(",")
o, p = json.load(open(old)), json.load(open(part))
B = p["config"]["batch"]
for k in set(p["config"]) | set(o["config"]):
    same_models = k == "checkpoint_dir" and {o["config"].get(k), p["config"].get(k)} <= {None, "runs/ship"}  # a copy
    if k not in ("stall_stop", "methods") and not same_models and p["config"].get(k) != o["config"].get(k):
        sys.exit(f"config differs in {k}: {o['config'].get(k)} vs {p['config'].get(k)}")
for m in methods:
    trials = o["methods"][m]["trials"]
    have = p["methods"].setdefault(m, {})
    for first in range(B, len(trials), B):
        if str(first) in have:
            continue
        chunk = trials[first:first + B]
        have[str(first)] = {f: [t[f] for t in chunk] for f in chunk[0] if f not in ("trial", "block_weight")}
    print(f"{m}: seeded {len(have)} batches from {old}")
open(part + ".tmp", "w").write(json.dumps(p)); import os; os.replace(part + ".tmp", part)

"""Apply the stop-37 rule (README.txt) to the dev12/ runs: pooled id + ood safe races and
overtakes per ego and stall stop K, the eligible K and the choice.
Usage: python docs/results/experiments/stall_stop/dev12_choose.py"""
import json
import pathlib

D = pathlib.Path(__file__).with_name("dev12")
METHODS = ("neural_nod", "mlp_ig", "game")
KS = (0, 1, 2, 3)


def counts(k):
    """{method: (safe, overtook, races)} pooled over id and ood."""
    out = {m: [0, 0, 0] for m in METHODS}
    for s in ("id", "ood"):
        runs = json.loads((D / f"{s}_ss{k}.json").read_text())["methods"]
        for m in METHODS:
            t = runs[m]["trials"]
            out[m][0] += sum(bool(x["safe"]) for x in t)
            out[m][1] += sum(bool(x["overtook"]) for x in t)
            out[m][2] += len(t)
    return out


c = {k: counts(k) for k in KS if all((D / f"{s}_ss{k}.json").exists() for s in ("id", "ood"))}
print("K   " + "   ".join(f"{m:>10s} safe / overtook" for m in METHODS))
for k, v in c.items():
    print(f"{k}   " + "   ".join(f"{v[m][0]:>10d} / {v[m][1]:<3d} of {v[m][2]}" for m in METHODS))
eligible = [k for k in c if k > 0 and all(c[k][m][0] >= c[0][m][0] - 1 for m in METHODS)]
choice = max(eligible, key=lambda k: (c[k]["neural_nod"][1], -k)) if eligible else 0
print("eligible:", eligible or "none", "-> K =", choice)

"""Paired comparison of two nnod-eval JSONs (same trials): SR / OR per method, won / lost, McNemar p."""
import json, sys
from math import comb
def mc(b, c):
    n = b + c
    return 1.0 if n == 0 else min(1.0, 2 * sum(comb(n, k) for k in range(min(b, c) + 1)) / 2 ** n)
a, b = (json.load(open(f)) for f in sys.argv[1:3])
for m in a["methods"]:
    if m not in b["methods"]: continue
    ta, tb = a["methods"][m]["trials"], b["methods"][m]["trials"]
    for f in ("safe", "overtook"):
        x = [t[f] for t in ta]; y = [t[f] for t in tb]
        w = sum(1 for i, j in zip(x, y) if j and not i); l = sum(1 for i, j in zip(x, y) if i and not j)
        print(f"{m:12s} {f:8s} A {sum(x)}/{len(x)}  B {sum(y)}/{len(y)}  B won {w} lost {l}  p = {mc(w, l):.3g}")
    print(f"{m:12s} AELD A {a['methods'][m]['metrics']['AELD_mean']:.1f}  B {b['methods'][m]['metrics']['AELD_mean']:.1f}")

"""Paired SR / OR changes (exact McNemar) between two nnod-eval runs of the same trials, the first given as
its .partial file or finished JSON: python pair_trials.py A.json[.partial] B.json neural_nod,mlp_ig,game."""
import json, sys
from math import comb
a=json.load(open(sys.argv[1])); b=json.load(open(sys.argv[2]))["methods"]
def flat(m):
    v=a["methods"][m]
    if "trials" in v:  # a finished run
        return {f: [t[f] for t in v["trials"]] for f in v["trials"][0]}
    out={}
    for k in sorted(v, key=int):
        for f, vals in v[k].items(): out.setdefault(f, []).extend(vals)
    return out
def mcn(x, y):
    b01=sum((not p) and q for p,q in zip(x,y)); b10=sum(p and (not q) for p,q in zip(x,y)); n=b01+b10
    if n==0: return b01,b10,1.0
    k=min(b01,b10); return b01,b10,min(1.0, 2*sum(comb(n,i) for i in range(k+1))/2**n)
for m in sys.argv[3].split(","):
    fa=flat(m); tb=b[m]["trials"]
    assert len(fa["safe"])==len(tb)
    for key in ("safe","overtook"):
        x=fa[key]; y=[t[key] for t in tb]
        w,l,p=mcn(x,y)
        print(f"{m:11s} {'SR' if key=='safe' else 'OR'} {sum(x)} -> {sum(y)} of {len(x)}  won {w} / lost {l}  p = {p:.2g}")
    d=[t['leading_distance']-x for t,x in zip(tb, fa['leading_distance'])]
    print(f"{m:11s} leading distance B - A mean {sum(d)/len(d):+.1f} m")

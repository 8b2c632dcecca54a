"""Paired comparison of two nnod-eval runs on the same trials (a change against a baseline).

Example: python -m nnod_planner.evaluation.compare base.json new.json [--pair neural_nod:mlp_ig]

nnod-eval's own McNemar tests compare methods within one run. This compares run A with run B
(two JSON files of nnod-eval, e.g. the same method before and after a change) trial by trial:
for each method pair (by default every method in both files, each with itself) the SR and OR of
both, the trials B won and lost against A on each (safe / overtook), the exact McNemar p
(`metrics.mcnemar`), and the mean paired difference of the end-time leading distance (m, B - A)
with a seeded percentile-bootstrap 95 % interval. The runs must have drawn the same trials
(setting, seed, trial count, track, start, race length, rival draws): otherwise it refuses (exit 2).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np

from .metrics import bootstrap_mean_interval, mcnemar

# config fields of nnod-eval that decide which trials were drawn and how long they ran
DRAW_KEYS = ("setting", "seed", "trials", "track", "start", "duration", "n_cars", "rival_speed", "rival_lane",
             "block_range")
# what a key absent from an older run's config meant then (runs from before --start drew random starts)
OLD_DEFAULTS = {"start": "random"}


class CompareError(ValueError):
    """The two runs cannot be paired (the message says why)."""


def load_run(path: str) -> dict:
    p = pathlib.Path(path)
    try:
        doc = json.loads(p.read_text())
    except FileNotFoundError:
        raise CompareError(f"{path}: no such file") from None
    except ValueError as e:
        raise CompareError(f"{path}: not JSON ({e})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("methods"), dict) or "config" not in doc:
        raise CompareError(f"{path}: not an nnod-eval result (no config / methods)")
    return doc


def check_paired(a: dict, b: dict) -> None:
    """Raise CompareError unless runs a and b drew the same trials."""
    ca, cb = ({k: run["config"].get(k, OLD_DEFAULTS.get(k)) for k in DRAW_KEYS} for run in (a, b))
    diff = [k for k in DRAW_KEYS if ca[k] != cb[k]]
    if diff:
        raise CompareError("the runs drew different trials: " + ", ".join(f"{k} {ca[k]!r} vs {cb[k]!r}" for k in diff))


def _column(run: dict, method: str, field: str) -> np.ndarray:
    try:
        trials = sorted(run["methods"][method]["trials"], key=lambda t: t["trial"])
        return np.asarray([t[field] for t in trials])
    except (KeyError, TypeError) as e:
        raise CompareError(f"method {method!r}: per-trial results without {e} (not an nnod-eval result)") from None


def compare_pair(a: dict, ma: str, b: dict, mb: str, seed: int = 0) -> dict:
    """Method ma of run a against method mb of run b, trial by trial -> dict (module docstring)."""
    for run, m, name in ((a, ma, "A"), (b, mb, "B")):
        if m not in run["methods"]:
            raise CompareError(f"run {name} has no method {m!r} (it has {', '.join(run['methods'])})")
    out = {"A": ma, "B": mb, "n": int(len(_column(a, ma, "safe")))}
    for key, field in (("SR", "safe"), ("OR", "overtook")):
        xa, xb = _column(a, ma, field).astype(bool), _column(b, mb, field).astype(bool)
        t = mcnemar(xa, xb)
        out[key] = {"A": float(xa.mean()), "B": float(xb.mean()), "won": t["b01"], "lost": t["b10"], "p": t["p"]}
    d = _column(b, mb, "leading_distance").astype(float) - _column(a, ma, "leading_distance").astype(float)
    out["leading_distance_diff"] = {"mean": float(d.mean()), "ci95": list(bootstrap_mean_interval(d, seed=seed))}
    return out


def format_row(r: dict) -> str:
    sr, o, ld = r["SR"], r["OR"], r["leading_distance_diff"]
    name = r["A"] if r["A"] == r["B"] else f"{r['A']} -> {r['B']}"
    return (f"{name:28s} SR {100 * sr['A']:5.1f} -> {100 * sr['B']:5.1f} % (won {sr['won']} / lost {sr['lost']}, "
            f"p = {sr['p']:.2g})   OR {100 * o['A']:5.1f} -> {100 * o['B']:5.1f} % (won {o['won']} / lost {o['lost']}, "
            f"p = {o['p']:.2g})   leading distance B - A {ld['mean']:+.1f} m [{ld['ci95'][0]:+.1f}, {ld['ci95'][1]:+.1f}]")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m nnod_planner.evaluation.compare", description=__doc__.split("\n")[0])
    ap.add_argument("a", help="nnod-eval JSON of the baseline run (A)")
    ap.add_argument("b", help="nnod-eval JSON of the other run (B), on the same trials")
    ap.add_argument("--pair", action="append", default=[], metavar="MA:MB",
                    help="compare method MA of A with MB of B (repeatable; default: every method in both, with itself)")
    ap.add_argument("--json", help="also write the comparison here")
    args = ap.parse_args(argv)
    try:
        a, b = load_run(args.a), load_run(args.b)
        check_paired(a, b)
        pairs = [tuple(p.split(":", 1)) if ":" in p else (p, p) for p in args.pair] or \
            [(m, m) for m in a["methods"] if m in b["methods"]]
        if not pairs:
            raise CompareError("the runs share no method; name the pairs with --pair MA:MB")
        rows = [compare_pair(a, ma, b, mb) for ma, mb in pairs]
    except CompareError as e:
        print(f"compare: {e}", file=sys.stderr)
        return 2
    cfg = a["config"]
    print(f"A = {args.a}\nB = {args.b}\n{rows[0]['n']} paired trials: setting {cfg.get('setting')}, seed "
          f"{cfg.get('seed')}, track {cfg.get('track')}, {cfg.get('duration')} s; exact McNemar tests, "
          f"won / lost = trials where only B / only A succeeded")
    for r in rows:
        print(format_row(r))
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps({"A": args.a, "B": args.b, "pairs": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

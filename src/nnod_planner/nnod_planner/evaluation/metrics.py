"""The paper's evaluation metrics from per-race outcomes (pure numpy).

Per race (race_sim.race.RaceOutcome, one entry per trial):
  safe      the ego never collided and never left the track
  overtook  safe, started behind rival 1 and leads it at the end
  leading_distance  ego minus rival-1 track position at the end (m; > 0: the ego leads)
Over n trials:
  SR   = N_safe / n                       safe rate
  OR   = N_overtake / n                   overtaking rate (paper: N_overtake / N_trial)
  AELD = mean and std of leading_distance (m), over all trials
95 % intervals: Wilson score intervals for SR and OR, a seeded percentile bootstrap for the
AELD mean. Collisions and off-tracks are counted apart (a race can have both).
"""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

Z95 = 1.959963984540054  # standard normal quantile of 0.975


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial rate k / n (two-sided, default 95 %).
    Returns (low, high) in [0, 1]; (0, 1) when n = 0."""
    if n <= 0:
        return (0.0, 1.0)
    if not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    p = k / n
    z2 = z * z
    den = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


def bootstrap_mean_interval(x, seed: int = 0, n_boot: int = 2000, level: float = 0.95) -> tuple[float, float]:
    """Percentile-bootstrap interval of the mean of x [n] (deterministic for a given seed).
    Returns (nan, nan) for an empty sample."""
    x = np.asarray(x, float).ravel()
    if x.size == 0:
        return (math.nan, math.nan)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(n_boot, x.size))
    means = x[idx].mean(axis=1)
    a = (1.0 - level) / 2.0
    lo, hi = np.quantile(means, [a, 1.0 - a])
    return (float(lo), float(hi))


def mcnemar(a, b) -> dict:
    """Exact McNemar test of paired binary outcomes a, b [n] (the same trials): b01 = trials
    where a fails and b succeeds, b10 the reverse; p = two-sided binomial probability of a
    split at least as uneven as (b01, b10) under p = 1/2. -> dict(b01, b10, p)."""
    a = np.asarray(a, bool).ravel()
    b = np.asarray(b, bool).ravel()
    if a.shape != b.shape:
        raise ValueError("paired outcomes must have the same length")
    b01, b10 = int(np.sum(~a & b)), int(np.sum(a & ~b))
    n, k = b01 + b10, min(b01, b10)
    if n == 0:
        return {"b01": 0, "b10": 0, "p": 1.0}
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return {"b01": b01, "b10": b10, "p": min(1.0, 2.0 * tail)}


def race_metrics(outcomes: Mapping[str, np.ndarray], seed: int = 0) -> dict:
    """SR, OR, AELD (with 95 % intervals) and event counts from per-trial outcome arrays.

    Args:
      outcomes: mapping with arrays [n] for "safe", "overtook", "leading_distance", and
        optionally "collided", "off_track" (bool) and "overtakes" (int).
      seed: seed of the AELD bootstrap.
    Returns: a JSON-ready dict (rates in [0, 1], distances in m).
    """
    safe = np.asarray(outcomes["safe"], bool).ravel()
    overtook = np.asarray(outcomes["overtook"], bool).ravel()
    lead = np.asarray(outcomes["leading_distance"], float).ravel()
    n = safe.size
    if overtook.size != n or lead.size != n:
        raise ValueError("outcome arrays must have the same length")
    if np.any(overtook & ~safe):
        raise ValueError("an unsafe race cannot count as an overtake (paper's definition)")
    n_safe, n_ov = int(safe.sum()), int(overtook.sum())
    out = {
        "n_trials": n,
        "n_safe": n_safe,
        "n_overtake": n_ov,
        "SR": n_safe / n if n else math.nan,
        "SR_ci95": list(wilson_interval(n_safe, n)),
        "OR": n_ov / n if n else math.nan,
        "OR_ci95": list(wilson_interval(n_ov, n)),
        "AELD_mean": float(lead.mean()) if n else math.nan,
        "AELD_std": float(lead.std(ddof=1)) if n > 1 else (0.0 if n == 1 else math.nan),
        "AELD_ci95": list(bootstrap_mean_interval(lead, seed)),
        "n_collided": int(np.asarray(outcomes.get("collided", np.zeros(n, bool)), bool).sum()),
        "n_off_track": int(np.asarray(outcomes.get("off_track", np.zeros(n, bool)), bool).sum()),
    }
    if "overtakes" in outcomes:
        out["passes_total"] = int(np.asarray(outcomes["overtakes"]).sum())
    return out


def format_row(name: str, m: dict) -> str:
    """One table line: method, SR, OR (percent with 95 % CI), AELD mean +- std, crash counts."""
    def pct(r, ci):
        return f"{100 * r:5.1f} [{100 * ci[0]:4.1f},{100 * ci[1]:5.1f}]"

    return (f"{name:<12} {pct(m['SR'], m['SR_ci95'])}  {pct(m['OR'], m['OR_ci95'])}  "
            f"{m['AELD_mean']:7.1f} +- {m['AELD_std']:5.1f}  {m['n_collided']:4d} {m['n_off_track']:4d}  {m['n_trials']:4d}")


TABLE_HEADER = (f"{'method':<12} {'SR % [95% CI]':<18}  {'OR % [95% CI]':<18}  {'AELD m mean +- std':<16}  "
                f"{'coll':>4} {'off':>4}  {'n':>4}")

"""Seeded random circuits for lap tests: `load_track("random:SEED")`.

A circuit is a layout like the built-in track's (`default_track`): straights and
constant-radius corners joined by clothoid transitions, so the centre-line curvature is
continuous. Every circuit has

  * 7-11 corners, signed angles summing to one counter-clockwise turn, radii 15-150 m, and
    one hairpin of 150-180 degrees at a 12 m centre-line radius;
  * a half width of 5-6 m, narrowed to 3.5-4 m (a 7-8 m wide track) on one or two
    sections of 100-250 m, with 30 m cosine ramps;
  * no self-intersection (parts more than 80 m apart along the lap stay 10 m clear of each
    other's edges).

A draw that cannot be closed with straights of at least 40 m, that intersects itself, or
whose racing line would be tighter than the car's turning radius is redrawn; the k-th draw
of a seed uses numpy's `default_rng([seed, k])`, so a seed always gives the same circuit.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from . import default_track as dtk

__all__ = ["random_layout", "random_widths", "HAIRPIN_RADIUS", "NARROW_HALF_WIDTH"]

HAIRPIN_RADIUS = 12.0  # m
NARROW_HALF_WIDTH = (3.5, 4.0)  # m
_MAX_DRAWS = 500


def _draw_layout(rng: np.random.Generator):
    """One unclosed layout and the indices of the two straights that close it."""
    n = int(rng.integers(7, 12))
    ang = rng.uniform(30.0, 120.0, n) * np.where(rng.random(n) < 0.7, 1.0, -1.0)
    rad = rng.uniform(15.0, 150.0, n)
    hp = int(rng.integers(n))
    ang[hp], rad[hp] = rng.uniform(150.0, 180.0), HAIRPIN_RADIUS
    pos, neg = ang[ang > 0].sum(), ang[ang < 0].sum()
    ang[ang > 0] *= (360.0 - neg) / pos  # one counter-clockwise turn in all
    if np.any(np.abs(ang) > 190.0):
        return None
    layout = []
    for a, r in zip(ang, rad):
        layout.append(("S", float(rng.uniform(40.0, 300.0))))
        arc = np.deg2rad(abs(a)) * r
        layout.append(("C", float(a), float(r), float(min(0.3 * arc, 20.0))))
    heading = np.concatenate([[0.0], np.cumsum(ang)])[:-1]  # heading (deg) of each straight
    best, pair = 0.0, None
    for i in range(n):
        for j in range(i + 1, n):
            q = abs(np.sin(np.deg2rad(heading[j] - heading[i])))
            if q > best:
                best, pair = q, (2 * i, 2 * j)
    if best < 0.5:
        return None
    return layout, pair


def _self_clear(xy: np.ndarray, ds: float, clearance: float) -> bool:
    sub = xy[:: max(1, int(round(2.0 / ds)))]
    m = len(sub)
    for i, j in cKDTree(sub).query_pairs(clearance):
        if min(abs(i - j), m - abs(i - j)) * 2.0 > 80.0:
            return False
    return True


def random_layout(seed: int):
    """(closed layout, draw index) of circuit `seed` (module docstring)."""
    return random_layout_after(seed, -1)


def random_layout_after(seed: int, after: int):
    """The first valid (closed layout, draw index) of circuit `seed` after draw `after`."""
    for k in range(after + 1, _MAX_DRAWS):
        rng = np.random.default_rng([seed, k])
        d = _draw_layout(rng)
        if d is None:
            continue
        try:
            lay = dtk._closed_layout(d[0], d[1], min_straight=40.0)
        except (ValueError, np.linalg.LinAlgError):
            continue
        c = dtk.centreline(2.0, lay)
        if _self_clear(c.xy, c.ds, 2 * 6.0 + 10.0):
            return lay, k
    raise ValueError(f"random circuit {seed}: no valid draw in {_MAX_DRAWS}")


def random_widths(seed: int, s: np.ndarray, length: float) -> np.ndarray:
    """Half width [M] (m) at arc lengths s [M] of circuit `seed`'s centre line."""
    rng = np.random.default_rng([seed, 10_000])
    w = np.full(len(s), rng.uniform(5.0, 6.0))
    for _ in range(int(rng.integers(1, 3))):
        a, span = rng.uniform(0.0, length), rng.uniform(100.0, 250.0)
        narrow = rng.uniform(*NARROW_HALF_WIDTH)
        d = np.mod(s - a, length)  # distance past the section's start
        ramp = 30.0
        f = np.where(d < ramp, 0.5 - 0.5 * np.cos(np.pi * d / ramp),
                     np.where(d < span - ramp, 1.0,
                              np.where(d < span, 0.5 + 0.5 * np.cos(np.pi * (d - span + ramp) / ramp), 0.0)))
        w = np.minimum(w, w - f * (w - narrow))
    return w

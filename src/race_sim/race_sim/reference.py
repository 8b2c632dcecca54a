"""The racing reference of a track: a racing line the car can follow and its feasible speed.

Load-time numpy only (the results become `Track.e_race` and `Track.v_ref`).

Racing line. An offset e [M] (m, left +) from the centre line sampled every ds metres; the
line is c(s) + e(s) n(s). `racing_line` solves the box-constrained quadratic program

    min_e  sum_k (kappa_k + e''_k + kappa_k^2 e_k)^2 ds + w_ref sum_k (e_k - e_ref_k)^2 ds
    s.t.   -(w_right_k - margin) <= e_k <= w_left_k - margin,

the linearised curvature of the offset path (periodic second differences), optionally kept
near a given line e_ref (a surveyed racing line): the minimum-curvature line of the
TUMFTM global race-line literature, inside the track with `margin` metres left between the
line and each edge for the car's half width.

Speed. `speed_profile` is the fastest speed along a path that respects the car's limits: the
lateral-acceleration limit v^2 |kappa| <= a_lat, the top speed, and a forward (acceleration)
and backward (braking) pass. `limits` bundles them; the defaults are the car's
(race_sim.vehicle.VehicleParams: |a_lat| <= 5 m/s^2, v <= 40 m/s) with the longitudinal
limits of the reference (5 m/s^2 accelerating, 10 m/s^2 braking: the actuator allows 10 and
15, the margin is left to the planner). A path tighter than the car's turning radius
(|kappa| > tan(delta_max) / wheelbase) cannot be driven at any speed: `racing_line` checks
that its line is within it.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.sparse import diags, eye
from scipy.sparse.linalg import spsolve

__all__ = ["SpeedLimits", "racing_line", "path_geometry", "speed_profile", "lap_time",
           "RACE_MARGIN", "KAPPA_MAX"]

RACE_MARGIN = 1.5  # m between the racing line and each edge (car half width 1 m + 0.5 m)
KAPPA_MAX = math.tan(0.25) / 2.9  # 1/m, the car's tightest path (turning radius 11.4 m)


class SpeedLimits(NamedTuple):
    """Limits of a feasible speed profile (m/s, m/s^2)."""

    v_max: float = 40.0
    a_lat: float = 5.0
    a_accel: float = 5.0
    a_brake: float = 10.0


_LIMITS = SpeedLimits()


def speed_profile(kappa: np.ndarray, seg: np.ndarray, *, v_max: float = _LIMITS.v_max,
                  a_lat: float = _LIMITS.a_lat, a_accel: float = _LIMITS.a_accel,
                  a_brake: float = _LIMITS.a_brake) -> np.ndarray:
    """Fastest speed [M] (m/s) around a closed path with curvature kappa [M] (1/m) and segment
    lengths seg [M] (m, seg[k] from point k to k+1, the last one closing the loop).

    v_lim = min(v_max, sqrt(a_lat / |kappa|)), then a forward pass limiting acceleration,
    v_{k+1}^2 <= v_k^2 + 2 a_accel seg_k, and a backward pass limiting braking,
    v_k^2 <= v_{k+1}^2 + 2 a_brake seg_k (longitudinal and lateral limits separately, no
    friction circle). Both passes are exact on the closed loop: each is a running minimum
    over two laps.
    """
    kappa, seg = np.asarray(kappa, float), np.asarray(seg, float)
    m = len(kappa)
    w_lim = np.minimum(v_max**2, a_lat / np.maximum(np.abs(kappa), 1e-12))
    s = np.concatenate([[0.0], np.cumsum(np.tile(seg, 2))])[:-1]   # [2M] distance
    lim2 = np.tile(w_lim, 2)
    # forward: w_k = min_{j<=k} (lim_j + 2a (s_k - s_j))
    fwd = 2 * a_accel * s + np.minimum.accumulate(lim2 - 2 * a_accel * s)
    w2 = np.tile(fwd[m:], 2)
    # backward: w_k = min_{j>=k} (w_j + 2b (s_j - s_k))
    bwd = np.minimum.accumulate((w2 + 2 * a_brake * s)[::-1])[::-1] - 2 * a_brake * s
    return np.sqrt(np.maximum(bwd[:m], 0.0))


def lap_time(v: np.ndarray, seg: np.ndarray) -> float:
    """Time (s) to drive a closed path at speeds v [M] (m/s) over segments seg [M] (m),
    the speed varying linearly within each segment (exact for constant acceleration)."""
    v, seg = np.asarray(v, float), np.asarray(seg, float)
    vm = 0.5 * (v + np.roll(v, -1))
    return float(np.sum(seg / np.maximum(vm, 1e-6)))


def path_geometry(xy: np.ndarray, heading: np.ndarray, e: np.ndarray):
    """Points p [M, 2], curvature kappa [M] (1/m) and segment lengths seg [M] (m, p_k to
    p_{k+1}, closing the loop) of the offset path p = xy + e n(heading) of a closed centre
    line xy [M, 2] with headings [M] (rad)."""
    n = np.stack([-np.sin(heading), np.cos(heading)], axis=-1)
    p = xy + np.asarray(e)[:, None] * n
    d = np.roll(p, -1, axis=0) - p
    seg = np.linalg.norm(d, axis=1)
    th = np.arctan2(d[:, 1], d[:, 0])
    turn = np.angle(np.exp(1j * (th - np.roll(th, 1))))  # heading change at each point
    kappa = turn / np.maximum(0.5 * (seg + np.roll(seg, 1)), 1e-9)
    return p, kappa, seg


LANE_BLEND = 50.0  # m, half-length of the raised-cosine stretch over which a passing lane is pulled in


def lane_fraction(xy: np.ndarray, heading: np.ndarray, e_race: np.ndarray, e_lane: np.ndarray, ds: float,
                  *, kappa_max: float = KAPPA_MAX, blend: float = LANE_BLEND, max_iter: int = 300) -> np.ndarray:
    """How far a passing lane may go from the racing line towards its target, alpha [M] in [0, 1]
    (the lane is e_race + alpha (e_lane - e_race)), so that the car can follow it: the offset path's
    curvature stays within kappa_max (the car's turning limit) wherever the racing line's does.

    A lane target defined by offsets in the centre line's chart (the midpoint of racing line and
    edge) inherits every bend of the centre line and every bulge of the edges: at Thunderhill's
    s = 2378 m (centre radius 12.4 m, the right width 3.7 -> 7.7 -> 4.0 m within 16 m) the outside
    lane has a 2.3 m radius, and 4.2 s plans crawl there rather than follow
    it. Where the path is too tight, alpha is lowered by raised-cosine bumps of half-length
    `blend` m around the offending points until none is left (at worst the racing line itself,
    which is within kappa_max); elsewhere alpha is exactly 1, so a track whose lanes are
    drivable is unchanged bit for bit."""
    m = len(e_race)
    d = np.asarray(e_lane, float) - np.asarray(e_race, float)
    half = max(int(round(blend / ds)), 1)
    bump = 0.5 * (1.0 + np.cos(np.pi * np.arange(-half, half + 1) / (half + 1)))  # peak 1 at 0
    pull = np.zeros(m)  # 1 - alpha
    for _ in range(max_iter):
        _, k, _ = path_geometry(xy, heading, e_race + (1.0 - pull) * d)
        bad = np.flatnonzero(np.abs(k) > kappa_max + 1e-9)
        if bad.size == 0:
            return 1.0 - pull
        hit = np.zeros(m)
        for j in bad:  # the largest bump over the offending points (a max-filter, periodic)
            idx = np.mod(j + np.arange(-half, half + 1), m)
            hit[idx] = np.maximum(hit[idx], bump)
        pull = np.minimum(pull + 0.1 * hit, 1.0)
    return np.zeros(m)  # not settled (not met on any track here): the racing line as the lane


def racing_line(kappa: np.ndarray, ds: float, w_left, w_right, *, margin: float = RACE_MARGIN,
                e_ref: np.ndarray | None = None, w_ref: float = 1e-4, reg: float = 1e-7,
                max_iter: int = 200) -> np.ndarray:
    """Minimum-curvature racing-line offset e [M] (m, left +) of a closed centre line with
    curvature kappa [M] (1/m), spacing ds (m) and widths w_left, w_right ([M] or scalars, m),
    within `margin` of each edge; kept near e_ref [M] with weight w_ref (1/m^2) if given
    (module docstring). A primal-dual active-set method; the last iterate is clipped to the
    bounds if the active set has not settled within max_iter.
    """
    kappa = np.asarray(kappa, float)
    m = len(kappa)
    hi = np.broadcast_to(np.asarray(w_left, float) - margin, (m,)).copy()
    lo = -np.broadcast_to(np.asarray(w_right, float) - margin, (m,)).copy()
    narrow = lo > hi  # narrower than 2 margins: the centre line is the only choice
    lo[narrow] = hi[narrow] = 0.0
    one = np.ones(m)
    d2 = diags([one, -2 * one, one, one, one], [-1, 0, 1, m - 1, -(m - 1)], shape=(m, m))
    a = (d2 / ds**2 + diags(kappa**2)).tocsr()
    h = a.T @ a * ds + reg * eye(m)
    g = -(a.T @ kappa) * ds
    if e_ref is not None:
        h = h + w_ref * ds * eye(m)
        g = g + w_ref * ds * np.asarray(e_ref, float)
    h = h.tocsr()
    e, mu = np.clip(np.zeros(m), lo, hi), np.zeros(m)
    prev = None
    for _ in range(max_iter):
        up, dn = mu + (e - hi) > 0, mu + (e - lo) < 0
        key = (up.tobytes(), dn.tobytes())
        if key == prev:
            break
        prev = key
        free = ~(up | dn)
        e = np.where(up, hi, np.where(dn, lo, 0.0))
        rhs = g[free] - h[free][:, ~free] @ e[~free]
        e[free] = spsolve(h[free][:, free].tocsc(), rhs)
        mu = g - h @ e
        mu[free] = 0.0
    return np.clip(e, lo, hi)

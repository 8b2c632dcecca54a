"""Building a Track at load time (numpy / scipy, not jitted): closed smoothing splines through
surveyed points, the centre line resampled uniformly in arc length, the widths, the racing
line and its feasible speed (race_sim.reference), and the lookup grid of the Frenet map
(race_sim.track_geometry); the built-in default track and the seeded random circuits.
"""
from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy import sparse
from scipy.interpolate import BSpline, make_interp_spline
from scipy.ndimage import distance_transform_edt
from scipy.sparse.linalg import spsolve
from scipy.spatial import cKDTree

from . import circuits
from . import default_track as dtk
from .reference import KAPPA_MAX, lane_fraction, path_geometry, racing_line, speed_profile
from .track_geometry import Track

MIN_POINTS = 8
_DENSE = 0.2       # m, spacing of the dense polylines used at load time
_REF_DS = 1.0      # m, spacing at which the racing line and its speed are computed


class TrackError(ValueError):
    """A track could not be found or read; the message names the file (and line)."""


# ----------------------------------------------------------------------------------------
# numpy: splines, projection (load time only).
# ----------------------------------------------------------------------------------------

def _chord_param(p: np.ndarray) -> np.ndarray:
    """Cumulative chord length [N+1] of a closed polyline p [N, 2] (last entry = perimeter)."""
    seg = np.linalg.norm(np.diff(np.vstack([p, p[:1]]), axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def _fit_closed(p: np.ndarray, smoothing: float | None, knot: float = 2.0, order: int = 3):
    """Periodic cubic spline through/near the closed polyline p [N, 2] in its chord-length
    parameter. smoothing (m) > 0: penalised regression spline (knots every ~knot m, penalty
    on third differences of the coefficients, smoothing length ~ smoothing); None/0:
    interpolating. Returns (BSpline, period)."""
    u = _chord_param(p)
    period, k = u[-1], 3
    n = int(round(period / knot))
    if not smoothing or n < 4 * k:
        spl = make_interp_spline(u, np.vstack([p, p[:1]]), k=k, bc_type="periodic")
        return spl, period
    h = period / n
    t = h * np.arange(-k, n + k + 1)
    b = BSpline.design_matrix(np.clip(u[:-1], 0, period), t, k).tocsc()
    b = (b[:, :n] + sparse.hstack([b[:, n:], sparse.csc_matrix((len(p), n - k))])).tocsc()
    eye = sparse.eye(n, format="csr")
    shift = sparse.eye(n, k=1, format="csr") + sparse.eye(n, k=-(n - 1), format="csr")
    dq = eye
    for _ in range(order):
        dq = (shift - eye) @ dq
    lam = (len(p) / n) * (smoothing / h) ** (2 * order)
    c = spsolve((b.T @ b + lam * (dq.T @ dq)).tocsc(), b.T @ p)
    return BSpline(t, c[np.arange(n + k) % n], k, extrapolate="periodic"), period


class _Curve(NamedTuple):
    """A closed spline curve resampled by arc length."""
    spl: object
    length: float
    s_dense: np.ndarray   # [K+1] arc length at u_dense
    u_dense: np.ndarray   # [K+1] spline parameter

    def u_at(self, s):
        return np.interp(np.mod(s, self.length), self.s_dense, self.u_dense)


def _arc_curve(spl, period) -> _Curve:
    n = max(int(math.ceil(period / 0.05)), 64)
    u = np.linspace(0.0, period, n + 1)
    sp = np.linalg.norm(spl.derivative(1)(u), axis=1)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (sp[1:] + sp[:-1]) * np.diff(u))])
    return _Curve(spl, float(s[-1]), s, u)


def _eval_curve(c: _Curve, s):
    """xy [K, 2], heading [K], curvature [K] at arc lengths s [K]."""
    u = c.u_at(s)
    p, d1, d2 = c.spl(u), c.spl.derivative(1)(u), c.spl.derivative(2)(u)
    heading = np.arctan2(d1[:, 1], d1[:, 0])
    kappa = (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.linalg.norm(d1, axis=1) ** 3
    return p, heading, kappa


class _Polyline(NamedTuple):
    """Dense closed polyline with arc lengths, for nearest-point projection at load time."""
    xy: np.ndarray   # [K, 2]
    s: np.ndarray    # [K]
    length: float

    def project(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(s, e) of points [N, 2]: nearest point on the polyline (e left positive)."""
        k = len(self.xy)
        _, j = cKDTree(self.xy).query(pts)
        best = None
        for off in (-1, 0):
            a_i, b_i = (j + off) % k, (j + off + 1) % k
            a, d = self.xy[a_i], self.xy[b_i] - self.xy[a_i]
            dd = np.maximum(np.sum(d * d, axis=1), 1e-18)
            t = np.clip(np.sum((pts - a) * d, axis=1) / dd, 0.0, 1.0)
            r = pts - a - t[:, None] * d
            dist = np.sum(r * r, axis=1)
            s = self.s[a_i] + t * np.sqrt(dd)
            e = (d[:, 0] * (pts - a)[:, 1] - d[:, 1] * (pts - a)[:, 0]) / np.sqrt(dd)
            if best is None:
                best = [dist, s, e]
            else:
                better = dist < best[0]
                for q, v in zip(best, (dist, s, e)):
                    q[better] = v[better]
        return np.mod(best[1], self.length), best[2]


def _periodic_interp(x, xp, fp, period):
    return np.interp(np.mod(x, period), np.mod(xp, period), fp, period=period)


def _dedup(p: np.ndarray) -> np.ndarray:
    """Indices of p [N, 2] to keep: drops points closer than 0.3 x the median spacing to the
    previous kept point (repeated or stalled samples) and a closing duplicate of p[0]."""
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    tol = 0.3 * float(np.median(step)) if len(step) else 0.0
    keep = [0]
    for i in range(1, len(p)):
        if np.linalg.norm(p[i] - p[keep[-1]]) > tol:
            keep.append(i)
    while len(keep) > 1 and np.linalg.norm(p[keep[-1]] - p[0]) <= tol:
        keep.pop()
    return np.asarray(keep)


# ----------------------------------------------------------------------------------------
# Track assembly.
# ----------------------------------------------------------------------------------------

def _float_dtype():
    return jax.dtypes.canonicalize_dtype(jnp.float64)


def assemble(xy, heading, kappa, w_left, w_right, e_race, v_ref, kappa_race, lane_in, lane_out, length,
             grid_cell) -> Track:
    """Track from uniformly sampled numpy arrays ([M], xy [M, 2]) and the lap length (m)."""
    m = len(xy)
    margin = float(max(np.max(w_left), np.max(w_right))) + 20.0
    lo = xy.min(axis=0) - margin
    hi = xy.max(axis=0) + margin
    gx, gy = (int(v) for v in np.ceil((hi - lo) / grid_cell))
    cx = lo[0] + (np.arange(gx) + 0.5) * grid_cell
    cy = lo[1] + (np.arange(gy) + 0.5) * grid_cell
    centres = np.stack(np.meshgrid(cx, cy, indexing="ij"), axis=-1).reshape(-1, 2)
    # Exact nearest sample for cells near the track; farther cells (an early-exit kd-tree
    # query there would be slow) take the index of the nearest such cell.
    ds = length / m
    band = margin - 20.0 + 4.0 * grid_cell + 2.0 * ds
    # kd-tree on a ~1 m subsample, then the exact nearest among the neighbouring samples.
    sub = max(1, int(round(1.0 / ds)))
    _, j = cKDTree(xy[::sub]).query(centres, distance_upper_bound=band)
    nearest = np.full(len(centres), m, dtype=np.int64)
    hit = np.flatnonzero(j < len(xy[::sub]))
    offs = np.arange(-sub, sub + 1)
    for c in range(0, len(hit), 65536):
        h = hit[c:c + 65536]
        cand = np.mod(j[h, None] * sub + offs, m)
        d2 = np.sum((xy[cand] - centres[h, None, :]) ** 2, axis=-1)
        nearest[h] = cand[np.arange(len(h)), np.argmin(d2, axis=1)]
    nearest = nearest.reshape(gx, gy)
    far = nearest >= m
    if far.any():
        ii, jj = distance_transform_edt(far, return_distances=False, return_indices=True)
        nearest = nearest[ii, jj]
    f = functools.partial(jnp.asarray, dtype=_float_dtype())
    return Track(
        xy=f(xy), heading=f(np.angle(np.exp(1j * heading))), kappa=f(kappa),
        w_left=f(w_left), w_right=f(w_right), e_race=f(e_race), v_ref=f(v_ref),
        kappa_race=f(kappa_race), lane_in=f(lane_in), lane_out=f(lane_out),
        ds=f(length / m), length=f(length), grid_origin=f(lo), grid_cell=f(grid_cell),
        grid_index=jnp.asarray(nearest, dtype=jnp.int32))


def _given_line(centre: _Polyline, s_k, race, smoothing, src):
    """Offset e [M] (m, left +) at centre arc lengths s_k of a given racing line race [N, 2]."""
    keep = _dedup(race)
    if len(keep) < MIN_POINTS:
        raise TrackError(f"{src}: too few racing-line points ({len(keep)}, need >= {MIN_POINTS})")
    spl, period = _fit_closed(race[keep], smoothing)
    curve = _arc_curve(spl, period)
    n = max(int(round(curve.length / 0.5)), MIN_POINTS)
    pts = _eval_curve(curve, np.arange(n) * (curve.length / n))[0]
    s_c, e_c = centre.project(pts)
    return _periodic_interp(s_k, s_c, e_c, centre.length)


def _reference(xy, heading, kappa, w_left, w_right, ds, e_given, src):
    """Racing line e_race [M], its feasible speed v_ref [M] (m/s), its curvature kappa_race [M]
    (1/m) and the passing lanes' fractions lane_in, lane_out [M] (reference.lane_fraction) on a
    uniformly sampled centre line (race_sim.reference): the minimum-curvature line within the
    track, kept near e_given [M] if a racing line was given. Computed on a ~1 m grid (so the
    result does not depend on ds) and interpolated back."""
    m = len(kappa)
    period = m * ds
    n = max(int(round(period / _REF_DS)), MIN_POINTS)
    s_all, s_c = np.arange(m) * ds, np.arange(n) * (period / n)
    at = lambda a: None if a is None else _periodic_interp(s_c, s_all, np.broadcast_to(a, (m,)), period)
    xy_c = np.stack([at(xy[:, 0]), at(xy[:, 1])], -1)
    h = np.unwrap(heading)
    h_end = h[-1] + np.angle(np.exp(1j * (h[0] - h[-1])))  # heading at s = period, unwrapped
    h_c = np.interp(s_c, np.append(s_all, period), np.append(h, h_end))
    e_c = racing_line(at(kappa), period / n, at(w_left), at(w_right), e_ref=at(e_given))
    _, k_r, seg = path_geometry(xy_c, h_c, e_c)
    if np.max(np.abs(k_r)) > KAPPA_MAX:
        j = int(np.argmax(np.abs(k_r)))
        raise TrackError(f"{src}: no racing line within the car's turning radius near "
                         f"s = {s_c[j]:.1f} m (radius {1 / abs(k_r[j]):.1f} m < {1 / KAPPA_MAX:.1f} m)")
    v_c = speed_profile(k_r, seg)
    back = lambda a: _periodic_interp(s_all, s_c, a, period)
    wl_c, wr_c = at(w_left), at(w_right)
    lanes = []
    for target in (0.5 * (e_c + wl_c), 0.5 * (e_c - wr_c)):  # inside (left), outside (right) passing lanes
        a = np.clip(back(lane_fraction(xy_c, h_c, e_c, target, period / n)), 0.0, 1.0)
        lanes.append(np.where(a > 1.0 - 1e-12, 1.0, a))  # exactly 1 where the lane is drivable
    return back(e_c), back(v_c), back(k_r), *lanes


def from_points(centre, left, right, race, *, ds, grid_cell, smoothing, src) -> Track:
    """Track from raw closed centre points [N, 2] and matching left/right edge points [N, 2];
    optional racing line race [R, 2]."""
    keep = _dedup(centre)
    if len(keep) < MIN_POINTS:
        raise TrackError(f"{src}: too few points ({len(keep)}, need >= {MIN_POINTS})")
    centre, left, right = centre[keep], left[keep], right[keep]
    try:
        curve = _arc_curve(*_fit_closed(centre, smoothing))
    except Exception as exc:  # noqa: BLE001 - scipy raises various errors on bad geometry
        raise TrackError(f"{src}: cannot fit a closed centre line: {exc}") from exc
    length = curve.length
    m = max(int(round(length / ds)), MIN_POINTS)
    s_k = np.arange(m) * (length / m)
    xy, heading, kappa = _eval_curve(curve, s_k)
    nd = max(int(round(length / _DENSE)), m)
    dense = _Polyline(_eval_curve(curve, np.arange(nd) * (length / nd))[0],
                      np.arange(nd) * (length / nd), length)
    widths = []
    for pts, sign in ((left, 1.0), (right, -1.0)):
        s_e, e_e = dense.project(pts)
        widths.append(_periodic_interp(s_k, s_e, sign * e_e, length))
    w_left, w_right = widths
    if min(w_left.min(), w_right.min()) <= 0.0:
        k = int(np.argmin(np.minimum(w_left, w_right)))
        raise TrackError(f"{src}: non-positive track width near s = {s_k[k]:.1f} m "
                         "(edges on the wrong side of the centre line?)")
    # Racing lines are smooth already: half the smoothing (less corner cutting).
    e_given = None if race is None else _given_line(dense, s_k, race, 0.5 * smoothing, src)
    ref = _reference(xy, heading, kappa, w_left, w_right, length / m, e_given, src)
    return assemble(xy, heading, kappa, w_left, w_right, *ref, length, grid_cell)


@functools.lru_cache(maxsize=8)
def default_arrays(ds: float):
    c = dtk.centreline(ds)
    w = np.full(len(c.s), dtk.HALF_WIDTH)
    ref = _reference(c.xy, c.heading, c.kappa, w, w, c.ds, None, "default track")
    return (c.xy, c.heading, c.kappa, w, w, *ref, c.length)


@functools.lru_cache(maxsize=32)
def random_arrays(seed: int, ds: float):
    lay, k = circuits.random_layout(seed)
    while True:
        c = dtk.centreline(ds, lay)
        w = circuits.random_widths(seed, c.s, c.length)
        try:
            ref = _reference(c.xy, c.heading, c.kappa, w, w, c.ds, None, f"random:{seed}")
            return (c.xy, c.heading, c.kappa, w, w, *ref, c.length)
        except TrackError:  # racing line too tight for the car: the next draw
            lay, k = circuits.random_layout_after(seed, k)

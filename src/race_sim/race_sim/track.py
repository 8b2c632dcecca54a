"""Race tracks: loading, uniform arc-length sampling and a fast, differentiable Frenet map.

A `Track` is a pytree of arrays (pass it to `jax.jit` as an ordinary argument). Its centre
line is sampled every `ds` metres along arc length; `xy[k]` sits at s = k * ds and the loop
closes from `xy[M-1]` back to `xy[0]` (the first point is not repeated).

The Frenet chart used by `frenet` and `to_xy` is

    to_xy(s, e) = xy_i + t (xy_{i+1} - xy_i) + e * n(t) / |n(t)|,
    s = (i + t) ds,  n(t) = (1 - t) n_i + t n_{i+1},  n_k = unit left normal of xy_{k+1} - xy_{k-1},

i.e. the centre polyline with the unit left normals blended along each segment. Unlike the
plain nearest point on the polyline (whose s jumps by ~ds |e kappa| on the inside of corners
and stalls on the outside), s and e are continuous everywhere and smooth inside each segment,
and they agree with the nearest point on the underlying smooth centre curve to within the
segment sagitta (ds^2 |kappa| / 8, a few mm at ds = 1 m). `frenet` is its exact inverse.

Loading is numpy/scipy (not jitted); everything else is pure JAX and works under jit, vmap
and grad, in float32 or float64 (the track's float dtype is jnp's default at load time).
"""
from __future__ import annotations

import functools
import math
import os
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .reference import KAPPA_MAX, path_geometry, racing_line, speed_profile

__all__ = [
    "Track", "TrackPoint", "TrackError", "load_track", "known_tracks", "tracks_dir",
    "frenet", "frenet_pose", "lookup", "to_xy", "wrap_ds", "wrap_angle", "edges",
    "speed_profile",
]

_MIN_POINTS = 8
_DENSE = 0.2       # m, spacing of the dense polylines used at load time
_REF_DS = 1.0      # m, spacing at which the racing line and its speed are computed


class TrackError(ValueError):
    """A track could not be found or read; the message names the file (and line)."""


class Track(NamedTuple):
    """Closed track sampled uniformly in arc length (M samples, spacing ds)."""
    xy: jax.Array           # [M, 2] centre line (m); xy[k] at s = k * ds
    heading: jax.Array      # [M] centre-line heading (rad), in (-pi, pi]
    kappa: jax.Array        # [M] centre-line curvature (1/m), positive = turning left
    w_left: jax.Array       # [M] centre -> left edge (m), > 0 (left of the driving direction)
    w_right: jax.Array      # [M] centre -> right edge (m), > 0
    e_race: jax.Array       # [M] racing-line lateral offset from the centre line (m, left +)
    v_ref: jax.Array        # [M] reference speed along the racing line (m/s)
    ds: jax.Array           # [] sample spacing (m)
    length: jax.Array       # [] lap length (m) = M * ds
    grid_origin: jax.Array  # [2] lower-left corner of the lookup grid (m)
    grid_cell: jax.Array    # [] grid cell size (m)
    grid_index: jax.Array   # [GX, GY] int32: centre-line sample nearest each cell centre
    #                         (cells farther than ~max width + 4 cells: nearest such cell's)


class TrackPoint(NamedTuple):
    """Track quantities at given arc lengths (shapes [...], xy [..., 2])."""
    xy: jax.Array
    heading: jax.Array
    kappa: jax.Array
    w_left: jax.Array
    w_right: jax.Array
    e_race: jax.Array
    v_ref: jax.Array


# ----------------------------------------------------------------------------------------
# JAX: Frenet map and lookups.
# ----------------------------------------------------------------------------------------

def wrap_angle(a: jax.Array) -> jax.Array:
    """Angle (rad) wrapped to (-pi, pi]."""
    return a - 2 * jnp.pi * jnp.ceil(a / (2 * jnp.pi) - 0.5)


def wrap_ds(track: Track, ds: jax.Array) -> jax.Array:
    """Signed arc-length difference ds (m) wrapped to (-length/2, length/2]."""
    return ds - track.length * jnp.ceil(ds / track.length - 0.5)


def _chart_root(qx, qy, dx, dy, n0x, n0y, n1x, n1y):
    """Foot parameter t (unclamped) of point q (relative to the segment start) in the
    blended-normal chart of a segment with chord d and end normals n0, n1 (components
    given separately; any matching shapes).

    Solves cross(q - t d, n0 + t (n1 - n0)) = 0, a quadratic c2 t^2 + c1 t + c0 = 0 with
    c1 ~ -|d|, taking the root near -c0 / c1 in the cancellation-free form.
    """
    dnx, dny = n1x - n0x, n1y - n0y
    c0 = qx * n0y - qy * n0x
    c1 = qx * dny - qy * dnx - (dx * n0y - dy * n0x)
    c2 = dy * dnx - dx * dny
    tiny = jnp.asarray(jnp.finfo(qx.dtype).tiny ** 0.5, qx.dtype)
    disc = jnp.maximum(c1 * c1 - 4 * c0 * c2, tiny)
    den = jnp.sqrt(disc) - c1
    den = jnp.where(jnp.abs(den) > tiny, den, tiny)
    return 2 * c0 / den


def _project(track: Track, xy: jax.Array, window: int):
    """Segment index i [...] (int32), parameter t in [0, 1] and offset e of points xy [..., 2].

    The chart's vertex normals are those of the central chords, n_k ~ perp(xy_{k+1} -
    xy_{k-1}) (no trigonometry on the hot path; equal to the heading normals to O(ds^2)).
    Components are kept in separate [..., K] arrays, which XLA's CPU backend vectorises
    far better than [..., K, 2].
    """
    m = track.xy.shape[0]
    dtype = jnp.result_type(track.xy.dtype, jnp.asarray(xy).dtype)
    xy = jnp.asarray(xy, dtype)
    p = jax.lax.stop_gradient(xy)
    px, py = p[..., 0], p[..., 1]
    gx, gy = track.grid_index.shape
    wrap = lambda i: jnp.where(i < 0, i + m, jnp.where(i >= m, i - m, i))
    # 1) Grid: centre-line sample nearest the cell centre (points outside are clipped).
    ix = jnp.clip(jnp.floor((px - track.grid_origin[0]) / track.grid_cell), 0, gx - 1)
    iy = jnp.clip(jnp.floor((py - track.grid_origin[1]) / track.grid_cell), 0, gy - 1)
    i0 = track.grid_index[ix.astype(jnp.int32), iy.astype(jnp.int32)]
    # 2) One jump along the osculating circle at sample i0: corrects the grid's
    #    quantisation, which is amplified near the inside of tight corners.
    w3 = track.xy[wrap(i0[..., None] + jnp.arange(-1, 2, dtype=jnp.int32))]   # [..., 3, 2]
    tx, ty = w3[..., 2, 0] - w3[..., 0, 0], w3[..., 2, 1] - w3[..., 0, 1]
    inv = jax.lax.rsqrt(tx * tx + ty * ty)
    tx, ty = tx * inv, ty * inv
    k0 = track.kappa[i0]
    dx, dy = px - w3[..., 1, 0], py - w3[..., 1, 1]
    tau, nu = dx * tx + dy * ty, tx * dy - ty * dx
    a, b = k0 * tau, 1.0 - k0 * nu
    big = jnp.abs(a) > 1e-3
    jump = jnp.where(big, jnp.arctan2(a, b) / jnp.where(big, k0, 1.0),
                     tau / jnp.where(b > 0.1, b, 1.0))
    jump = jnp.clip(jump / track.ds, -50.0, 50.0)
    i1 = jnp.mod(i0 + jnp.round(jump).astype(jnp.int32), m)
    # 3) Chart foot on the 2*window + 1 segments around i1; keep the one whose foot lies
    #    inside its segment (smallest overshoot, then smallest |e|).
    v = track.xy[wrap(i1[..., None] + jnp.arange(-window - 1, window + 3, dtype=jnp.int32))]
    vx, vy = v[..., 0], v[..., 1]                                     # [..., 2W+4]
    cx, cy = vx[..., 2:] - vx[..., :-2], vy[..., 2:] - vy[..., :-2]   # central chords
    inv = jax.lax.rsqrt(cx * cx + cy * cy)
    nx, ny = -cy * inv, cx * inv                                      # normals at v[1:-1]
    seg = (vx[..., 1:-2], vy[..., 1:-2], vx[..., 2:-1] - vx[..., 1:-2],
           vy[..., 2:-1] - vy[..., 1:-2], nx[..., :-1], ny[..., :-1], nx[..., 1:], ny[..., 1:])
    ax, ay, dx, dy, n0x, n0y, n1x, n1y = seg
    qx, qy = px[..., None] - ax, py[..., None] - ay
    t = _chart_root(qx, qy, dx, dy, n0x, n0y, n1x, n1y)
    tc = jnp.clip(t, 0.0, 1.0)
    over = jnp.abs(t - tc)
    e = jnp.abs((qx - tc * dx) * (n0x + tc * (n1x - n0x))
                + (qy - tc * dy) * (n0y + tc * (n1y - n0y)))
    score = jnp.where(over <= jnp.min(over, axis=-1, keepdims=True) + 1e-9, e, jnp.inf)
    j = jnp.argmin(score, axis=-1)
    # 4) Recompute on the chosen segment with gradients flowing from xy.
    picked = jnp.take_along_axis(jnp.stack(seg, axis=-1), j[..., None, None], axis=-2)[..., 0, :]
    ax, ay, dx, dy, n0x, n0y, n1x, n1y = (picked[..., c] for c in range(8))
    qx, qy = xy[..., 0] - ax, xy[..., 1] - ay
    t = jnp.clip(_chart_root(qx, qy, dx, dy, n0x, n0y, n1x, n1y), 0.0, 1.0)
    nx, ny = n0x + t * (n1x - n0x), n0y + t * (n1y - n0y)
    e = ((qx - t * dx) * nx + (qy - t * dy) * ny) * jax.lax.rsqrt(nx * nx + ny * ny)
    i = wrap(i1 + j.astype(jnp.int32) - window)
    return i, t, e


def _s_of(track: Track, i, t):
    s = (i.astype(t.dtype) + t) * track.ds
    return jnp.where(s >= track.length, s - track.length, s)


def frenet(track: Track, xy: jax.Array, *, window: int = 1) -> tuple[jax.Array, jax.Array]:
    """Frenet coordinates of points xy [..., 2] (m): arc length s [...] in [0, length) and
    lateral offset e [...] from the centre line (m, left positive).

    Grid lookup, one jump along the osculating circle of the grid's sample, then the chart
    foot on the 2*window + 1 segments around it (fixed cost, no loops). window=1 matched a
    brute-force nearest-point search on the smooth centre line to ~1.5 cm on every test
    track for ds in [0.25, 1] m on the surface (to 7 cm up to 4 m beyond the edges; ds = 2 m:
    ~7 cm, the chords' own error); window=2 costs ~1.7x as much and adds margin.
    Differentiable w.r.t. xy (continuous, smooth inside each segment). Points
    outside the grid are clipped to it (approximate but finite).
    """
    i, t, e = _project(track, xy, window)
    return _s_of(track, i, t), e


def frenet_pose(track: Track, xy: jax.Array, psi: jax.Array, *, window: int = 1
                ) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(s, e, dpsi) of poses xy [..., 2] (m), psi [...] (rad); dpsi = psi minus the
    centre-line heading at s, wrapped to (-pi, pi]."""
    i, t, e = _project(track, xy, window)
    m = track.xy.shape[0]
    h0 = track.heading[i]
    h = h0 + t * wrap_angle(track.heading[jnp.mod(i + 1, m)] - h0)
    return _s_of(track, i, t), e, wrap_angle(psi - h)


def _interp_index(track: Track, s):
    m = track.xy.shape[0]
    s = jnp.asarray(s, track.xy.dtype)
    u = jnp.mod(s, track.length) / track.ds
    i = jnp.clip(jnp.floor(jax.lax.stop_gradient(u)), 0, m - 1)
    t = u - i
    i = i.astype(jnp.int32)
    return i, jnp.mod(i + 1, m), t


def lookup(track: Track, s: jax.Array) -> TrackPoint:
    """Track quantities at arc lengths s [...] (m, any real value, wrapped mod length) by
    linear interpolation between samples (heading along the shorter way)."""
    i, i1, t = _interp_index(track, s)
    lerp = lambda f: f[i] + t * (f[i1] - f[i])
    xy = track.xy[i] + t[..., None] * (track.xy[i1] - track.xy[i])
    h = wrap_angle(track.heading[i] + t * wrap_angle(track.heading[i1] - track.heading[i]))
    return TrackPoint(xy=xy, heading=h, kappa=lerp(track.kappa), w_left=lerp(track.w_left),
                      w_right=lerp(track.w_right), e_race=lerp(track.e_race),
                      v_ref=lerp(track.v_ref))


def to_xy(track: Track, s: jax.Array, e: jax.Array) -> jax.Array:
    """Point [..., 2] (m) at arc length s [...] and lateral offset e [...] (left +); the
    exact inverse of `frenet` (same blended-normal chart)."""
    m = track.xy.shape[0]
    i, _, t = _interp_index(track, s)
    v = track.xy[jnp.mod(i[..., None] + jnp.arange(-1, 3, dtype=jnp.int32), m)]  # [..., 4, 2]
    vx, vy = v[..., 0], v[..., 1]
    cx, cy = vx[..., 2:] - vx[..., :-2], vy[..., 2:] - vy[..., :-2]
    inv = jax.lax.rsqrt(cx * cx + cy * cy)
    nx, ny = -cy * inv, cx * inv
    nx, ny = nx[..., 0] + t * (nx[..., 1] - nx[..., 0]), ny[..., 0] + t * (ny[..., 1] - ny[..., 0])
    f = jnp.asarray(e, t.dtype) * jax.lax.rsqrt(nx * nx + ny * ny)
    x = vx[..., 1] + t * (vx[..., 2] - vx[..., 1]) + f * nx
    y = vy[..., 1] + t * (vy[..., 2] - vy[..., 1]) + f * ny
    return jnp.stack([x, y], axis=-1)


def edges(track: Track) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(left edge, right edge, racing line), each [M, 2] numpy arrays (m), for plotting."""
    xy, h = np.asarray(track.xy), np.asarray(track.heading)
    n = np.stack([-np.sin(h), np.cos(h)], axis=-1)
    col = lambda f: np.asarray(f)[:, None]
    return xy + col(track.w_left) * n, xy - col(track.w_right) * n, xy + col(track.e_race) * n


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
    from scipy import sparse
    from scipy.interpolate import BSpline, make_interp_spline
    from scipy.sparse.linalg import spsolve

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
        from scipy.spatial import cKDTree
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


def _assemble(xy, heading, kappa, w_left, w_right, e_race, v_ref, length, grid_cell) -> Track:
    """Track from uniformly sampled numpy arrays ([M], xy [M, 2]) and the lap length (m)."""
    from scipy.spatial import cKDTree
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
        from scipy.ndimage import distance_transform_edt
        ii, jj = distance_transform_edt(far, return_distances=False, return_indices=True)
        nearest = nearest[ii, jj]
    f = functools.partial(jnp.asarray, dtype=_float_dtype())
    return Track(
        xy=f(xy), heading=f(np.angle(np.exp(1j * heading))), kappa=f(kappa),
        w_left=f(w_left), w_right=f(w_right), e_race=f(e_race), v_ref=f(v_ref),
        ds=f(length / m), length=f(length), grid_origin=f(lo), grid_cell=f(grid_cell),
        grid_index=jnp.asarray(nearest, dtype=jnp.int32))


def _given_line(centre: _Polyline, s_k, race, smoothing, src):
    """Offset e [M] (m, left +) at centre arc lengths s_k of a given racing line race [N, 2]."""
    keep = _dedup(race)
    if len(keep) < _MIN_POINTS:
        raise TrackError(f"{src}: too few racing-line points ({len(keep)}, need >= {_MIN_POINTS})")
    spl, period = _fit_closed(race[keep], smoothing)
    curve = _arc_curve(spl, period)
    n = max(int(round(curve.length / 0.5)), _MIN_POINTS)
    pts = _eval_curve(curve, np.arange(n) * (curve.length / n))[0]
    s_c, e_c = centre.project(pts)
    return _periodic_interp(s_k, s_c, e_c, centre.length)


def _reference(xy, heading, kappa, w_left, w_right, ds, e_given, src):
    """Racing line e_race [M] and its feasible speed v_ref [M] (m/s) on a uniformly sampled
    centre line (race_sim.reference): the minimum-curvature line within the track, kept near
    e_given [M] if a racing line was given. Computed on a ~1 m grid (so the result does not
    depend on ds) and interpolated back."""
    m = len(kappa)
    period = m * ds
    n = max(int(round(period / _REF_DS)), _MIN_POINTS)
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
    return _periodic_interp(s_all, s_c, e_c, period), _periodic_interp(s_all, s_c, v_c, period)


def _from_points(centre, left, right, race, *, ds, grid_cell, smoothing, src) -> Track:
    """Track from raw closed centre points [N, 2] and matching left/right edge points [N, 2];
    optional racing line race [R, 2]."""
    keep = _dedup(centre)
    if len(keep) < _MIN_POINTS:
        raise TrackError(f"{src}: too few points ({len(keep)}, need >= {_MIN_POINTS})")
    centre, left, right = centre[keep], left[keep], right[keep]
    try:
        curve = _arc_curve(*_fit_closed(centre, smoothing))
    except Exception as exc:  # noqa: BLE001 - scipy raises various errors on bad geometry
        raise TrackError(f"{src}: cannot fit a closed centre line: {exc}") from exc
    length = curve.length
    m = max(int(round(length / ds)), _MIN_POINTS)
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
    e_race, v_ref = _reference(xy, heading, kappa, w_left, w_right, length / m, e_given, src)
    return _assemble(xy, heading, kappa, w_left, w_right, e_race, v_ref, length, grid_cell)


@functools.lru_cache(maxsize=8)
def _default_arrays(ds: float):
    from . import default_track as dtk
    c = dtk.centreline(ds)
    w = np.full(len(c.s), dtk.HALF_WIDTH)
    e_race, v_ref = _reference(c.xy, c.heading, c.kappa, w, w, c.ds, None, "default track")
    return c.xy, c.heading, c.kappa, w, w, e_race, v_ref, c.length


@functools.lru_cache(maxsize=32)
def _random_arrays(seed: int, ds: float):
    from . import circuits
    from . import default_track as dtk
    lay, k = circuits.random_layout(seed)
    while True:
        c = dtk.centreline(ds, lay)
        w = circuits.random_widths(seed, c.s, c.length)
        try:
            e_race, v_ref = _reference(c.xy, c.heading, c.kappa, w, w, c.ds, None, f"random:{seed}")
            return c.xy, c.heading, c.kappa, w, w, e_race, v_ref, c.length
        except TrackError:  # racing line too tight for the car: the next draw
            lay, k = circuits.random_layout_after(seed, k)


# ----------------------------------------------------------------------------------------
# Files and names.
# ----------------------------------------------------------------------------------------

_TH_COLS = ("refline/x", "refline/y", "refline/v", "inner_edge/x", "inner_edge/y",
            "outer_edge/x", "outer_edge/y")
_TUM_COLS = ("x_m", "y_m", "w_tr_right_m", "w_tr_left_m")
_RACE_COLS = ("x_m", "y_m")


PACKAGED_TRACKS = Path(__file__).resolve().parent / "tracks"


def tracks_dir() -> Path | None:
    """The folder of real tracks: $NNOD_TRACKS_DIR when set (it replaces the shipped ones),
    else the tracks shipped as race_sim package data (`race_sim/tracks/`: Thunderhill and
    five TUMFTM circuits, licences and sources in its README). None when neither exists."""
    env = os.environ.get("NNOD_TRACKS_DIR")
    if env:
        return Path(env)
    return PACKAGED_TRACKS if PACKAGED_TRACKS.is_dir() else None


def _named_files() -> dict[str, Path]:
    """{name: CSV path} of the named real tracks in `tracks_dir()`: "thunderhill" and every
    TUMFTM circuit (tumftm/NAME.csv, its NAME_raceline.csv is read alongside)."""
    root = tracks_dir()
    out: dict[str, Path] = {}
    if root is None:
        return out
    th = root / "thunderhill" / "thunderhill_track.csv"
    if th.is_file():
        out["thunderhill"] = th
    for p in sorted((root / "tumftm").glob("*.csv")):
        if not p.stem.endswith("_raceline"):
            out[p.stem] = p
    return out


def known_tracks() -> list[str]:
    """Names `load_track` accepts (besides CSV paths)."""
    return ["default", *_named_files()]


def _read_csv(path: Path, header_cols: tuple[str, ...] | None = None):
    """(header columns, [(line number, fields)]) of a CSV; the header may start with '#'."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise TrackError(f"{path}: no such track file") from None
    except OSError as exc:
        raise TrackError(f"{path}: cannot read: {exc}") from exc
    header, rows = None, []
    for no, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        if header is None:
            header = (no, [c.strip() for c in line.strip().lstrip("#").split(",")])
            continue
        rows.append((no, line.split(",")))
    if header is None:
        raise TrackError(f"{path}: empty file")
    return header, rows


def _columns(path, header, rows, names, positive=()):
    """float64 [N, len(names)] of the named columns, validated line by line."""
    no_h, cols = header
    where = [cols.index(n) for n in names]
    out = np.empty((len(rows), len(names)))
    for r, (no, fields) in enumerate(rows):
        if len(fields) != len(cols):
            raise TrackError(f"{path}, line {no}: expected {len(cols)} columns, got {len(fields)}")
        for c, (name, w) in enumerate(zip(names, where)):
            cell = fields[w].strip()
            try:
                v = float(cell)
            except ValueError:
                raise TrackError(f"{path}, line {no}: column {name!r}: not a number: {cell!r}") \
                    from None
            if not math.isfinite(v):
                raise TrackError(f"{path}, line {no}: column {name!r}: not finite: {cell!r}")
            if name in positive and v <= 0.0:
                raise TrackError(f"{path}, line {no}: column {name!r}: width must be > 0, got {v}")
            out[r, c] = v
    if len(rows) < _MIN_POINTS:
        raise TrackError(f"{path}: too few points ({len(rows)}, need >= {_MIN_POINTS})")
    return out


def _load_csv(path: Path, *, ds, grid_cell, smoothing) -> Track:
    header, rows = _read_csv(path)
    no_h, cols = header
    kw = dict(ds=ds, grid_cell=grid_cell, smoothing=smoothing, src=str(path))
    if all(c in cols for c in _TH_COLS):
        a = _columns(path, header, rows, _TH_COLS)
        inner, outer = a[:, 3:5], a[:, 5:7]
        # Driven counter-clockwise: inner edge on the left.
        return _from_points(0.5 * (inner + outer), inner, outer, a[:, 0:2], **kw)
    if tuple(cols) == _TUM_COLS:
        a = _columns(path, header, rows, _TUM_COLS, positive=("w_tr_right_m", "w_tr_left_m"))
        p = a[:, :2]
        t = np.roll(p, -1, axis=0) - np.roll(p, 1, axis=0)
        n = np.stack([-t[:, 1], t[:, 0]], axis=1)
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        left, right = p + a[:, 3:4] * n, p - a[:, 2:3] * n
        race = None
        race_path = path.with_name(path.stem + "_raceline.csv")
        if race_path.is_file():
            rh, rr = _read_csv(race_path)
            if tuple(rh[1]) != _RACE_COLS:
                raise TrackError(f"{race_path}, line {rh[0]}: unknown racing-line header "
                                 f"{','.join(rh[1])!r}, expected '# x_m,y_m'")
            race = _columns(race_path, rh, rr, _RACE_COLS)
        return _from_points(p, left, right, race, **kw)
    raise TrackError(
        f"{path}, line {no_h}: unknown header {','.join(cols)!r}; expected a Thunderhill CSV "
        f"(s,kappa,dt,refline/x,...) or TUMFTM '# x_m,y_m,w_tr_right_m,w_tr_left_m'")


def load_track(spec: str | os.PathLike = "default", *, ds: float = 1.0, grid_cell: float = 2.0,
               smoothing: float = 5.0) -> Track:
    """Load a track and resample it every ~ds metres (ds is adjusted so M * ds = length).

    spec: "default" (the built-in circuit, `race_sim.default_track`), "random:SEED" (a
    seeded random circuit, `race_sim.circuits`), "thunderhill", a
    TUMFTM name ("Monza", "Spa", ...; case-insensitive) from `tracks_dir()`, or a CSV path.
    CSV formats (detected from the header line):
      * Thunderhill (s,kappa,dt,refline/x,...): centre = midpoint of inner/outer edge, inner
        edge on the left (driven counter-clockwise), given racing line = refline (its
        surveyed speeds refline/v are a real car's and are not used).
      * TUMFTM `# x_m,y_m,w_tr_right_m,w_tr_left_m`, with NAME_raceline.csv (`# x_m,y_m`)
        beside it as the given racing line if present.
    Centre and given racing lines are fitted with periodic cubic splines (penalised
    regression with a ~smoothing-metre smoothing length; the widths are re-measured from the
    edges to the fitted centre line). The racing line e_race is the minimum-curvature line
    within RACE_MARGIN of the edges, kept near the given line if there is one, and v_ref is
    its feasible speed profile for the car (`race_sim.reference`). grid_cell (m) sets the
    lookup grid used by `frenet`.
    Raises TrackError (a ValueError) naming the file (and line) on any problem.
    """
    if ds <= 0 or grid_cell <= 0:
        raise ValueError("ds and grid_cell must be positive")
    if isinstance(spec, str) and spec.lower() == "default":
        arrays = _default_arrays(float(ds))
        return _assemble(*arrays, grid_cell=grid_cell)
    if isinstance(spec, str) and spec.lower().startswith("random:"):
        try:
            seed = int(spec.split(":", 1)[1])
        except ValueError:
            raise TrackError(f"{spec!r}: expected random:SEED with an integer seed") from None
        return _assemble(*_random_arrays(seed, float(ds)), grid_cell=grid_cell)
    s = os.fspath(spec)
    looks_like_path = (not isinstance(spec, str) or s.lower().endswith(".csv")
                       or os.sep in s or "/" in s)
    if not looks_like_path:
        named = {k.lower(): v for k, v in _named_files().items()}
        if s.lower() not in named:
            where = tracks_dir()
            hint = "" if where else " (real-track folder not found; set NNOD_TRACKS_DIR)"
            raise TrackError(f"{s!r}: unknown track name; known: "
                             f"{', '.join(known_tracks())}{hint}")
        path = named[s.lower()]
    else:
        path = Path(s)
    return _load_csv(path, ds=ds, grid_cell=grid_cell, smoothing=smoothing)

"""The track as data and its queries: a fast, differentiable Frenet map and lookups (pure JAX).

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

Everything here is pure JAX and works under jit, vmap and grad, in float32 or float64 (the
track's float dtype is jnp's default at load time). Building a Track is race_sim.track_build,
loading one race_sim.track (which re-exports this module's names).
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class Track(NamedTuple):
    """Closed track sampled uniformly in arc length (M samples, spacing ds)."""
    xy: jax.Array           # [M, 2] centre line (m); xy[k] at s = k * ds
    heading: jax.Array      # [M] centre-line heading (rad), in (-pi, pi]
    kappa: jax.Array        # [M] centre-line curvature (1/m), positive = turning left
    w_left: jax.Array       # [M] centre -> left edge (m), > 0 (left of the driving direction)
    w_right: jax.Array      # [M] centre -> right edge (m), > 0
    e_race: jax.Array       # [M] racing-line lateral offset from the centre line (m, left +)
    v_ref: jax.Array        # [M] reference speed along the racing line (m/s)
    kappa_race: jax.Array   # [M] curvature of the racing line at its point abreast sample k (1/m)
    lane_in: jax.Array      # [M] in [0, 1]: how far the inside passing lane goes from the racing line
    lane_out: jax.Array     # [M] to the midpoint with its edge (1; less where that is too tight to drive)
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
    kappa_race: jax.Array
    lane_in: jax.Array
    lane_out: jax.Array


# ----------------------------------------------------------------------------------------
# JAX: Frenet map and lookups.
# ----------------------------------------------------------------------------------------

def host_jit(fun=None, *, static_argnames=()):
    """`fun` compiled when it is called from host code, traced as it is inside a transformation.

    Called with concrete arrays (start poses, the endurance lap, tools and nodes) it runs as one
    compiled program per shape instead of op by op, which on a CPU compiles a kernel per
    primitive (seconds at every process start). Called with any tracer argument (inside jit,
    vmap, grad) it is `fun` itself, so the caller's program is exactly what it is without the
    decorator. Use as @host_jit or @host_jit(static_argnames=(...))."""
    if fun is None:
        return functools.partial(host_jit, static_argnames=static_argnames)
    jitted = jax.jit(fun, static_argnames=static_argnames)

    @functools.wraps(fun)
    def call(*args, **kwargs):
        if any(isinstance(a, jax.core.Tracer) for a in jax.tree_util.tree_leaves((args, kwargs))):
            return fun(*args, **kwargs)
        return jitted(*args, **kwargs)

    return call


def wrap_angle(a: jax.Array) -> jax.Array:
    """Angle (rad) wrapped to (-pi, pi]."""
    return a - 2 * jnp.pi * jnp.ceil(a / (2 * jnp.pi) - 0.5)


@host_jit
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


@host_jit(static_argnames=("window",))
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


@host_jit(static_argnames=("window",))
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


@host_jit
def lookup(track: Track, s: jax.Array) -> TrackPoint:
    """Track quantities at arc lengths s [...] (m, any real value, wrapped mod length) by
    linear interpolation between samples (heading along the shorter way)."""
    i, i1, t = _interp_index(track, s)
    lerp = lambda f: f[i] + t * (f[i1] - f[i])
    xy = track.xy[i] + t[..., None] * (track.xy[i1] - track.xy[i])
    h = wrap_angle(track.heading[i] + t * wrap_angle(track.heading[i1] - track.heading[i]))
    return TrackPoint(xy=xy, heading=h, kappa=lerp(track.kappa), w_left=lerp(track.w_left),
                      w_right=lerp(track.w_right), e_race=lerp(track.e_race),
                      v_ref=lerp(track.v_ref), kappa_race=lerp(track.kappa_race),
                      lane_in=lerp(track.lane_in), lane_out=lerp(track.lane_out))


@host_jit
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

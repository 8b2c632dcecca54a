"""Tests for race_sim.track and race_sim.default_track."""
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial import cKDTree

from race_sim import default_track
from race_sim import track as T
from race_sim.reference import RACE_MARGIN
from race_sim.track import (Track, TrackError, edges, known_tracks, load_track,
                            speed_profile)

# Tests call the jitted functions: op-by-op (eager) dispatch compiles every primitive.
frenet = T.frenet
_frenet = jax.jit(T.frenet)
frenet_pose = jax.jit(T.frenet_pose)
lookup = jax.jit(T.lookup)
to_xy = jax.jit(T.to_xy)
wrap_ds = jax.jit(T.wrap_ds)

TUMFTM = ["Monza", "Spa", "Silverstone", "Spielberg", "Catalunya"]
REAL = ["thunderhill", *TUMFTM]
ALL = ["default", *REAL]


@functools.lru_cache(maxsize=None)
def _track(name: str, ds: float = 1.0) -> Track:
    return load_track(name, ds=ds)


@pytest.fixture(params=ALL)
def name(request):
    if request.param != "default":
        request.getfixturevalue("packaged_tracks")  # fail loudly without the packaged tracks
    return request.param


def _raw_length(tracks, name):
    """Perimeter of the raw centre polyline in the data file (m)."""
    if name == "thunderhill":
        d = np.genfromtxt(tracks / "thunderhill" / "thunderhill_track.csv", delimiter=",",
                          names=True)
        p = 0.5 * (np.c_[d["inner_edgex"], d["inner_edgey"]] +
                   np.c_[d["outer_edgex"], d["outer_edgey"]])[:-1]
    else:
        p = np.loadtxt(tracks / "tumftm" / f"{name}.csv", delimiter=",")[:, :2]
    return float(np.linalg.norm(np.diff(np.vstack([p, p[:1]]), axis=0), axis=1).sum())


def _surface_points(track, n, seed, frac=0.99):
    """n random points (numpy [n, 2]) on the track surface, from the samples and heading
    normals (independent of frenet/to_xy)."""
    rng = np.random.default_rng(seed)
    k = rng.integers(0, track.xy.shape[0], n)
    u = rng.uniform(-1.0, 1.0, n)
    wl, wr = np.asarray(track.w_left)[k], np.asarray(track.w_right)[k]
    e = frac * np.where(u > 0, u * wl, u * wr)
    edge = rng.uniform(size=n) < 0.25                      # a quarter right at the edges
    e = np.where(edge, frac * np.where(u > 0, wl, -wr), e)
    h = np.asarray(track.heading)[k]
    return np.asarray(track.xy)[k] + e[:, None] * np.c_[-np.sin(h), np.cos(h)]


def _brute_nearest(track, pts):
    """Exact nearest point on the closed centre polyline of `track` (numpy): every segment
    with an end within (nearest-vertex distance + longest segment) is checked."""
    xy = np.asarray(track.xy)
    m, ds, length = len(xy), float(track.ds), float(track.length)
    d = np.roll(xy, -1, axis=0) - xy
    dd = np.sum(d * d, axis=1)
    tree = cKDTree(xy)
    dv, _ = tree.query(pts)
    s, e = np.empty(len(pts)), np.empty(len(pts))
    for n, (p, near) in enumerate(zip(pts, tree.query_ball_point(pts, dv + np.sqrt(dd.max())))):
        v = np.asarray(near)
        j = np.unique(np.r_[v, (v - 1) % m])
        q = p - xy[j]
        t = np.clip(np.sum(q * d[j], axis=1) / dd[j], 0.0, 1.0)
        r = q - t[:, None] * d[j]
        b = np.argmin(np.sum(r * r, axis=1))
        s[n] = ((j[b] + t[b]) * ds) % length
        e[n] = (d[j[b], 0] * q[b, 1] - d[j[b], 1] * q[b, 0]) / np.sqrt(dd[j[b]])
    return s, e



# ---------------------------------------------------------------------------- loading

def test_load_sensible(name, request):
    tr = _track(name)
    m = tr.xy.shape[0]
    assert tr.xy.shape == (m, 2) and m > 500
    for f in ("heading", "kappa", "w_left", "w_right", "e_race", "v_ref", "kappa_race"):
        assert getattr(tr, f).shape == (m,), f
    for leaf in jax.tree_util.tree_leaves(tr):
        assert isinstance(leaf, jax.Array)
        assert np.all(np.isfinite(np.asarray(leaf)))
    assert tr.xy.dtype == jnp.float64 and tr.grid_index.dtype == jnp.int32
    length, ds = float(tr.length), float(tr.ds)
    assert abs(m * ds - length) < 1e-6 and abs(ds - 1.0) < 0.01
    if name == "thunderhill":
        assert abs(length - 2673.0) < 0.02 * 2673.0
    elif name != "default":
        assert abs(length - _raw_length(request.getfixturevalue("packaged_tracks"), name)) \
            < 0.02 * length
    # widths positive and plausible, racing line on the track, speeds plausible
    assert np.all(np.asarray(tr.w_left) > 1.0) and np.all(np.asarray(tr.w_right) > 1.0)
    assert np.all(np.asarray(tr.w_left) < 15.0) and np.all(np.asarray(tr.w_right) < 15.0)
    # (TUMFTM's racing lines touch the edges: Catalunya's is ~0.1 m outside at one apex)
    assert np.all(np.asarray(tr.e_race) < np.asarray(tr.w_left) + 0.2)
    assert np.all(np.asarray(tr.e_race) > -np.asarray(tr.w_right) - 0.2)
    assert np.any(np.abs(np.asarray(tr.e_race)) > 1.0)
    assert 5.0 < float(tr.v_ref.min()) and float(tr.v_ref.max()) < 60.0
    # closed and uniformly sampled: the closing step is like every other step
    steps = np.linalg.norm(np.diff(np.asarray(tr.xy), axis=0, append=np.asarray(tr.xy[:1])), axis=1)
    assert np.all(np.abs(steps - ds) < 0.01 * ds)
    dh = np.angle(np.exp(1j * np.diff(np.asarray(tr.heading), append=np.asarray(tr.heading[:1]))))
    assert np.max(np.abs(dh)) < 0.2 * ds
    assert abs(abs(dh.sum()) - 2 * np.pi) < 1e-6     # one full turn
    gi = np.asarray(tr.grid_index)
    assert gi.min() >= 0 and gi.max() < m


def test_curvature_matches_heading(name):
    tr = _track(name)
    dh = np.angle(np.exp(1j * np.diff(np.asarray(tr.heading), append=np.asarray(tr.heading[:1]))))
    k = np.asarray(tr.kappa)
    k_mid = 0.5 * (k + np.roll(k, -1))
    assert np.max(np.abs(dh / float(tr.ds) - k_mid)) < 2e-3


def test_thunderhill_racing_line_matches_file(packaged_tracks):
    tr = _track("thunderhill")
    d = np.genfromtxt(packaged_tracks / "thunderhill" / "thunderhill_track.csv", delimiter=",",
                      names=True)[:-1]
    s, e = _frenet(tr, jnp.asarray(np.c_[d["reflinex"], d["refliney"]]))
    p = lookup(tr, s)
    # the racing line follows the file's line, pulled RACE_MARGIN inside the edges
    lo, hi = -(np.asarray(p.w_right) - RACE_MARGIN), np.asarray(p.w_left) - RACE_MARGIN
    e_in = np.clip(np.asarray(e), lo, hi)
    print(np.median(np.abs(np.asarray(p.e_race) - e_in)))
    assert np.median(np.abs(np.asarray(p.e_race) - e_in)) < 0.25
    # distances from the racing line to the edges as in the file (e_max left, e_min right)
    assert np.median(np.abs(np.asarray(p.w_left - e) - d["e_max"])) < 0.1
    assert np.median(np.abs(np.asarray(-p.w_right - e) - d["e_min"])) < 0.1


# ---------------------------------------------------------------------------- projection

def test_projection_matches_brute_force(name):
    tr, dense = _track(name), _track(name, ds=0.05)     # same spline, 20x denser
    pts = _surface_points(dense, 2000, seed=ALL.index(name))
    s, e = _frenet(tr, jnp.asarray(pts))
    s_bf, e_bf = _brute_nearest(dense, pts)
    err_s = np.abs(np.asarray(wrap_ds(tr, s - s_bf)))
    err_e = np.abs(np.asarray(e) - e_bf)
    assert err_s.max() <= 0.05 and err_e.max() <= 0.05, (err_s.max(), err_e.max())
    assert np.all((np.asarray(s) >= 0) & (np.asarray(s) < float(tr.length)))


def test_off_track_points():
    tr, dense = _track("default"), _track("default", ds=0.05)
    rng = np.random.default_rng(8)
    s0 = rng.uniform(0.0, float(tr.length), 1000)
    e0 = np.where(rng.uniform(size=1000) < 0.5, -1.0, 1.0) * (6.0 + rng.uniform(0.0, 3.0, 1000))
    pts = np.asarray(to_xy(dense, s0, e0))
    s, e = _frenet(tr, jnp.asarray(pts))
    s_bf, e_bf = _brute_nearest(dense, pts)
    assert np.abs(np.asarray(wrap_ds(tr, s - s_bf))).max() < 0.05
    assert np.abs(np.asarray(e) - e_bf).max() < 0.05
    # far outside the lookup grid: finite values and gradients
    far = jnp.array([[1e4, -3e4], [-5e3, 2e2]])
    s, e = _frenet(tr, far)
    g = jax.jit(jax.vmap(jax.grad(lambda p: sum(frenet(tr, p)))))(far)
    assert np.all(np.isfinite(np.asarray(s))) and np.all(np.isfinite(np.asarray(e)))
    assert np.all(np.isfinite(np.asarray(g))) and np.all(np.abs(np.asarray(e)) > 1e3)


def test_round_trip(name):
    tr = _track(name)
    rng = np.random.default_rng(3)
    s0 = rng.uniform(0.0, float(tr.length), 3000)
    e0 = rng.uniform(-0.95, 0.95, 3000) * np.asarray(lookup(tr, s0).w_left)
    p = to_xy(tr, s0, e0)
    s, e = _frenet(tr, p)
    np.testing.assert_allclose(np.asarray(wrap_ds(tr, s - s0)), 0.0, atol=1e-8)
    np.testing.assert_allclose(np.asarray(e), e0, atol=1e-8)
    pts = _surface_points(tr, 3000, seed=4)
    np.testing.assert_allclose(np.asarray(to_xy(tr, *_frenet(tr, jnp.asarray(pts)))), pts,
                               atol=1e-8)


def test_jit_vmap_batch_shapes():
    tr = _track("default")
    pts = jnp.asarray(_surface_points(tr, 24, seed=5))
    s, e = _frenet(tr, pts)                                                # batch [24]
    s2, e2 = jax.jit(jax.vmap(frenet, in_axes=(None, 0)))(tr, pts)         # vmapped
    s3, e3 = _frenet(tr, pts.reshape(2, 3, 4, 2))                          # leading dims
    s4, e4 = jax.jit(lambda p: frenet(tr, p))(pts)                         # closed-over track
    for a, b in ((s, s2), (s, s3.reshape(-1)), (s, s4), (e, e2), (e, e3.reshape(-1)), (e, e4)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-12)
    assert s3.shape == (2, 3, 4) and _frenet(tr, pts[0])[0].shape == ()
    # the Track is an ordinary traced argument (no recompilation for another track's values)
    moved = tr._replace(xy=tr.xy + 10.0, grid_origin=tr.grid_origin + 10.0)
    s5, e5 = _frenet(moved, pts + 10.0)
    np.testing.assert_allclose(np.asarray(s5), np.asarray(s), atol=1e-9)
    np.testing.assert_allclose(np.asarray(e5), np.asarray(e), atol=1e-9)


_compiles = []


def _count_compile(event, secs, **_):
    if event.endswith("backend_compile_duration"):
        _compiles.append(secs)


jax.monitoring.register_event_duration_secs_listener(_count_compile)


def test_queries_compile_once_on_the_host_and_trace_inline():
    """Called from host code, a query is one compiled program (op by op, frenet alone compiled
    ~50 kernels, seconds at every tool's start); traced inside jit, vmap or grad it is the
    function itself, so callers' programs do not change (no nested jit in their jaxpr)."""
    tr = _track("default")
    xy = np.asarray(_surface_points(tr, 7 * 3, seed=11)).reshape(7, 3, 2)  # a shape no other test uses
    for query, call in ((T.frenet, lambda: T.frenet(tr, xy)), (T.frenet_pose, lambda: T.frenet_pose(tr, xy, xy[..., 0])),
                        (T.lookup, lambda: T.lookup(tr, xy[..., 0] + 0.25)), (T.to_xy, lambda: T.to_xy(tr, xy[..., 0], xy[..., 1]))):
        del _compiles[:]
        out = call()
        assert len(_compiles) <= 1, (query.__name__, len(_compiles))
        assert all(np.isfinite(np.asarray(a)).all() for a in jax.tree_util.tree_leaves(out))
    jaxpr = jax.make_jaxpr(lambda t, p: T.frenet(t, p))(tr, jnp.asarray(xy))
    assert "frenet" not in {e.params.get("name") for e in jaxpr.eqns}, "frenet was not traced inline"
    assert "frenet" in {e.params.get("name") for e in jax.make_jaxpr(jax.jit(T.frenet))(tr, jnp.asarray(xy)).eqns}  # the check sees a nested jit
    s_host, e_host = T.frenet(tr, xy)
    s_jit, e_jit = jax.jit(lambda p: T.frenet(tr, p))(jnp.asarray(xy))
    np.testing.assert_allclose(np.asarray(s_host), np.asarray(s_jit), atol=1e-12)
    np.testing.assert_allclose(np.asarray(e_host), np.asarray(e_jit), atol=1e-12)


def test_start_finish_wrap():
    tr = _track("default")
    length = float(tr.length)
    s0 = jnp.array([-0.7, -0.2, -1e-6, 0.0, 1e-6, 0.2, 0.7])
    e0 = jnp.array([2.0, -3.0, 1.0, 0.5, -1.0, 4.0, -5.5])
    s, e = _frenet(tr, to_xy(tr, s0, e0))
    np.testing.assert_allclose(np.asarray(s), np.mod(np.asarray(s0), length), atol=1e-8)
    np.testing.assert_allclose(np.asarray(e), np.asarray(e0), atol=1e-8)
    assert float(s[0]) > length - 1.0 and float(s[-1]) < 1.0
    # progress across the line, wrapped, is small and positive
    np.testing.assert_allclose(np.asarray(wrap_ds(tr, s[-1] - s[0])), 1.4, atol=1e-8)
    np.testing.assert_allclose(np.asarray(wrap_ds(tr, s[0] - s[-1])), -1.4, atol=1e-8)
    # gradients stay finite and equal on both sides of the line
    g = jax.jit(jax.vmap(jax.grad(lambda p: frenet(tr, p)[0])))(to_xy(tr, s0, e0))
    assert np.all(np.isfinite(np.asarray(g)))
    np.testing.assert_allclose(np.asarray(g[2]), np.asarray(g[4]), atol=1e-3)


def test_wrap_ds():
    tr = _track("default")
    length = float(tr.length)
    d = jnp.array([0.0, 1.0, -1.0, length / 2, -length / 2, length - 1.0, 3 * length + 2.0])
    np.testing.assert_allclose(np.asarray(wrap_ds(tr, d)),
                               [0.0, 1.0, -1.0, length / 2, length / 2, -1.0, 2.0], atol=1e-9)


@pytest.mark.parametrize("which", ["default", "thunderhill"])
def test_gradients_match_finite_differences(which, request):
    if which != "default":
        request.getfixturevalue("packaged_tracks")
    tr = _track(which)
    rng = np.random.default_rng(6)
    k = rng.integers(0, tr.xy.shape[0], 200)
    s0 = (k + rng.uniform(0.15, 0.85, 200)) * float(tr.ds)   # away from segment joints
    e0 = rng.uniform(-3.0, 3.0, 200)
    p = np.asarray(to_xy(tr, s0, e0))
    jac = jax.jit(jax.vmap(jax.jacrev(lambda q: jnp.stack(frenet(tr, q)))))(p)   # [N, 2, 2]
    f = jax.jit(lambda q: jnp.stack(frenet(tr, q), axis=-1))
    h = 1e-5
    fd = np.stack([(np.asarray(f(p + h * np.eye(2)[c])) - np.asarray(f(p - h * np.eye(2)[c])))
                   / (2 * h) for c in range(2)], axis=-1)
    np.testing.assert_allclose(np.asarray(jac), fd, atol=1e-6)
    # sanity: ds/dxy is along the heading, de/dxy along the left normal (at the centre)
    hd = np.asarray(lookup(tr, s0).heading)
    assert np.all(np.sum(np.asarray(jac[:, 1]) * np.c_[-np.sin(hd), np.cos(hd)], axis=1) > 0.99)


def test_frenet_pose_and_lookup():
    tr = _track("default")
    s0 = jnp.array([10.0, 850.0, 2300.5, float(tr.length) - 0.5])
    e0 = jnp.array([1.0, -2.0, 3.0, 0.0])
    ref = lookup(tr, s0)
    psi = ref.heading + jnp.array([0.3, -0.2, 2 * jnp.pi - 0.1, -2 * jnp.pi + 0.05])
    s, e, dpsi = frenet_pose(tr, to_xy(tr, s0, e0), psi)
    np.testing.assert_allclose(np.asarray(dpsi), [0.3, -0.2, -0.1, 0.05], atol=1e-8)
    np.testing.assert_allclose(np.asarray(s), np.asarray(s0), atol=1e-8)
    # lookup: exact at samples, periodic, interpolating, differentiable
    k = 123
    p = lookup(tr, k * tr.ds)
    for f in ("kappa", "w_left", "w_right", "e_race", "v_ref", "heading", "kappa_race"):
        np.testing.assert_allclose(float(getattr(p, f)), float(getattr(tr, f)[k]), atol=1e-9)
    np.testing.assert_allclose(np.asarray(lookup(tr, k * tr.ds + 3 * tr.length).xy),
                               np.asarray(tr.xy[k]), atol=1e-8)
    mid = lookup(tr, (k + 0.5) * tr.ds)
    np.testing.assert_allclose(np.asarray(mid.v_ref), 0.5 * float(tr.v_ref[k] + tr.v_ref[k + 1]))
    dxy_ds = jax.jit(jax.jacfwd(lambda s_: T.lookup(tr, s_).xy))
    tangent = dxy_ds(jnp.asarray((k + 0.3) * float(tr.ds)))
    np.testing.assert_allclose(np.linalg.norm(np.asarray(tangent)), 1.0, atol=1e-4)
    assert np.allclose(np.asarray(to_xy(tr, s0, 0.0)), np.asarray(lookup(tr, s0).xy))
    # heading interpolation across the +-pi cut (the way back along the bottom straight)
    h = np.asarray(tr.heading)
    k = int(np.flatnonzero(np.abs(np.diff(h)) > np.pi)[0])
    s_cut = jnp.asarray((k + 0.5) * float(tr.ds))
    h_cut = float(lookup(tr, s_cut).heading)
    assert abs(np.angle(np.exp(1j * (h_cut - h[k])))) < 0.05 and abs(h_cut) > 3.0
    _, _, dpsi = frenet_pose(tr, to_xy(tr, s_cut[None], jnp.array([1.0])), jnp.array([h[k]]))
    assert abs(float(dpsi[0])) < 0.05


def test_float32_track():
    tr64 = _track("default")
    tr = jax.tree_util.tree_map(
        lambda a: a.astype(jnp.float32) if jnp.issubdtype(a.dtype, jnp.floating) else a, tr64)
    pts = _surface_points(tr64, 500, seed=7)
    s, e = _frenet(tr, jnp.asarray(pts, jnp.float32))
    assert s.dtype == jnp.float32 and e.dtype == jnp.float32
    s64, e64 = _frenet(tr64, jnp.asarray(pts))
    assert np.max(np.abs(np.asarray(wrap_ds(tr64, s.astype(jnp.float64) - s64)))) < 2e-3
    assert np.max(np.abs(np.asarray(e, np.float64) - np.asarray(e64))) < 2e-3
    g = jax.jit(jax.vmap(jax.grad(lambda q: frenet(tr, q)[1])))(jnp.asarray(pts, jnp.float32))
    assert g.dtype == jnp.float32 and np.all(np.isfinite(np.asarray(g)))


def test_edges():
    tr = _track("default")
    left, right, race = edges(tr)
    assert all(isinstance(a, np.ndarray) and a.shape == tr.xy.shape for a in (left, right, race))
    s, e = _frenet(tr, jnp.asarray(left))
    np.testing.assert_allclose(np.asarray(e), np.asarray(tr.w_left), atol=0.02)
    s, e = _frenet(tr, jnp.asarray(race))
    np.testing.assert_allclose(np.asarray(e), np.asarray(tr.e_race), atol=0.02)


# ---------------------------------------------------------------------------- default track

def test_default_track_properties():
    tr = _track("default")
    xy, k = np.asarray(tr.xy), np.asarray(tr.kappa)
    ds, length = float(tr.ds), float(tr.length)
    assert 2000.0 <= length <= 4000.0
    assert np.allclose(np.asarray(tr.w_left), 6.0) and np.allclose(np.asarray(tr.w_right), 6.0)
    # longest straight (|kappa| < 1e-3), counted around the loop
    run = best = 0
    for flat in np.r_[np.abs(k) < 1e-3, np.abs(k) < 1e-3]:
        run = run + 1 if flat else 0
        best = max(best, run)
    assert best * ds >= 600.0
    assert np.abs(k).max() >= 1 / 25 and np.abs(k).max() <= 1 / 14   # hairpin ~15-20 m
    assert np.sum((np.abs(k) > 1 / 300) & (np.abs(k) < 1 / 120)) * ds > 100   # fast sweepers
    sign_changes = np.sum(np.diff(np.sign(k[np.abs(k) > 1 / 40])) != 0)
    assert sign_changes >= 2                                      # chicane (L-R-L, R 30 m)
    # counter-clockwise
    x, y = xy.T
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0
    # no self-intersection: non-neighbouring points (>100 m apart along the track) are
    # farther apart than both half-widths plus 6 m
    close = np.asarray(sorted(cKDTree(xy).query_pairs(2 * 6.0 + 6.0)))      # [P, 2]
    sep = np.abs(close[:, 0] - close[:, 1]) * ds
    assert np.all(np.minimum(sep, length - sep) <= 100.0)
    # racing line: within +-4 m, cuts to the inside of corners, slow only in the hairpin
    e = np.asarray(tr.e_race)
    assert np.abs(e).max() <= default_track.HALF_WIDTH - RACE_MARGIN + 1e-9 and np.abs(e).max() > 3.0
    corner = (np.abs(k) > 0.005) & (np.abs(k) < 0.03)
    assert np.mean(np.sign(k[corner]) * e[corner]) > 0.5
    v = np.asarray(tr.v_ref)
    assert np.isclose(v.max(), 40.0) and 10.0 < v.min() < 20.0
    assert abs(int(np.argmin(v)) - int(np.argmax(k))) * ds < 60.0


def test_default_centreline_closes_exactly():
    c = default_track.centreline(0.5)
    step = np.linalg.norm(c.xy[0] - c.xy[-1])
    assert abs(step - c.ds) < 1e-6
    assert abs(c.heading[-1] + c.kappa[-1] * c.ds - 2 * np.pi) < 1e-9
    assert abs(c.length - len(c.s) * c.ds) < 1e-9
    assert abs(c.length - _track("default").length) < 1e-9     # independent of ds


# ---------------------------------------------------------------------------- speed profile

def test_speed_profile_limits():
    m = 2000
    seg = np.full(m, 1.0)
    k = np.zeros(m)
    assert np.allclose(speed_profile(k, seg), 40.0)
    assert np.allclose(speed_profile(np.full(m, 1 / 40.0), seg, a_lat=10.0), 20.0)
    k[500:540] = 1 / 15.0                                      # one hairpin on a straight
    v = speed_profile(k, seg, v_max=40.0, a_lat=10.0, a_accel=5.0, a_brake=10.0)
    assert np.allclose(v[500:540], math.sqrt(150.0))
    dv2 = np.diff(v**2, append=v[:1] ** 2)
    assert dv2.max() <= 2 * 5.0 * 1.0 + 1e-9 and dv2.min() >= -2 * 10.0 * 1.0 - 1e-9
    assert np.isclose(dv2.max(), 10.0) and np.isclose(dv2.min(), -20.0)
    # braking distance from 40 m/s to sqrt(150): (1600 - 150) / 20 = 72.5 m before the turn
    assert np.all(v[500 - 72:500] < 40.0) and np.isclose(v[500 - 74], 40.0)


# ---------------------------------------------------------------------------- CSV formats

def _write_tumftm(path, n=60, r=80.0, w=(5.0, 6.0), raceline=None):
    th = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    rows = [f"{r * np.cos(t):.6f},{r * np.sin(t):.6f},{w[0]},{w[1]}" for t in th]
    path.write_text("# x_m,y_m,w_tr_right_m,w_tr_left_m\n" + "\n".join(rows) + "\n")
    if raceline is not None:
        rr = r - raceline
        lines = [f"{rr * np.cos(t):.6f},{rr * np.sin(t):.6f}" for t in th]
        path.with_name(path.stem + "_raceline.csv").write_text("# x_m,y_m\n" + "\n".join(lines))
    return path


def test_tumftm_csv_path(tmp_path):
    tr = load_track(_write_tumftm(tmp_path / "ring.csv"))
    assert abs(float(tr.length) - 2 * np.pi * 80.0) < 0.05
    np.testing.assert_allclose(np.asarray(tr.w_right), 5.0, atol=1e-3)
    np.testing.assert_allclose(np.asarray(tr.w_left), 6.0, atol=1e-3)
    np.testing.assert_allclose(np.asarray(tr.kappa), 1 / 80.0, atol=1e-5)
    # no raceline file: the minimum-curvature line of a circle is its outermost allowed one,
    # driven at the lateral-acceleration limit
    np.testing.assert_allclose(np.asarray(tr.e_race), -(5.0 - RACE_MARGIN), atol=1e-3)
    np.testing.assert_allclose(np.asarray(tr.v_ref), math.sqrt(5.0 * (80.0 + 5.0 - RACE_MARGIN)), rtol=1e-3)
    tr = load_track(_write_tumftm(tmp_path / "ring2.csv", raceline=2.0))  # 2 m to the inside
    np.testing.assert_allclose(np.asarray(tr.e_race), 2.0, atol=0.05)  # kept near the given line
    np.testing.assert_allclose(np.asarray(tr.v_ref), np.sqrt(5.0 * (80.0 - np.asarray(tr.e_race))), rtol=1e-3)


def test_name_resolution(packaged_tracks, monkeypatch):
    names = known_tracks()
    assert names[:2] == ["default", "thunderhill"] and set(TUMFTM) <= set(names)
    assert float(load_track("monza").length) == float(_track("Monza").length)   # any case
    assert float(load_track(packaged_tracks / "tumftm" / "Monza.csv").length) == \
        float(_track("Monza").length)
    monkeypatch.setenv("NNOD_TRACKS_DIR", str(packaged_tracks / "nowhere"))
    with pytest.raises(TrackError, match="unknown track name"):
        load_track("Monza")


def _bad(tmp_path, body, name="bad.csv"):
    p = tmp_path / name
    p.write_text(body)
    with pytest.raises(TrackError) as info:
        load_track(p)
    assert isinstance(info.value, ValueError)
    assert str(p) in str(info.value)
    return str(info.value)


def _ring_rows(n=20):
    th = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return [f"{80 * np.cos(t):.4f},{80 * np.sin(t):.4f},5.0,5.0" for t in th]


def test_errors(tmp_path):
    head = "# x_m,y_m,w_tr_right_m,w_tr_left_m\n"
    rows = _ring_rows()
    r = rows.copy(); r[4] = "1.0,abc,5.0,5.0"
    assert "line 6" in _bad(tmp_path, head + "\n".join(r))
    r = rows.copy(); r[2] = "1.0,2.0,5.0"
    assert "line 4" in _bad(tmp_path, head + "\n".join(r))
    r = rows.copy(); r[7] = "1.0,nan,5.0,5.0"
    assert "line 9" in _bad(tmp_path, head + "\n".join(r))
    r = rows.copy(); r[9] = "1.0,2.0,0.0,5.0"
    assert "line 11" in _bad(tmp_path, head + "\n".join(r))
    assert "too few" in _bad(tmp_path, head + "\n".join(rows[:4]))
    assert "unknown header" in _bad(tmp_path, "a,b,c\n1,2,3\n")
    assert "line 1" in _bad(tmp_path, "a,b,c\n1,2,3\n")
    assert "empty" in _bad(tmp_path, "")
    # a malformed companion raceline is reported with its own name and line
    _write_tumftm(tmp_path / "ok.csv", raceline=1.0)
    rl = tmp_path / "ok_raceline.csv"
    lines = rl.read_text().splitlines()
    lines[3] = "x,1.0"
    rl.write_text("\n".join(lines))
    with pytest.raises(TrackError, match=r"ok_raceline\.csv, line 4"):
        load_track(tmp_path / "ok.csv")
    # missing file and unknown name
    with pytest.raises(TrackError, match="no such track file") as info:
        load_track(tmp_path / "missing.csv")
    assert "missing.csv" in str(info.value)
    with pytest.raises(TrackError) as info:
        load_track("Nurburgring")
    assert "Nurburgring" in str(info.value) and "default" in str(info.value)


def test_thunderhill_format_errors(tmp_path, packaged_tracks):
    src = (packaged_tracks / "thunderhill" / "thunderhill_track.csv").read_text().splitlines()
    lines = src[:200]
    cells = lines[50].split(",")
    cells[7] = "oops"                                            # inner_edge/x
    lines[50] = ",".join(cells)
    msg = _bad(tmp_path, "\n".join(lines), name="th.csv")
    assert "line 51" in msg and "inner_edge/x" in msg


def test_kappa_race_is_the_racing_lines_curvature_and_fits_its_speed(name):
    """kappa_race is the curvature of the line at e_race (recomputed here from the track's own
    samples), within the car's turning limit, and v_ref respects a_lat on it."""
    from race_sim.reference import KAPPA_MAX, path_geometry
    from race_sim.vehicle import VehicleParams

    tr = _track(name)
    _, k, _ = path_geometry(np.asarray(tr.xy), np.asarray(tr.heading), np.asarray(tr.e_race))
    kr = np.asarray(tr.kappa_race)
    assert np.median(np.abs(kr - k)) < 2e-3 and np.percentile(np.abs(kr - k), 99) < 2e-2
    assert np.corrcoef(kr, k)[0, 1] > 0.95
    assert np.max(np.abs(kr)) <= KAPPA_MAX * 1.01
    alat = np.asarray(tr.v_ref) ** 2 * np.abs(kr)
    assert np.percentile(alat, 99) <= VehicleParams().a_lat_max * 1.05

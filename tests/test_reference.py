"""The racing reference (race_sim.reference) on every named track, and the random circuits."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from race_sim import track as T
from race_sim.circuits import HAIRPIN_RADIUS
from race_sim.reference import (KAPPA_MAX, LANE_BLEND, RACE_MARGIN, SpeedLimits, lane_fraction, lap_time,
                                path_geometry, racing_line, speed_profile)
from race_sim.track import known_tracks, load_track

NAMED = known_tracks()
_frenet = jax.jit(T.frenet)


def _race_path(tr):
    return path_geometry(np.asarray(tr.xy), np.asarray(tr.heading), np.asarray(tr.e_race))


def test_named_tracks_are_all_there():
    assert {"default", "thunderhill", "Monza", "Spa", "Silverstone", "Spielberg", "Catalunya"} <= set(NAMED)


@pytest.mark.parametrize("name", NAMED + ["random:3"])
def test_reference_respects_every_limit(name):
    tr = load_track(name)
    lim = SpeedLimits()
    e, wl, wr = (np.asarray(a) for a in (tr.e_race, tr.w_left, tr.w_right))
    assert np.all(e <= wl - RACE_MARGIN + 1e-6) and np.all(e >= -(wr - RACE_MARGIN) - 1e-6)
    _, k, seg = _race_path(tr)
    # Reference computed on a ~1 m grid and interpolated: allow the interpolation's slack.
    assert np.abs(k).max() <= KAPPA_MAX
    v = np.asarray(tr.v_ref)
    assert v.min() > 5.0 and v.max() <= lim.v_max + 1e-9
    assert np.max(v**2 * np.abs(k)) <= lim.a_lat * 1.05
    dv2 = (np.roll(v, -1) ** 2 - v**2) / (2 * seg)
    assert dv2.max() <= lim.a_accel * 1.05 and dv2.min() >= -lim.a_brake * 1.05


def _lanes(tr):
    """The passing lanes' offsets as costs.racing_cost plays them: e_in, e_out [M] (m)."""
    e, wl, wr = (np.asarray(a) for a in (tr.e_race, tr.w_left, tr.w_right))
    li, lo = np.asarray(tr.lane_in), np.asarray(tr.lane_out)
    return 0.5 * (e + wl) - (1 - li) * 0.5 * (wl - e), 0.5 * (e - wr) + (1 - lo) * 0.5 * (e + wr)


@pytest.mark.parametrize("name", NAMED + ["random:0", "random:3"])
def test_passing_lanes_are_drivable(name):
    """Both passing lanes stay within the car's turning limit, on every track (the midpoint
    lanes of the centre line's chart do not: Thunderhill's outside lane had a 2.3 m radius)."""
    tr = load_track(name)
    xy, h = np.asarray(tr.xy), np.asarray(tr.heading)
    for e_lane in _lanes(tr):
        _, k, _ = path_geometry(xy, h, e_lane)
        assert np.abs(k).max() <= KAPPA_MAX * 1.02  # the fractions are computed on the ~1 m grid
    for a in (tr.lane_in, tr.lane_out):
        assert float(jnp.min(a)) >= 0.0 and float(jnp.max(a)) == 1.0


def test_drivable_lanes_are_left_alone_and_tight_ones_pulled_in():
    """lane_fraction on a stadium (400 m straights, 12 m-radius hairpins; 0.5 m spacing), the
    racing line 3 m outside the centre line (a 15 m radius), the inside lane 1.5 m inside it
    (10.5 m in the hairpins: tighter than the car's 11.4 m). The fraction pulls the lane in
    around the hairpins, drivable there, and leaves it exactly where it was on the straights."""
    ds, straight, r = 0.5, 400.0, 12.0
    n_s, n_t = int(straight / ds), int(round(np.pi * r / ds))
    xs = np.arange(n_s) * ds
    arc = -np.pi / 2 + np.pi * np.arange(n_t) / n_t
    xy = np.concatenate([np.stack([xs, np.full(n_s, -r)], -1),  # bottom straight, then the hairpins
                         np.stack([straight + r * np.cos(arc), r * np.sin(arc)], -1),
                         np.stack([straight - xs, np.full(n_s, r)], -1),
                         np.stack([-r * np.cos(arc), -r * np.sin(arc)], -1)])
    h = np.concatenate([np.zeros(n_s), arc + np.pi / 2, np.full(n_s, np.pi), arc + 3 * np.pi / 2])
    kappa = np.concatenate([np.zeros(n_s), np.full(n_t, 1 / r)] * 2)
    m = len(kappa)
    race, lane = np.full(m, -3.0), np.full(m, 1.5)
    assert np.abs(path_geometry(xy, h, race)[1]).max() <= KAPPA_MAX
    assert np.abs(path_geometry(xy, h, lane)[1]).max() > KAPPA_MAX  # not drivable as it is
    a = lane_fraction(xy, h, race, lane, ds)
    assert np.abs(path_geometry(xy, h, race + a * (lane - race))[1]).max() <= KAPPA_MAX + 1e-9
    s = np.arange(m) * ds  # arc length, to within the hairpins' 0.5 % longer spacing
    turn = kappa > 0
    gap = np.abs(np.mod(s[:, None] - s[turn][None, :] + 0.5 * m * ds, m * ds) - 0.5 * m * ds).min(axis=1)
    far = gap > 3 * LANE_BLEND
    assert far.sum() >= 0.2 * m and np.all(a[far] == 1.0)
    assert a[turn].max() < 1.0 and a[turn].min() > 0.5  # pulled in, not dropped onto the racing line


def test_the_default_tracks_lanes_are_the_midpoints():
    """The built-in track's passing lanes are drivable as they are: fractions exactly 1, so its
    games (the training data's and the in-distribution evaluation's) are bit for bit the ones
    before the fractions existed."""
    tr = load_track("default")
    assert np.all(np.asarray(tr.lane_in) == 1.0) and np.all(np.asarray(tr.lane_out) == 1.0)


def test_speed_profile_is_the_fastest_feasible():
    """Raising the profile anywhere breaks a limit: it touches one at every sample."""
    m = 1000
    seg = np.full(m, 1.0)
    k = np.zeros(m)
    k[200:260] = 1 / 20.0
    k[600:640] = -1 / 60.0
    v = speed_profile(k, seg)
    lim = SpeedLimits()
    lat = v**2 * np.abs(k) >= lim.a_lat - 1e-6
    top = v >= lim.v_max - 1e-6
    acc = np.isclose(np.roll(v, -1) ** 2 - v**2, 2 * lim.a_accel, atol=1e-6)
    acc_in = np.isclose(v**2 - np.roll(v, 1) ** 2, 2 * lim.a_accel, atol=1e-6)
    brk = np.isclose(v**2 - np.roll(v, -1) ** 2, 2 * lim.a_brake, atol=1e-6)
    assert np.all(lat | top | acc | acc_in | brk)
    assert abs(lap_time(np.full(m, 20.0), seg) - 50.0) < 1e-9


def test_racing_line_is_straighter_than_the_centre_line():
    from race_sim import default_track

    c = default_track.centreline(2.0)
    e = racing_line(c.kappa, c.ds, 6.0, 6.0)
    assert np.all(np.abs(e) <= 6.0 - RACE_MARGIN + 1e-9)
    _, k_r, _ = path_geometry(c.xy, c.heading, e)
    assert np.sum(k_r**2) < 0.7 * np.sum(c.kappa**2)
    apex = int(np.argmax(c.kappa))  # the hairpin: round its outside, the largest radius
    assert 1 / np.abs(k_r).max() > 1 / c.kappa[apex] + 2.0


def test_thunderhill_kink_region_gives_continuous_frenet():
    """Walk Thunderhill's racing line every 0.5 m round the lap, through its tightest
    centre-line corner (s = 2370-2390 m, a 6.5 m radius in the raw edge data): s increases
    by about the step, e stays on the line's own offset (no jump beyond its lateral slope)."""
    tr = load_track("thunderhill")
    p, _, _ = _race_path(tr)
    pts = np.vstack([p, p[:1]])
    dense = [pts[0]]
    for a, b in zip(pts[:-1], pts[1:]):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / 0.5)))
        dense += [a + (b - a) * (j / n) for j in range(1, n + 1)]
    s, e = (np.asarray(x) for x in _frenet(tr, jnp.asarray(np.array(dense))))
    ds = np.asarray(T.wrap_ds(tr, jnp.asarray(np.diff(s))))
    assert np.all(ds > 0.2) and np.all(ds < 0.8)
    e_line = np.asarray(T.lookup(tr, jnp.asarray(s)).e_race)
    assert np.abs(e - e_line).max() <= 0.05
    slope = np.abs(np.diff(np.asarray(tr.e_race))).max() / float(tr.ds)
    assert np.abs(np.diff(e)).max() <= 0.1 + slope * ds.max()


@pytest.mark.parametrize("seed", [0, 7])
def test_random_circuit_has_a_hairpin_and_a_narrow_section(seed):
    tr = load_track(f"random:{seed}")
    k, w = np.asarray(tr.kappa), np.asarray(tr.w_left)
    assert abs(1 / np.abs(k).max() - HAIRPIN_RADIUS) < 0.05
    assert 7.0 <= 2 * w.min() <= 8.0
    again = load_track(f"random:{seed}")
    np.testing.assert_array_equal(np.asarray(tr.xy), np.asarray(again.xy))
    assert not np.array_equal(np.asarray(tr.xy)[:100], np.asarray(load_track(f"random:{seed + 1}").xy)[:100])


def test_random_spec_errors():
    with pytest.raises(T.TrackError, match="random:SEED"):
        load_track("random:abc")

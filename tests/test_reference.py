"""The racing reference (race_sim.reference) on every named track, and the random circuits."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from race_sim import track as T
from race_sim.circuits import HAIRPIN_RADIUS
from race_sim.reference import (KAPPA_MAX, RACE_MARGIN, SpeedLimits, lap_time, path_geometry,
                                racing_line, speed_profile)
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

"""The indecision study inside the racing game (evaluation/indecision.py, paper Theorem 1): on a
symmetric straight the fixed-weight and the unguarded NOD ego hesitate behind the rival, the NOD
ego with the guard `nod_guard.break_indecision` commits to a side and passes. The numbers asserted
are the ones measured (6 s races, horizon 21; see the module docstring)."""
import numpy as np
import pytest

from nnod_planner.evaluation import indecision as ind


@pytest.fixture(scope="module")
def track():
    return ind.symmetric_track()


@pytest.fixture(scope="module")
def study(track):
    variants = ind.GAME_VARIANTS + ("fixed_perturbed",)
    r = ind.run_game_study(track=track, variants=variants)
    return r, ind.game_summary(r)


def test_stadium_straight_is_mirror_symmetric(track):
    """Where the race runs (s in [300, 500] m) the centre line is straight, the racing line is
    the centre line and the inside/outside targets (midpoints of racing line and edge) mirror."""
    import jax.numpy as jnp

    from race_sim import track as trk

    s = jnp.linspace(250.0, 550.0, 301)
    tp = trk.lookup(track, s)
    e_in = 0.5 * (tp.e_race + tp.w_left)
    e_out = 0.5 * (tp.e_race - tp.w_right)
    assert np.all(np.asarray(tp.e_race) == 0.0)  # no racing-line file: the centre line
    np.testing.assert_allclose(np.asarray(e_in), 3.0, atol=1e-5)
    np.testing.assert_allclose(np.asarray(e_in + e_out), 0.0, atol=1e-5)
    assert np.abs(np.asarray(tp.kappa)).max() < 1e-6
    np.testing.assert_allclose(np.asarray(tp.v_ref), 40.0)
    # A point on the straight line y = -R maps to e = 0, s = x.
    xy = jnp.stack([s, jnp.full_like(s, -100.0)], -1)
    ss, ee = trk.frenet(track, xy)
    assert np.abs(np.asarray(ee)).max() < 1e-5


def test_guard_makes_the_neutral_opinion_unstable():
    """The study's symmetric NOD: z = 0 is stable (lam < lam*) unguarded, unstable guarded, and
    the growing mode is the choice z_in - z_out (the common mode decays)."""
    from nnod_planner import nod_guard
    from nnod_planner.costs import option_mask

    mask = option_mask(2)
    p = ind.game_nod_params()
    g = nod_guard.break_indecision(p, mask, margin=2.0)
    assert float(p.lam) < float(nod_guard.critical_attention(p, mask)) < float(g.lam)
    assert not bool(nod_guard.is_neutral_unstable(p, mask))
    assert bool(nod_guard.is_neutral_unstable(g, mask))
    assert float(nod_guard.neutral_growth_rate(g, mask)) == pytest.approx(3.0, rel=1e-6)
    w, v = np.linalg.eig(np.asarray(nod_guard.linearization(g, mask)))
    top = v[:, np.argmax(w.real)].real
    ii, ll = np.nonzero(mask)
    k_in = int(np.nonzero((ii == 0) & (ll == ind.EGO_IN))[0][0])
    k_out = int(np.nonzero((ii == 0) & (ll == ind.EGO_OUT))[0][0])
    assert abs(top[k_in]) == pytest.approx(np.abs(top).max())
    assert top[k_in] == pytest.approx(-top[k_out])  # z_in - z_out


def test_fixed_weight_ego_hesitates(study):
    r, s = study
    for v in ("fixed", "fixed_perturbed"):  # symmetric weights; and split by +-eps like the NOD's z0
        g = s[v]
        assert g["max_abs_lateral_m"] < 1.0 and abs(g["lateral_end_m"]) < 0.5, g
        assert not g["committed"] and not g["passed"] and g["gap_end_m"] < -4.0, g
        assert g["steer_sign_flips"] > 20, g  # the plan keeps flipping sides
        assert not g["collided"] and not g["off_track"] and g["fallbacks"] == 0, g
    assert s["fixed"]["z_inside_end"] == s["fixed"]["z_outside_end"] == 0.5


def test_unguarded_nod_ego_stays_undecided(study):
    r, s = study
    g = s["nod_unguarded"]
    assert not s["neutral_unstable_unguarded"] and s["growth_unguarded"] < 0
    assert g["max_abs_lateral_m"] < 1.0 and abs(g["lateral_end_m"]) < 0.5, g
    assert not g["committed"] and not g["passed"], g
    assert abs(g["z_inside_end"]) < 1e-3 and abs(g["z_outside_end"]) < 1e-3, g  # back to neutral
    assert g["z_overtake_end"] == pytest.approx(2.0)
    assert not g["collided"] and not g["off_track"], g


def test_guarded_nod_ego_commits_and_passes(study):
    r, s = study
    g = s["nod_guarded"]
    assert s["neutral_unstable_guarded"] and s["growth_guarded"] > 0
    assert g["lateral_end_m"] >= ind.COMMIT_OFFSET, g  # eps > 0 favours the inside (left, +)
    assert g["committed"] and g["commit_time_s"] < 4.0, g
    assert g["passed"] and g["gap_end_m"] > 10.0, g
    assert g["z_inside_end"] > 0.3 and g["z_outside_end"] < -0.3, g
    assert not g["collided"] and not g["off_track"] and g["fallbacks"] == 0, g
    for v in r["variants"]:  # the rival drove straight on its centre line in every race
        assert s[v]["max_abs_rival_e_m"] < 1e-6


def test_guarded_branch_follows_the_perturbation_sign(track, study):
    """The side is chosen by eps, not by numerical asymmetry: -eps mirrors the race."""
    r, _ = study
    m = ind.run_game_study(track=track, eps=-1e-3, variants=("nod_guarded",))
    np.testing.assert_allclose(m["nod_guarded/lateral"], -r["nod_guarded/lateral"], atol=1e-6)
    np.testing.assert_allclose(m["nod_guarded/gap"], r["nod_guarded/gap"], atol=1e-6)
    z, zm = r["nod_guarded/z"], m["nod_guarded/z"]
    np.testing.assert_allclose(zm[:, ind.EGO_IN], z[:, ind.EGO_OUT], atol=1e-9)


def test_cli_writes_the_game_figure_and_numbers(tmp_path, monkeypatch):
    import json

    calls, real = {}, ind.run_game_study

    def short_study(**kw):  # the races are covered above; here only the CLI's plumbing
        calls.update(kw)
        return real(duration=kw["duration"], variants=("fixed", "nod_guarded"))

    monkeypatch.setattr(ind, "run_game_study", short_study)
    out, game = tmp_path / "ind.png", tmp_path / "game.png"
    assert ind.main(["--out", str(out), "--game-out", str(game), "--duration", "2"]) == 0
    assert out.is_file() and game.is_file() and game.stat().st_size > 10_000
    s = json.loads(out.with_suffix(".json").read_text())
    assert calls["duration"] == 6.0  # the default (and the races above: compiled once)
    assert {"lam", "lam_star", "lam_guarded"} <= set(s)  # the bare-NOD numbers stay
    assert s["game"]["neutral_unstable_guarded"] and not s["game"]["neutral_unstable_unguarded"]
    assert {"lateral_end_m", "z_inside_end", "z_outside_end"} <= set(s["game"]["fixed"])

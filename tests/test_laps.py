"""Whole laps with the fixed-weight game (nnod-lap), and the stall recovery."""
import jax.numpy as jnp
import numpy as np
import pytest

from nnod_planner import stall
from nnod_planner.costs import CostParams, default_weights
from nnod_planner.evaluation.lap import limit_profile, run_lap
from race_sim import track as trk
from race_sim.runner import run_race
from nnod_planner.planner_step import game_policy
from nnod_planner.racing_game import RacingGame
from race_sim.track import load_track


def _assert_clean_lap(summ, tol=0.10):
    assert summ["finished"], summ
    assert summ["stalls"] == 0 and summ["off_tracks"] == 0 and summ["collisions"] == 0, summ
    assert abs(summ["ratio_to_limit"] - 1.0) <= tol, summ


def test_solo_lap_of_thunderhill():
    summ, res, _ = run_lap(load_track("thunderhill"), "game", v_scale=0.7)
    _assert_clean_lap(summ)
    assert summ["min_speed_mps"] > 3.0


def test_random_circuit_with_a_12m_hairpin_is_lapped():
    tr = load_track("random:5")
    assert 1 / np.abs(np.asarray(tr.kappa)).max() == pytest.approx(12.0, abs=0.05)
    _assert_clean_lap(run_lap(tr, "game", v_scale=0.7)[0])


def test_limit_profile_integrates_the_reference():
    tr = load_track("default")
    s, v, t = limit_profile(tr, 1.0)
    _, v7, t7 = limit_profile(tr, 0.7)
    assert t7[-1] == pytest.approx(t[-1] / 0.7, rel=1e-9)
    assert np.all(np.diff(t) > 0) and len(t) == len(s) + 1


def _at(track, s, e, dpsi, v):
    s = jnp.asarray(s, jnp.float64)
    xy = trk.to_xy(track, s, jnp.asarray(e, jnp.float64))
    return jnp.concatenate([xy, jnp.stack([trk.lookup(track, s).heading + dpsi, jnp.asarray(v, jnp.float64)])])


def test_stalled_car_angled_to_the_edge_gets_moving():
    """At rest in Thunderhill's tightest corner, pointed 0.35 rad towards the outside edge:
    the planner moves the car on (creeping if its plan would not), on track."""
    tr = load_track("thunderhill")
    q0 = _at(tr, 1812.0, 0.0, -0.35, 0.0)[None]
    game = RacingGame(n_cars=1)
    pol = game_policy(game, 0, default_weights(1), CostParams(v_scale=jnp.array([0.7])))
    res = run_race(tr, q0, (pol,), 100)
    assert float(res.position[-1, 0] - res.position[0, 0]) > 20.0
    assert not bool(res.outcome.off_track)
    assert float(res.q[-1, 0, 3]) > 3.0


def test_stall_check_flags_only_a_free_stop():
    tr = load_track("thunderhill")
    q = jnp.stack([_at(tr, 500.0, 0.0, 0.0, 0.0), _at(tr, 900.0, 0.0, 0.0, 10.0)])
    still = jnp.broadcast_to(q[:, None, :], (2, 22, 4))
    r = stall.check(tr, q, 0, still, 0.1)
    assert bool(r.stalled) and bool(r.can_creep) and not bool(r.can_reverse) and float(r.u_creep[0]) > 0.0
    later = still.at[0, 5:, 3].set(3.0)  # "accelerate later": applied one step at a time, never
    assert bool(stall.check(tr, q, 0, later, 0.1).stalled)
    moving = still.at[0, :, 3].set(0.2 * jnp.arange(22.0))  # speeds up from the first step
    assert not bool(stall.check(tr, q, 0, moving, 0.1).stalled)
    blocked = q.at[1].set(_at(tr, 510.0, 0.5, 0.0, 0.0))
    assert not bool(stall.check(tr, blocked, 0, still, 0.1).stalled)
    leaving = q.at[1].set(_at(tr, 520.0, 0.5, 0.0, 10.0))  # 20 m ahead and driving away
    assert bool(stall.check(tr, leaving, 0, still, 0.1).stalled)
    # over the right edge by 0.5 m, pointed back in: it may creep back
    back = q.at[0].set(_at(tr, 500.0, -float(tr.w_right[500]) - 0.5, 0.3, 0.0))
    r = stall.check(tr, back, 0, still, 0.1)
    assert bool(r.stalled) and bool(r.can_creep)
    # told to stop (speed scale 0): a stop is not a stall
    assert not bool(stall.check(tr, q, 0, still, 0.1, v_scale=jnp.array([0.0, 0.7])).stalled)
    # pointed straight at the edge, 1 m from it: no way forward, but it can back up, wheels
    # turned to the side it points to (left), accelerating backwards
    wall = q.at[0].set(_at(tr, 500.0, float(tr.w_left[500]) - 1.0, 1.4, 0.0))
    r = stall.check(tr, wall, 0, still, 0.1)
    assert bool(r.stalled) and not bool(r.can_creep) and bool(r.can_reverse)
    assert float(r.u_reverse[0]) < 0.0 and float(r.u_reverse[1]) > 0.0
    # ... unless a car is right behind it
    behind = wall.at[1].set(_at(tr, 495.0, float(tr.w_left[500]) - 1.0, 0.0, 0.0))
    r = stall.check(tr, behind, 0, still, 0.1)
    assert bool(r.stalled) and not bool(r.can_creep) and not bool(r.can_reverse)


def test_car_facing_the_edge_backs_up_and_drives_on():
    """At rest 1 m from Thunderhill's left edge, pointed 1.4 rad at it: creeping forward would
    leave the track, so the planner backs up in reverse gear until it can, then drives on."""
    tr = load_track("thunderhill")
    q0 = _at(tr, 500.0, float(tr.w_left[500]) - 1.0, 1.4, 0.0)[None]
    game = RacingGame(n_cars=1)
    pol = game_policy(game, 0, default_weights(1), CostParams(v_scale=jnp.array([0.7])))
    res = run_race(tr, q0, (pol,), 200)
    reverse = np.asarray(res.reverse[:, 0])
    reason = np.asarray(res.info[0].reason)
    from nnod_planner.planner_step import REASONS
    assert reverse.any() and np.array_equal(reverse, reason == REASONS.index("reverse_recovery"))
    assert np.asarray(res.q[1:, 0, 3])[reverse].min() < -0.1  # it did roll backwards
    assert not (reason == REASONS.index("no_way_forward")).any()
    assert not bool(res.outcome.off_track)
    assert float(res.position[-1, 0] - res.position[0, 0]) > 20.0 and float(res.q[-1, 0, 3]) > 3.0


def test_a_distant_second_car_does_not_put_the_ego_off_the_track():
    """The fixed-weight game ego on Monza, 60 s from the lap start, with a game rival half a lap
    ahead (the lap table's ghost): it stays on the track and keeps going, as it does alone."""
    from nnod_planner.evaluation.lap import start_state
    from nnod_planner.evaluation.methods import ego_weights

    tr = load_track("Monza")
    q0 = start_state(tr, 0, 10.0, True)
    cost = CostParams(v_scale=jnp.array([0.7, 0.55]))
    g = RacingGame(n_cars=2)
    pols = (game_policy(g, 0, ego_weights(2), cost), game_policy(g, 1, default_weights(2), cost))
    r = run_race(tr, q0, pols, 600)
    pos = np.asarray(r.position)[:, 0]
    assert not np.asarray(r.events.off_track)[:, 0].any()
    assert pos[-1] - pos[0] > 1200.0

"""The sim's ROS-free race logic on hand-made situations: the tick schedule and control
verdicts (race_sim.lockstep), event edges, laps and respawn events (race_sim.bookkeeping), the
shared step (race.drive) and the start poses (race_sim.sim_core)."""
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from race_sim import bookkeeping as bk
from race_sim import lockstep as ls
from race_sim import track as trk
from race_sim.race import drive, init_race, minimal_risk_control, race_step
from race_sim.runner import grid_start
from race_sim.sim_core import make_core, start_poses

CARS = ("ego", "r1", "r2")


# ------------------------------------------------------------------ lockstep: schedule

def test_stamps_and_the_control_grid():
    assert [ls.stamp_ns(k, 30) for k in (0, 1, 2, 3)] == [0, 33333333, 66666666, 100000000]
    assert [ls.grid_tick(k, 3) for k in range(7)] == [0, 0, 0, 3, 3, 3, 6]
    assert ls.end_tick(0.0, 10) is None and ls.end_tick(2.0, 30) == 60
    # every 1.0 s of control ticks at sim_hz 20 (2 sub-steps): ticks 0, 20, 40; never off the grid
    assert [k for k in range(45) if ls.diagnostics_due(k, 2, 1.0)] == [0, 20, 40]
    assert [k for k in range(5) if ls.diagnostics_due(k, 1, 0.0)] == [0, 1, 2, 3, 4]  # at least every tick


def test_startup_waits_for_every_first_control_or_the_timeout():
    assert ls.startup_gate([True, True], 0.1, 5.0) == (True, [])
    assert ls.startup_gate([True, False], 4.9, 5.0) == (False, [])
    assert ls.startup_gate([True, False, False], 5.1, 5.0) == (True, [1, 2])


def test_lockstep_waits_on_the_grid_for_active_cars_then_drops_the_silent():
    assert ls.lockstep_gate(False, [False, False], [True, True], 99.0, 5.0) == (True, [])  # between grid ticks
    assert ls.lockstep_gate(True, [True, True], [True, True], 0.0, 5.0) == (True, [])
    assert ls.lockstep_gate(True, [True, False], [True, True], 4.0, 5.0) == (False, [])
    assert ls.lockstep_gate(True, [True, False], [True, False], 0.0, 5.0) == (True, [])  # not waited for
    assert ls.lockstep_gate(True, [False, True, False], [True, True, True], 6.0, 5.0) == (True, [0, 2])


def test_real_time_pacing_steps_on_schedule_and_never_races_to_catch_up():
    assert ls.pace(0.99, 1.0, 0.1) == (False, 1.0)
    step, nxt = ls.pace(1.0, 1.0, 0.1)
    assert step and nxt == pytest.approx(1.1)
    step, nxt = ls.pace(1.5, 1.1, 0.1)  # 0.4 s behind: keeps the schedule (catches up)
    assert step and nxt == pytest.approx(1.2)
    assert ls.pace(5.0, 1.1, 0.1) == (True, 5.0)  # far behind: restarts from now


def test_stale_reasons():
    ms = 10**6
    assert ls.stale_reason(None, 0, 0, False, 500 * ms) == "no control received"
    assert ls.stale_reason(100 * ms, 300 * ms, 300 * ms, False, 500 * ms) is None  # held, young enough
    assert ls.stale_reason(100 * ms, 700 * ms, 700 * ms, False, 500 * ms) == "latest control is 0.60 s old"
    assert "t = 0.3 s" in ls.stale_reason(200 * ms, 300 * ms, 300 * ms, True, 500 * ms)  # lockstep: this tick's
    assert ls.stale_reason(300 * ms, 320 * ms, 300 * ms, True, 500 * ms) is None


def test_control_verdicts_and_lost_messages():
    assert ls.control_verdict(None, True, 5) == "new"
    assert ls.control_verdict(5, True, 4) == "out_of_order"
    assert ls.control_verdict(5, True, 5) == "repeated"
    assert ls.control_verdict(5, False, 6) == "superseded"  # no tick used the held one
    assert ls.control_verdict(5, True, 6) == "new"
    assert ls.lost_between(None, 7) is None
    assert ls.lost_between(7, 8) == 0 and ls.lost_between(7, 11) == 3
    assert ls.lost_between(7, 3) is None and ls.lost_between(7, 7 + ls.LOST_GAP_MAX + 1) is None


def test_the_control_ledger_accounts_for_every_message():
    led = ls.ControlLedger(2)
    for seq in (1, 2, 5):  # 3 and 4 never arrived
        led.received(0, seq)
    assert led.counts[0] == {"received": 3, "lost": 2}
    led.received(1, None)  # no sequence number: nothing to count as lost
    assert led.counts[1] == {"received": 1}
    assert led.reject(0, "bad_layout") == 1  # logged: the first of its kind this episode
    assert led.reject(0, "bad_layout") is None
    for _ in range(97):
        led.reject(0, "bad_layout")
    assert led.reject(0, "bad_layout") == 100  # and every 100th
    assert led.rejected == [100, 0] and led.counts[0]["rejected.bad_layout"] == 100
    led.new_episode()
    assert led.reject(0, "bad_layout") == 101  # a new episode logs it again
    assert led.accept(1, None, 0) == ("new", False)
    assert led.accept(1, 0, 0) == ("repeated", False)
    assert led.accept(1, 0, 100) == ("superseded", False)  # tick never used the one stamped 0
    assert led.accept(1, 100, 50) == ("out_of_order", True)
    assert led.accept(1, 100, 60) == ("out_of_order", False)  # logged once per episode
    led.used(1)
    assert led.accept(1, 100, 200) == ("new", False)
    assert led.counts[1] == {"received": 1, "accepted": 4, "repeated": 1, "superseded": 1,
                             "dropped": 2, "dropped.out_of_order": 2}


def test_diagnostic_values_and_parameter_checks():
    kv = dict(ls.diagnostic_values(30, 3.0, 1.5, ("ego", "rival"), [2, 0], [{"received": 5, "rejected": 2},
                                   {"received": 3}], 1, [False, True], True))
    assert kv["controls.received"] == 8 and kv["controls.ego.rejected"] == 2 and kv["controls.rival.rejected"] == 0
    assert kv["rejected_controls"] == 2 and kv["rejected_controls/ego"] == 2 and kv["stale_cars"] == "rival"
    assert kv["real_time_factor"] == "2.000" and kv["mode"] == "lockstep" and kv["sim_time_s"] == "3.000"
    assert dict(ls.diagnostic_values(0, 0.0, 0.0, ("ego",), [0], [{}], 0, [False], False))["real_time_factor"] == "nan"
    ok = {"sim_hz": 20, "cars": ["ego", "rival"], "duration": 0.0, "control_timeout": 0.5, "startup_timeout": 1.0,
          "lockstep_timeout": 5.0, "republish_period": 0.5}
    ls.check_params(ok)
    for bad in ({"sim_hz": 15}, {"cars": ["ego", "ego"]}, {"cars": []}, {"lockstep_timeout": float("inf")},
                {"duration": -1.0}):
        with pytest.raises(ValueError):
            ls.check_params({**ok, **bad})


# ------------------------------------------------------------------ bookkeeping: events, laps

def _state(progress, s=(1.0, 2.0, 3.0), overtakes=(0, 0, 0)):
    return SimpleNamespace(progress=np.asarray(progress, float), s=np.asarray(s, float),
                           overtakes=np.asarray(overtakes))


def _events(n=3, **given):
    """StepEvents of n cars: the flags given (collision, off_track, overtake, lap), else none."""
    return SimpleNamespace(**{k: np.asarray(given.get(k, (0,) * n), bool)
                              for k in ("collision", "off_track", "overtake", "lap")})


def test_rising_edges_and_lap_fraction():
    assert bk.rising([True, True, False], [False, True, True]).tolist() == [True, False, False]
    assert bk.lap_fraction(99.0, 101.0, 100.0) == pytest.approx(0.5)
    assert bk.lap_fraction(99.0, 99.0 + 1e-12, 100.0) > 1.0  # a stand-still guard, not a division by zero


def test_edges_become_events_once():
    t = bk.new_tally(3, 0)
    e = np.array([0.5, -0.5, 9.0])
    t, out = bk.after_step(t, CARS, [0, 0, 0], _state([1, 1, 1]), _events(collision=(1, 1, 0), off_track=(0, 0, 1)),
                           e, 0, 10**8, 100.0, 10)
    assert out == [("collision", ["ego", "r1"], {}), ("off_track", ["r2"], {"s": 3.0, "e": 9.0})]
    t, out = bk.after_step(t, CARS, [1, 1, 1], _state([2, 2, 2]), _events(collision=(1, 1, 0), off_track=(0, 0, 1)),
                           e, 10**8, 2 * 10**8, 100.0, 10)
    assert out == []  # still in overlap, still off: no new edge
    t, out = bk.after_step(t, CARS, [2, 2, 2], _state([3, 3, 3], overtakes=(0, 0, 2)),
                           _events(collision=(0, 1, 0), overtake=(0, 0, 1)), e, 2 * 10**8, 3 * 10**8, 100.0, 10)
    assert out == [("overtake", ["ego", "r2"], {"overtakes": 2})]
    t, out = bk.after_step(t, CARS, [3, 3, 3], _state([4, 4, 4]), _events(collision=(1, 1, 0)),
                           e, 3 * 10**8, 4 * 10**8, 100.0, 10)
    assert out == [("collision", ["ego"], {})]  # the ego's overlap is a new edge, r1's is not


def test_laps_their_times_and_the_egos_first_lap_interpolated():
    t = bk.new_tally(2, 10**9)  # an episode that started at t = 1 s (after a reset)
    names = ("ego", "rival")
    t, out = bk.after_step(t, names, [98.0, 50.0], _state([99.0, 51.0], s=(99, 51)), _events(2, lap=(0, 1)),
                           [0, 0], 20 * 10**8, 21 * 10**8, 100.0, 10)
    assert out == [("lap", ["rival"], {"lap": 1, "time_s": 1.1, "lap_time_s": None})]
    assert t.lap_done_ns is None and bk.lap_time_s(t) is None
    t, out = bk.after_step(t, names, [99.0, 51.0], _state([101.0, 52.0], s=(1, 52)), _events(2, lap=(1, 1)),
                           [0, 0], 21 * 10**8, 22 * 10**8, 100.0, 10)
    assert out == [("lap", ["ego"], {"lap": 1, "time_s": pytest.approx(1.2), "lap_time_s": None}),
                   ("lap", ["rival"], {"lap": 2, "time_s": pytest.approx(1.2), "lap_time_s": pytest.approx(0.1)})]
    assert t.laps == (1, 2)
    assert t.lap_done_ns == 21 * 10**8 + 5 * 10**7  # halfway through the tick from 2.1 s
    assert bk.lap_time_s(t) == pytest.approx(1.15)  # since the episode start
    t, _ = bk.after_step(t, names, [101.0, 52.0], _state([250.0, 53.0]), _events(2), [0, 0],
                         22 * 10**8, 23 * 10**8, 100.0, 10)
    assert bk.lap_time_s(t) == pytest.approx(1.15)  # the first lap only


def test_respawn_events_clear_the_moved_cars_edges():
    t = bk.new_tally(3, 0)._replace(collision=(True, True, True), off_track=(False, True, True))
    t, out = bk.after_respawn(t, CARS, np.array([False, False, True]), 130.0, 30.0)
    assert out == [("respawn", ["r2"], {"reason": "passed", "position": 130.0, "gap": 30.0})]
    assert t.collision == (True, True, False) and t.off_track == (False, True, False)
    assert bk.after_respawn(t, CARS, np.zeros(3, bool), 1.0, 1.0) == (t, [])


def test_the_race_summary():
    outcome = SimpleNamespace(safe=np.bool_(True), overtook=np.bool_(False), leading_distance=np.float64(-3.5),
                              collided=np.bool_(False), off_track=np.bool_(False), overtakes=np.int32(1))
    t = bk.new_tally(2, 0)._replace(laps=(1, 0), lap_done_ns=61 * 10**9)
    s = bk.race_summary(outcome, t, np.array([2700.0, 2650.0]), ("ego", "rival"), "default", 3, True, 700, 70.0,
                        35.0, [0, 4], 1)
    assert s == dict(cars=["ego", "rival"], track="default", seed=3, mode="lockstep", sim_time_s=70.0, ticks=700,
                     wall_s=35.0, real_time_factor=2.0, safe=True, overtook=False, leading_distance_m=-3.5,
                     collided=False, off_track=False, overtakes=1, lap_time_s=61.0, laps=[1, 0],
                     progress_m=[2700.0, 2650.0], rejected_controls={"ego": 0, "rival": 4}, stale_events=1)
    assert bk.race_summary(outcome, t, [0.0, 0.0], ("ego", "rival"), "x", 0, False, 0, 0.0, 0.0, [0, 0],
                           0)["real_time_factor"] is None


# ------------------------------------------------------------------ the shared step and the sim core

@pytest.fixture(scope="module")
def default_track():
    return trk.load_track("default")


def test_drive_is_race_step_with_braking_cars_on_the_minimal_risk_control(default_track):
    q0 = grid_start(default_track, 10.0, jnp.array([0.0, 15.0]), jnp.zeros(2), jnp.full(2, 12.0))
    st = init_race(default_track, q0)
    u = jnp.array([[12.0, 0.05], [1.0, -0.02]])  # the ego's accel beyond the limit: clipped
    drive_ = jax.jit(drive, static_argnums=3)  # compiled once, not primitive by primitive
    new, ev, applied = drive_(default_track, st, u, 0.1)
    ref, ref_ev = jax.jit(race_step, static_argnums=3)(default_track, st, u, 0.1)
    assert np.array_equal(new.q, ref.q) and np.array_equal(ev.lap, ref_ev.lap)
    assert float(applied[0, 0]) == 10.0 and np.array_equal(applied[1], u[1])
    new_b, _, applied_b = drive_(default_track, st, u, 0.1, brake=jnp.array([False, True]))
    assert np.array_equal(applied_b[1], jax.jit(minimal_risk_control)(default_track, q0[1]))
    assert np.array_equal(new_b.q[0], new.q[0]) and float(new_b.q[1, 3]) < float(new.q[1, 3])


def test_sim_core_step_and_start_poses(default_track):
    core = make_core(20)
    q0 = start_poses(default_track, 2, -1, (0.0, 12.0, 0.5, 15.0))
    assert np.allclose(q0, grid_start(default_track, 0.0, jnp.array([0.0, 12.0]), jnp.full(2, 0.5), jnp.full(2, 15.0)))
    st = core.init(default_track, q0)
    new, ev, e, _ = core.step(default_track, st, jnp.zeros((2, 2)), jnp.zeros(2, bool), jnp.zeros(2, bool))
    assert np.allclose(new.progress, 15.0 * 0.05, atol=1e-3)  # one 1 / 20 s tick
    assert np.allclose(e, 0.5, atol=1e-2) and np.allclose(core.lateral(default_track, new.q), e)
    assert start_poses(default_track, 2, 3, ()).shape == (2, 4)  # the seeded random start
    assert np.array_equal(start_poses(default_track, 1, 0, (), [1.0, 2.0, 0.0, 5.0]), [[1.0, 2.0, 0.0, 5.0]])
    with pytest.raises(ValueError, match="4 finite values"):
        start_poses(default_track, 1, 0, (), [1.0, 2.0, float("nan"), 5.0])

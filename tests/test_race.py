"""Race bookkeeping on hand-made situations: off track, collisions, laps, overtakes, outcomes."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from race_sim import track as trk
from race_sim import race
from race_sim.race import outcome
from race_sim.runner import Policy, grid_start, run_race

# Compiled once each for the whole file (op by op, the first test paid ~17 s of kernel compiles).
race_step = jax.jit(race.race_step, static_argnums=3)
init_race = jax.jit(race.init_race)
wheels_outside = jax.jit(race.wheels_outside)


@pytest.fixture(scope="module")
def default_track():
    return trk.load_track("default")


@jax.jit
def _pose(track, s, e):
    return trk.to_xy(track, s, e), trk.lookup(track, s).heading


def car_at(track, s, e, v=0.0):
    xy, heading = _pose(track, jnp.asarray(s, float), jnp.asarray(e, float))
    return jnp.array([xy[0], xy[1], float(heading), v])


def test_off_track_needs_every_wheel_outside(default_track):
    w = float(trk.lookup(default_track, 100.0).w_left)
    inside = car_at(default_track, 100.0, w - 0.5)  # left wheels 0.5 m beyond the edge
    assert wheels_outside(default_track, inside).any() and not wheels_outside(default_track, inside).all()
    out = car_at(default_track, 100.0, w + 1.2)
    assert wheels_outside(default_track, out).all()
    st = init_race(default_track, jnp.stack([inside, car_at(default_track, 150.0, 0.0)]))
    new, ev = race_step(default_track, st, jnp.zeros((2, 2)), 0.1)
    assert not bool(ev.off_track[0])
    st = init_race(default_track, jnp.stack([out, car_at(default_track, 150.0, 0.0)]))
    new, ev = race_step(default_track, st, jnp.zeros((2, 2)), 0.1)
    assert bool(ev.off_track[0]) and bool(new.off_track[0])


def test_collision_is_a_footprint_overlap(default_track):
    a, b = car_at(default_track, 100.0, 0.0), car_at(default_track, 104.0, 0.0)
    _, ev = race_step(default_track, init_race(default_track, jnp.stack([a, b])), jnp.zeros((2, 2)), 0.1)
    assert bool(ev.collision[0]) and bool(ev.collision[1])
    b = car_at(default_track, 106.0, 0.0)
    _, ev = race_step(default_track, init_race(default_track, jnp.stack([a, b])), jnp.zeros((2, 2)), 0.1)
    assert not bool(ev.collision.any())


def test_progress_counts_laps_across_the_start_line(default_track):
    L = float(default_track.length)
    q = jnp.stack([car_at(default_track, L - 1.0, 0.0, 20.0), car_at(default_track, 50.0, 0.0, 0.0)])
    st = init_race(default_track, q)
    st, ev = race_step(default_track, st, jnp.zeros((2, 2)), 0.1)
    assert bool(ev.lap[0]) and not bool(ev.lap[1])
    np.testing.assert_allclose(st.progress[0], 2.0, atol=0.05)
    assert float(st.position[0]) > L  # the ego's track position keeps growing past the line


def test_a_start_across_the_start_line_keeps_who_is_ahead(default_track):
    L = float(default_track.length)
    # the ego 5 m before the line, the rival 10 m ahead of it (5 m after the line)
    q = jnp.stack([car_at(default_track, L - 5.0, 0.0, 10.0), car_at(default_track, 5.0, 0.0, 10.0)])
    st = init_race(default_track, q)
    assert float(st.position[1] - st.position[0]) == pytest.approx(10.0, abs=0.05)
    assert float(outcome(st, st).leading_distance) == pytest.approx(-10.0, abs=0.05)
    # the rival 10 m behind an ego just past the line
    q = jnp.stack([car_at(default_track, 5.0, 0.0, 10.0), car_at(default_track, L - 5.0, 0.0, 10.0)])
    assert float(outcome(*[init_race(default_track, q)] * 2).leading_distance) == pytest.approx(10.0, abs=0.05)
    # on the line itself (s = 0 may read as s = L): the endurance start on Thunderhill
    th = trk.load_track("thunderhill")
    st = init_race(th, grid_start(th, 0.0, jnp.array([0.0, 30.0]), jnp.zeros(2), jnp.full(2, 15.0)))
    assert float(st.position[1] - st.position[0]) == pytest.approx(30.0, abs=0.05)
    # elsewhere the start positions are the arc lengths, bit for bit
    s = np.array([[100.0, 130.5, 90.25], [3000.0, 3010.0, 2990.0]])
    np.testing.assert_array_equal(race.start_positions(s, L), s)
    np.testing.assert_array_equal(race.start_positions(np.array([3370.0, 2.0]), L), [3370.0, 2.0 + L])


def test_overtake_event_and_the_papers_outcomes(default_track):
    # ego 10 m behind at 30 m/s, rival at 10 m/s in the other lane: the ego passes
    q = jnp.stack([car_at(default_track, 200.0, 2.5, 30.0), car_at(default_track, 210.0, -2.5, 10.0)])
    first = st = init_race(default_track, q)
    passed = []
    for _ in range(10):
        st, ev = race_step(default_track, st, jnp.zeros((2, 2)), 0.1)
        passed.append(bool(ev.overtake[1]))
    assert sum(passed) == 1 and int(st.overtakes[1]) == 1
    o = outcome(first, st)
    assert bool(o.safe) and bool(o.overtook) and float(o.leading_distance) > 0
    # no overtake: the ego never catches up, AELD is negative
    q = jnp.stack([car_at(default_track, 200.0, 0.0, 10.0), car_at(default_track, 230.0, 0.0, 10.0)])
    first = st = init_race(default_track, q)
    for _ in range(5):
        st, _ = race_step(default_track, st, jnp.zeros((2, 2)), 0.1)
    o = outcome(first, st)
    assert not bool(o.overtook) and float(o.leading_distance) == pytest.approx(-30.0, abs=0.2)
    # unsafe: a crash voids the overtake even when the ego ends ahead
    q = jnp.stack([car_at(default_track, 200.0, 0.0, 30.0), car_at(default_track, 204.0, 0.0, 10.0)])
    first = st = init_race(default_track, q)
    for _ in range(10):
        st, _ = race_step(default_track, st, jnp.zeros((2, 2)), 0.1)
    o = outcome(first, st)
    assert not bool(o.safe) and not bool(o.overtook) and float(o.leading_distance) > 0


def test_headless_races_vmap_over_starts(default_track):
    coast = Policy(lambda params, q0, track: (), lambda params, mem, state, track: (jnp.zeros(2, state.q.dtype), mem, None))
    starts = jnp.stack([
        grid_start(default_track, s, jnp.array([0.0, 12.0]), jnp.array([0.0, 0.0]), jnp.array([12.0, 10.0]))
        for s in (100.0, 900.0, 2000.0)])
    batched = jax.vmap(lambda q0: run_race(default_track, q0, (coast, coast), 20))(starts)
    assert batched.q.shape == (3, 21, 2, 4)
    single = run_race(default_track, starts[1], (coast, coast), 20)
    np.testing.assert_allclose(batched.q[1], single.q, atol=1e-9)
    np.testing.assert_allclose(batched.outcome.leading_distance[1], single.outcome.leading_distance, atol=1e-9)


def test_the_launchers_fallback_outcome_unwraps_the_start_like_the_sim():
    """nnod-race's own outcome (when the sim wrote no summary) reads positions as the sim does:
    a rival 10 m ahead across the start/finish line is ahead."""
    from types import SimpleNamespace

    from nnod_planner.launch_monitor import Monitor

    L = 3372.3
    first = SimpleNamespace(x=np.zeros((2, 4)), s=np.array([L - 5.0, 5.0]), progress=np.zeros(2),
                            status=np.zeros(2, int), cars=("ego", "rival"), stamp_ns=0)
    last = SimpleNamespace(x=np.zeros((2, 4)), s=np.array([25.0, 10.0]), progress=np.array([30.0, 5.0]),
                           status=np.zeros(2, int), cars=("ego", "rival"), stamp_ns=int(3e9))
    out = Monitor.summary_from_states(SimpleNamespace(first=first, last=last), L)
    assert out["overtook"] and out["leading_distance_m"] == pytest.approx(15.0)

"""The kinematic bicycle against closed forms, its limits, and autodiff against finite differences."""
import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings, strategies as st

from race_sim.vehicle import VehicleParams, clip_controls, footprints_overlap, lateral_accel, step

VP = VehicleParams()


def roll(q, c, dt, n):
    out = [q]
    for _ in range(n):
        q = step(q, c, dt)
        out.append(q)
    return jnp.stack(out)


def test_straight_line_constant_acceleration_matches_closed_form():
    q0 = jnp.array([1.0, -2.0, 0.3, 10.0])
    a, dt, n = 2.0, 0.1, 30
    Q = roll(q0, jnp.array([a, 0.0]), dt, n)
    t = dt * np.arange(n + 1)
    dist = 10.0 * t + 0.5 * a * t**2
    np.testing.assert_allclose(Q[:, 0], 1.0 + dist * np.cos(0.3), atol=1e-9)
    np.testing.assert_allclose(Q[:, 1], -2.0 + dist * np.sin(0.3), atol=1e-9)
    np.testing.assert_allclose(Q[:, 3], 10.0 + a * t, atol=1e-12)
    np.testing.assert_allclose(Q[:, 2], 0.3, atol=1e-12)


def test_constant_steering_traces_a_regular_polygon_of_the_turning_circle():
    v, delta, dt, n = 15.0, 0.05, 0.1, 60
    Q = roll(jnp.array([0.0, 0.0, 0.0, v]), jnp.array([0.0, delta]), dt, n)
    d = v * dt
    theta = d * np.tan(delta) / VP.wheelbase  # heading change per step
    R = d / (2 * np.sin(theta / 2))  # circumradius of the polygon with chord d
    # centre: perpendicular bisector of the first chord, on the left
    centre = np.array([d / 2, 0.0]) + np.array([-np.sin(theta / 2 - theta / 2), 1.0]) * np.sqrt(R**2 - d**2 / 4)
    radii = np.linalg.norm(np.asarray(Q[:, :2]) - centre, axis=1)
    np.testing.assert_allclose(radii, R, rtol=1e-9)
    np.testing.assert_allclose(np.diff(np.asarray(Q[:, 2])), theta, atol=1e-12)
    # and R tends to the continuous turning radius L / tan(delta)
    assert abs(R - VP.wheelbase / np.tan(delta)) / R < 1e-3


def test_braking_stops_without_reversing_and_speed_is_capped():
    Q = roll(jnp.array([0.0, 0.0, 0.0, 3.0]), jnp.array([-15.0, 0.0]), 0.1, 10)
    assert (Q[:, 3] >= 0).all() and Q[-1, 3] == 0
    assert (jnp.diff(Q[:, 0]) >= -1e-12).all(), "a braking car never moves backwards"
    np.testing.assert_allclose(Q[-1, 0], 3.0**2 / (2 * 15.0), atol=1e-9)
    Q = roll(jnp.array([0.0, 0.0, 0.0, 39.5]), jnp.array([10.0, 0.0]), 0.1, 5)
    assert Q[:, 3].max() <= VP.v_max + 1e-12


def test_reverse_gear_backs_up_within_its_speed_range_and_only_on_request():
    q0 = jnp.array([0.0, 0.0, 0.0, 0.0])
    back = jnp.array([-1.0, 0.0])
    q = q0
    for _ in range(40):  # 4 s at -1 m/s^2, in reverse gear
        q = step(q, back, 0.1, reverse=jnp.array(True))
        assert -VP.v_reverse - 1e-12 <= float(q[3]) <= 0.0
    assert float(q[3]) == -VP.v_reverse and float(q[0]) < -3.0 and abs(float(q[1])) < 1e-12
    # the same control in forward gear is a brake: the car stays at rest
    np.testing.assert_array_equal(step(q0, back, 0.1), q0)
    # forward gear again while moving backwards: the car stops within the step
    assert float(step(q, jnp.array([0.0, 0.0]), 0.1)[3]) == 0.0
    # in reverse, steering left turns the heading right (the nose swings the other way)
    q = step(jnp.array([0.0, 0.0, 0.0, -1.0]), jnp.array([0.0, 0.2]), 0.1, reverse=jnp.array(True))
    assert float(q[2]) < 0.0
    # per car, as the race steps cars
    Q = step(jnp.zeros((2, 4)), jnp.array([[-1.0, 0.0], [-1.0, 0.0]]), 0.1, reverse=jnp.array([True, False]))
    assert float(Q[0, 3]) == -0.1 and float(Q[1, 3]) == 0.0


@settings(max_examples=200, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True, width=64), st.floats(allow_nan=True, allow_infinity=True, width=64),
       st.floats(-1e3, 1e3))
def test_clip_controls_always_returns_finite_controls_within_every_limit(a, delta, v):
    u = clip_controls(jnp.array([0.0, 0.0, 0.0, v]), jnp.array([a, delta]))
    assert np.isfinite(np.asarray(u)).all()
    assert VP.a_min <= u[0] <= VP.a_max and abs(u[1]) <= VP.delta_max
    assert abs(lateral_accel(jnp.array([0.0, 0.0, 0.0, v]), u)) <= VP.a_lat_max + 1e-9


def test_step_jacobian_matches_finite_differences():
    q, c = jnp.array([3.0, -1.0, 0.7, 12.0]), jnp.array([1.5, 0.08])
    Jq, Jc = jax.jacfwd(step, argnums=(0, 1))(q, c, 0.1)
    h = 1e-6
    for J, base, f in ((Jq, q, lambda x: step(x, c, 0.1)), (Jc, c, lambda x: step(q, x, 0.1))):
        fd = np.stack([(f(base.at[k].add(h)) - f(base.at[k].add(-h))) / (2 * h) for k in range(base.size)], 1)
        np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-8)


def test_footprint_overlap_separating_axes():
    a = jnp.array([0.0, 0.0, 0.0, 0.0])
    assert footprints_overlap(a, jnp.array([4.9, 0.0, 0.0, 0.0]))
    assert not footprints_overlap(a, jnp.array([5.1, 0.0, 0.0, 0.0]))
    assert not footprints_overlap(a, jnp.array([0.0, 2.1, 0.0, 0.0]))
    assert footprints_overlap(a, jnp.array([0.0, 1.9, 0.0, 0.0]))
    # rotated 90 degrees: its half length 2.5 now reaches sideways
    assert footprints_overlap(a, jnp.array([0.0, 3.4, np.pi / 2, 0.0]))
    assert not footprints_overlap(a, jnp.array([0.0, 3.6, np.pi / 2, 0.0]))
    # diagonal case where only the rotated car's axes separate; nudged closer it overlaps
    assert footprints_overlap(a, jnp.array([3.9, 2.9, np.pi / 4, 0.0]))
    assert not footprints_overlap(a, jnp.array([4.2, 3.2, np.pi / 4, 0.0]))

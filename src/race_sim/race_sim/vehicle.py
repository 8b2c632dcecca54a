"""Kinematic bicycle model of a race car, and N cars as one joint state.

Notation (used across race_sim and nnod_planner):
  car state   q = (x, y, psi, v)   [4]   position (m, map frame), heading (rad), speed (m/s)
  car control c = (a, delta)       [2]   longitudinal acceleration (m/s^2), steering angle (rad)
  joint state X = (q^1, ..., q^N)  [N, 4]; joint control U [N, 2]; a horizon adds a leading axis.

The discrete model is the exact integration over one step dt of constant acceleration along a
heading that turns with the travelled distance (the bicycle of KLGame (Lidard et al. 2024, *Blending Data-Driven Priors in Dynamic Games*)):
  d = v dt + a dt^2 / 2,  x' = x + d cos psi,  y' = y + d sin psi,  psi' = psi + d tan(delta) / L,
  v' = v + a dt,
with the acceleration first limited so that v' stays within [v_min, v_max]: a car brakes to a
stop, it does not roll backwards. Reverse gear is an explicit request (`reverse`, one flag per
car): a car in reverse has v' in [-v_reverse, 0] instead, and a negative a drives it backwards
(the same kinematics with v < 0). A car moving backwards whose request ends stops within the
step.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class VehicleParams(NamedTuple):
    """Geometry and limits of one car (the racing parameters of KLGame, Lidard et al. 2024)."""

    wheelbase: float = 2.9  # m
    length: float = 5.0  # m, footprint
    width: float = 2.0  # m, footprint
    v_min: float = 0.0  # m/s
    v_reverse: float = 2.0  # m/s, top speed in reverse gear (the `reverse` request)
    v_max: float = 40.0  # m/s
    a_min: float = -15.0  # m/s^2
    a_max: float = 10.0  # m/s^2
    delta_max: float = 0.25  # rad
    a_lat_max: float = 5.0  # m/s^2, |v^2 tan(delta) / L|


def step(q: jax.Array, c: jax.Array, dt: float, p: VehicleParams = VehicleParams(),
         clip_speed: bool = True, reverse: jax.Array | None = None) -> jax.Array:
    """One step of one car. q [..., 4], c [..., 2] -> q' [..., 4]. Controls are used as given
    except that (with clip_speed) a is limited so that v' stays in [v_min, v_max], or in
    [-v_reverse, 0] where reverse [...] (bool) is set; see `clip_controls`. Planners use
    clip_speed=False: a stopped car keeps a control gradient, and a cost barrier keeps the
    plan's speed in range."""
    x, y, psi, v = jnp.moveaxis(q, -1, 0)
    a, delta = jnp.moveaxis(c, -1, 0)
    if clip_speed:
        a_fwd = jnp.clip(a, (p.v_min - v) / dt, (p.v_max - v) / dt)
        # (selected, not merged into the bounds: forward gear stays bit for bit what it was)
        a = a_fwd if reverse is None else jnp.where(reverse, jnp.clip(a, (-p.v_reverse - v) / dt, (0.0 - v) / dt), a_fwd)
    d = v * dt + 0.5 * a * dt**2
    return jnp.stack(
        [x + d * jnp.cos(psi), y + d * jnp.sin(psi), psi + d * jnp.tan(delta) / p.wheelbase, v + a * dt],
        axis=-1,
    )



def lateral_accel(q: jax.Array, c: jax.Array, p: VehicleParams = VehicleParams()) -> jax.Array:
    """v^2 tan(delta) / L (m/s^2). q [..., 4], c [..., 2] -> [...]."""
    return q[..., 3] ** 2 * jnp.tan(c[..., 1]) / p.wheelbase


def clip_box(c: jax.Array, p: VehicleParams = VehicleParams()) -> jax.Array:
    """Box limits only: a in [a_min, a_max], |delta| <= delta_max. c [..., 2] -> [..., 2]."""
    return jnp.stack([jnp.clip(c[..., 0], p.a_min, p.a_max), jnp.clip(c[..., 1], -p.delta_max, p.delta_max)], -1)


def clip_controls(q: jax.Array, c: jax.Array, p: VehicleParams = VehicleParams()) -> jax.Array:
    """The actuator limits: a in [a_min, a_max], |delta| <= delta_max and |v^2 tan(delta)/L| <=
    a_lat_max. Non-finite entries become the minimal-risk value (a = a_min, delta = 0).
    q [..., 4], c [..., 2] -> c [..., 2] within every limit."""
    a, delta = c[..., 0], c[..., 1]
    a = jnp.where(jnp.isfinite(a), a, p.a_min)
    delta = jnp.where(jnp.isfinite(delta), delta, 0.0)
    v = jnp.where(jnp.isfinite(q[..., 3]), jnp.abs(q[..., 3]), p.v_max)
    # |tan(delta)| <= a_lat L / v^2  <=>  |delta| <= atan(a_lat L / v^2)
    d_lat = jnp.arctan(p.a_lat_max * p.wheelbase / jnp.maximum(v, 1e-3) ** 2)
    d_max = jnp.minimum(p.delta_max, d_lat)
    return jnp.stack([jnp.clip(a, p.a_min, p.a_max), jnp.clip(delta, -d_max, d_max)], axis=-1)


def footprint(q: jax.Array, p: VehicleParams = VehicleParams()) -> jax.Array:
    """Corners of the car's rectangle, counter-clockwise from front-left. q [..., 4] -> [..., 4, 2].
    The reference point (x, y) is the rectangle's centre."""
    hl, hw = 0.5 * p.length, 0.5 * p.width
    local = jnp.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])
    cs, sn = jnp.cos(q[..., 2]), jnp.sin(q[..., 2])
    rot = jnp.stack([jnp.stack([cs, -sn], -1), jnp.stack([sn, cs], -1)], -2)  # [..., 2, 2]
    return q[..., None, :2] + jnp.einsum("...ij,kj->...ki", rot, local)


def footprints_overlap(q1: jax.Array, q2: jax.Array, p: VehicleParams = VehicleParams()) -> jax.Array:
    """Whether two cars' rectangles overlap (separating-axis test). q1, q2 [..., 4] -> bool [...]."""
    c1, c2 = footprint(q1, p), footprint(q2, p)

    def axes(q):
        cs, sn = jnp.cos(q[..., 2]), jnp.sin(q[..., 2])
        return jnp.stack([jnp.stack([cs, sn], -1), jnp.stack([-sn, cs], -1)], -2)  # [..., 2, 2]

    ax = jnp.concatenate([axes(q1), axes(q2)], axis=-2)  # [..., 4, 2]
    p1 = jnp.einsum("...kd,...ad->...ak", c1, ax)  # [..., 4 axes, 4 corners]
    p2 = jnp.einsum("...kd,...ad->...ak", c2, ax)
    separated = (p1.max(-1) < p2.min(-1)) | (p2.max(-1) < p1.min(-1))
    return ~separated.any(-1)

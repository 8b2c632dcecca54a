"""Randomised race scenarios, drawn one way for data collection and evaluation alike.

A scenario is a start (race_sim.runner.random_start: the ego behind the rival, 8-20 m gap,
offsets within 3 m, 12-18 m/s) and the rival's weights theta_r [N, K] for its own game:
  ego row    what the rival assumes of the ego: the default weights (inside 1)
  rival row  block ~ U[block_range], one lane preference (inside or outside, fair coin) with
             weight ~ U[lane_range]
Drawn from one key, so trial t of a seed is the same whichever tool draws it. `settled_start`
turns a drawn start into the ego settled behind the rival (passing from following).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from race_sim import track as trk
from race_sim.runner import grid_start, random_start

from .costs import CostParams, default_weights
from .defaults import BLOCK_RANGE, LANE_RANGE, RIVAL_V_SCALE


def rival_theta(block, inside, lane, n_cars: int = 2):
    """theta_r [N, K] of the rival's game: ego row default, rival rows (block, lane on the
    inside if `inside` else on the outside). block, lane [] floats, inside [] bool."""
    th = jnp.asarray(default_weights(n_cars, 0.0))
    th = th.at[1:, 0].set(block)
    th = th.at[1:, 1].set(jnp.where(inside, lane, 0.0))
    return th.at[1:, 2].set(jnp.where(inside, 0.0, lane))


def draw_scenario(key, track, n_cars: int = 2, block_range=BLOCK_RANGE["id"], lane_range=LANE_RANGE):
    """One scenario from `key` -> dict(q0 [N, 4], theta_r [N, K], block [], inside [] bool,
    lane [])."""
    k_start, k_block, k_side, k_lane = jax.random.split(key, 4)
    q0 = random_start(k_start, track, n_cars)
    block = jax.random.uniform(k_block, (), minval=block_range[0], maxval=block_range[1])
    inside = jax.random.bernoulli(k_side)
    lane = jax.random.uniform(k_lane, (), minval=lane_range[0], maxval=lane_range[1])
    return dict(q0=q0, theta_r=rival_theta(block, inside, lane, n_cars), block=block, inside=inside, lane=lane)


def settled_start(track, q0, gap: float | None = None, v_scale: float | None = None):
    """The ego settled behind the rival, from a drawn start q0 [N, 4] (N = 2): the rival keeps
    its arc length, both cars on the racing line heading along the track, at the rival's target
    speed v_scale * v_ref(s_rival) (m/s; default defaults.RIVAL_V_SCALE), the ego `gap` m behind
    (default CostParams.follow_gap, 10 m between centres). What an endurance lap looks like after
    the ego has caught its rival; the random start's closing speed and offsets are gone."""
    if q0.shape[0] != 2:
        raise ValueError(f"settled_start places one ego behind one rival (N = 2), got N = {q0.shape[0]}")
    gap = CostParams().follow_gap if gap is None else gap
    v_scale = RIVAL_V_SCALE if v_scale is None else v_scale
    s_r, _ = trk.frenet(track, q0[1, :2])
    s_e = jnp.mod(s_r - gap, track.length)
    tp_r, tp_e = trk.lookup(track, s_r), trk.lookup(track, s_e)
    v = v_scale * tp_r.v_ref
    return grid_start(track, s_e, jnp.array([0.0, gap]), jnp.stack([tp_e.e_race, tp_r.e_race]), jnp.stack([v, v]))

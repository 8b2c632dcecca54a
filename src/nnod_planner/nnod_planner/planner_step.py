"""Pure-JAX driving policies built on the racing game (race_sim.runner.Policy interface).

Every policy guards its output: a non-finite or diverged solve is replaced in the same step by
the minimal-risk control (brake, hold the lane), and the applied control is always clipped to
the actuator limits.
"""
from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from race_sim import track as trk
from race_sim.race import minimal_risk_control
from race_sim.runner import Command, Policy
from race_sim.timing import DT
from race_sim.vehicle import clip_controls

from . import nod as nodm
from . import stall
from .aot import register_pytrees
from .costs import K_OPTIONS, CostParams, collision_circles, option_mask
from .ilq_game import shift_controls
from .racing_game import RacingGame, constant_nod

REASONS = ("ok", "non_finite_state", "non_finite_solution", "diverged", "deadline",
           "idle", "outside_recording", "implausible_heading", "implausible_speed", "off_map",
           "malformed_state", "stall_recovery", "no_way_forward", "reverse_recovery", "contact_guard")
# Plausibility gate on every joint state a planner acts on (`state_gate`): a state outside
# these bounds is physically impossible for the simulated cars, so it is rejected like NaN.
V_TOL = 5.0        # m/s: speeds outside [v_min - V_TOL, v_max + V_TOL] are implausible
PSI_MAX = 1e5      # rad: |heading| beyond this (~16000 turns) is implausible
OFF_MAP = 30.0     # m: a car farther than this from the track surface is off the map
CONTACT_TAU = 0.5  # s: the contact guard's acceleration cap closes the speed gap to the car ahead in this time
CONTACT_OPEN = 2.0  # m/s^2 more braking than that, so that a car alongside drops back instead of staying there


class Memory(NamedTuple):
    """What a planner carries from one cycle to the next."""

    U: Any  # [T, N, 2] warm start (previous plan shifted)
    z: Any  # [N, K] opinions (mode "nod") or the fixed weights theta
    cold: Any  # [] bool: no usable warm start; start from RacingGame.initial_controls


class StepArgs(NamedTuple):
    """Traced data of a planner step (so one compiled step serves every car and weight)."""

    car: Any  # [] int, this planner's car
    cost: Any  # costs.CostParams
    nod: Any  # NODParams with a leading [T] axis, or None
    z0: Any  # [N, K] initial opinions / fixed weights
    margin: Any  # [] m beyond a track edge at which an unconverged plan counts as diverged
    model: Any = None  # network parameters of a learned policy (learning.learned_policy), else None


class StepInfo(NamedTuple):
    plan: Any  # [N, T+1, 4] planned physical states
    z: Any  # [N, K] opinions (= cost weights) used by this solve
    iterations: Any  # [] int
    converged: Any  # [] bool
    fallback: Any  # [] bool, the control is the minimal-risk one
    reason: Any  # [] int, index into REASONS
    nod: Any = None  # NODParams of the plan's first step (learned neural_nod), else None
    reverse: Any = None  # [] bool: the control is meant for reverse gear (stall.py), else None


def command(u, info: StepInfo):
    """A step's output as a race_sim.runner policy control: u, or Command(u, reverse) where the
    step asks for reverse gear."""
    return u if info.reverse is None else Command(u, info.reverse)


register_pytrees(Memory, StepArgs, StepInfo)  # they enter the planner step's AOT artefacts


def state_gate(track, q, vp):
    """Reason index (into REASONS; 0 = plausible) of joint state q [N, 4], checked in this
    order: any value non-finite (1), a heading beyond +-PSI_MAX (7), a speed outside
    [v_min - V_TOL, v_max + V_TOL] (8), a car more than OFF_MAP m from the track surface (9;
    distance to the nearest centre-line sample minus that sample's larger half-width, exact
    for any point however far, where the Frenet chart clips)."""
    finite = jnp.isfinite(q)
    qs = jnp.where(finite, q, 0.0)
    heading_ok = jnp.all(jnp.abs(qs[:, 2]) <= PSI_MAX)
    v = qs[:, 3]
    speed_ok = jnp.all((v >= vp.v_min - V_TOL) & (v <= vp.v_max + V_TOL))
    d2 = jnp.sum((qs[:, None, :2] - track.xy[None]) ** 2, axis=-1)            # [N, M]
    reach = jnp.maximum(track.w_left, track.w_right) + OFF_MAP                 # [M]
    on_map = jnp.all(jnp.any(d2 <= reach[None] ** 2, axis=-1))
    return jnp.where(~jnp.all(finite), 1, jnp.where(~heading_ok, REASONS.index("implausible_heading"), jnp.where(
        ~speed_ok, REASONS.index("implausible_speed"), jnp.where(~on_map, REASONS.index("off_map"), 0))))


def planned_contact(track, q, plan, car, cost: CostParams, game: RacingGame):
    """The contact guard's test (RacingGame.contact_guard > 0). plan [T+1, N, 4], the solve's
    joint plan from q [N, 4]. Returns (contact [] bool, a_cap [] m/s^2): within the plan's first
    contact_guard s, a collision circle of `car` comes closer than 2 prox_radius (the circles
    overlap) to one of a car that is ahead of it now (by any margin: alongside counts);
    a_cap = (v_ahead - v) / CONTACT_TAU - CONTACT_OPEN over such cars (the smallest): stop closing
    in, and open a gap (matching the speed of a car alongside would keep the car there). Squeezed
    (contact, and the same contact_guard s of plan also take the car past an edge's margin,
    CostParams.edge_margin: the car ahead closes the door and the clearance pushes this one off): a_cap = the vehicle's a_min, to
    drop behind before the edge."""
    N = game.n_cars
    k = min(int(np.ceil(game.contact_guard / game.dt - 1e-9)), game.horizon)
    circ = jax.vmap(jax.vmap(lambda x: collision_circles(x, cost, game.prox_circles)))(plan[1:k + 1])  # [k, N, n, 2]
    own = circ[:, car]  # [k, n, 2]
    d = jnp.sqrt(jnp.sum((own[:, None, :, None] - circ[:, :, None, :]) ** 2, -1))  # [k, N, n, n]
    dmin = jnp.min(d, axis=(0, 2, 3))  # [N]
    s, _ = trk.frenet(track, q[:, :2])
    ahead = (trk.wrap_ds(track, s - s[car]) > 0) & (jnp.arange(N) != car)
    hit = ahead & (dmin < 2 * cost.prox_radius)
    a_cap = jnp.min(jnp.where(hit, (q[:, 3] - q[car, 3]) / CONTACT_TAU - CONTACT_OPEN, jnp.inf))
    s_p, e_p = trk.frenet(track, plan[1:k + 1, car, :2])
    tp = trk.lookup(track, s_p)
    edge = jnp.any((e_p > tp.w_left - cost.edge_margin) | (e_p < -(tp.w_right - cost.edge_margin)))
    squeezed = jnp.any(hit) & edge
    return jnp.any(hit), jnp.where(squeezed, game.vehicle.a_min, a_cap)


def game_step(game, track, args: StepArgs, mem: Memory, q, t):
    """One game-planner cycle. q [N, 4] joint physical state, t [] sim time (unused).
    Returns (u [2] this car's control within every limit, Memory, StepInfo)."""

    vp = game.vehicle
    car = args.car
    gate = state_gate(track, q, vp)
    state_ok = gate == 0
    U0 = jnp.where(mem.cold, game.initial_controls(track, jnp.where(jnp.isfinite(q), q, 0.0)), mem.U)
    sol = game.solve(track, q, mem.z, U0, args.cost, args.nod)
    sol_ok = jnp.all(jnp.isfinite(sol.X)) & jnp.all(jnp.isfinite(sol.U))
    qp, zp = game.unpack(sol.X)  # [T+1, N, 4], [T+1, N, K]
    own = qp[:, car]
    s, e = trk.frenet(track, own[:, :2])
    tp = trk.lookup(track, s)
    off = (e > tp.w_left + args.margin) | (e < -(tp.w_right + args.margin))
    diverged = ~sol.converged & jnp.any(off)
    reason = jnp.where(~state_ok, gate, jnp.where(~sol_ok, 2, jnp.where(diverged, 3, 0)))
    # No silent stalls (stall.py): creep forward, else back up, else brake and say there is no
    # way forward.
    rec = stall.check(track, q, car, jnp.moveaxis(qp, 1, 0), DT, vp, args.cost.v_scale)
    stalled = rec.stalled & (reason == 0)
    creep, back = stalled & rec.can_creep, stalled & rec.can_reverse
    reason = jnp.where(stalled, jnp.where(creep, REASONS.index("stall_recovery"), jnp.where(
        back, REASONS.index("reverse_recovery"), REASONS.index("no_way_forward"))), reason)
    fallback = (reason > 0) & ~creep & ~back
    u = jnp.where(fallback, minimal_risk_control(track, q[car], vp), sol.U[0, car])
    u = jnp.where(creep, rec.u_creep, jnp.where(back, rec.u_reverse, u))
    if game.contact_guard > 0:  # a plan that runs into the car ahead: keep its steering, stop closing in
        contact, a_cap = planned_contact(track, jnp.where(jnp.isfinite(q), q, 0.0), qp, car, args.cost, game)
        guarded = contact & (reason == 0)
        u = jnp.where(guarded, u.at[0].min(a_cap), u)
        reason = jnp.where(guarded, REASONS.index("contact_guard"), reason)
    u = clip_controls(q[car], u, vp)
    mask = option_mask(game.n_cars)
    if game.opinion == "nod":
        r = DT / game.dt  # the opinions advance one control period (plan steps may be longer)
        z1 = zp[1] if r == 1 else zp[0] + r * (zp[1] - zp[0])
        z_next = jnp.where(jnp.isfinite(z1), z1, mem.z)
    else:
        z_next = mem.z
    z_next = jnp.where(fallback, args.z0, jnp.where(mask, z_next, 0.0))
    U_next = jnp.where(fallback, jnp.zeros_like(mem.U), shift_controls(sol.U, DT / game.dt))
    # After a creep step the next solve starts from a plan that keeps accelerating.
    U_next = jnp.where(creep, U_next.at[:, car, 0].max(stall.CREEP_ACCEL), U_next)
    info = StepInfo(jnp.moveaxis(qp, 1, 0), mem.z, sol.iterations, sol.converged, fallback, reason, reverse=back)
    return u, Memory(U_next, z_next, fallback), info


def idle_step(game, track, args: StepArgs, mem: Memory, q, t):
    """Minimal-risk control (brake to a stop, hold the lane)."""

    car = args.car
    u = clip_controls(q[car], minimal_risk_control(track, q[car], game.vehicle), game.vehicle)
    N, T = game.n_cars, game.horizon
    plan = jnp.broadcast_to(q[:, None, :], (N, T + 1, 4)) * jnp.nan
    info = StepInfo(plan, mem.z, jnp.array(0), jnp.array(True), jnp.array(False), jnp.array(5))
    return u, mem, info


def replay_step(game, track, args: StepArgs, mem: Memory, q, t, rec_t, rec_q, lookahead):
    """Pure pursuit of a recorded trajectory rec_q [M, 4] at times rec_t [M] (s): steer toward
    the recorded position `lookahead` s ahead, accelerate to the recorded speed one step
    ahead. Outside the recording (or for a non-finite state): the minimal-risk control."""

    vp = game.vehicle
    qc = q[args.car]
    interp = lambda tt, k: jnp.interp(tt, rec_t, rec_q[:, k])
    ok = jnp.all(jnp.isfinite(qc)) & (t >= rec_t[0]) & (t <= rec_t[-1])
    ta = t + lookahead
    dx, dy = interp(ta, 0) - qc[0], interp(ta, 1) - qc[1]
    c, s = jnp.cos(qc[2]), jnp.sin(qc[2])
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    kappa = 2.0 * ly / jnp.maximum(lx * lx + ly * ly, 1.0)
    a = (interp(t + DT, 3) - qc[3]) / DT
    u = jnp.stack([a, jnp.arctan(vp.wheelbase * kappa)])
    u = jnp.where(ok, u, minimal_risk_control(track, qc, vp))
    N, T = game.n_cars, game.horizon
    plan = jnp.broadcast_to(q[:, None, :], (N, T + 1, 4)) * jnp.nan
    info = StepInfo(plan, mem.z, jnp.array(0), jnp.array(True), ~ok, jnp.where(ok, 0, 6))
    return clip_controls(qc, u, vp), mem, info


def safe_first_control(game: RacingGame, track, q, sol, car: int):
    """The plan's first control for `car`, or the minimal-risk control if the plan is unusable.
    Returns (u [2], fallback bool)."""
    u = sol.U[0, car]
    ok = jnp.all(jnp.isfinite(sol.X)) & jnp.all(jnp.isfinite(sol.U))
    u = jnp.where(ok, u, minimal_risk_control(track, q[car], game.vehicle))
    return clip_controls(jnp.where(jnp.isfinite(q[car]), q[car], 0.0), u, game.vehicle), ~ok


def game_policy(game: RacingGame, car: int, theta: jax.Array | None = None, cost: CostParams = CostParams(),
                nod_params: nodm.NODParams | None = None, margin: float = 2.0) -> Policy:
    """Car `car` solves the joint game every tick and applies its own first control
    (`game_step`: warm start, guards, minimal-risk fallback); info is its StepInfo.

    theta [N, K]: the car's weights (opinion mode "fixed") or initial opinions (mode "nod", with
    constant NOD parameters `nod_params`), closed over; with theta None they are the policy's
    params, traced (one compile serves every weight)."""
    theta = None if theta is None else jnp.asarray(theta)
    nod_T = None if nod_params is None else constant_nod(nod_params, game.horizon)

    def weights(params, dtype):
        return (theta if params is None else params).astype(dtype)

    def init(params, q0, track):
        return Memory(game.zero_controls(q0.dtype), weights(params, q0.dtype), jnp.array(True))

    def act(params, mem: Memory, state, track):
        dt = state.q.dtype
        args = StepArgs(jnp.asarray(car), cost, nod_T, weights(params, dt), jnp.asarray(margin, dt))
        u, mem, info = game_step(game, track, args, mem, state.q, 0.0)
        return command(u, info), mem, info

    return Policy(init, act)


def idle_policy(game: RacingGame, car: int) -> Policy:
    """Car `car` brakes to a stop holding its lane (`idle_step`)."""

    def init(params, q0, track):
        return Memory(game.zero_controls(q0.dtype), jnp.zeros((game.n_cars, K_OPTIONS), q0.dtype), jnp.array(True))

    def act(params, mem, state, track):
        args = StepArgs(jnp.asarray(car), None, None, mem.z, jnp.asarray(2.0, state.q.dtype))
        return idle_step(game, track, args, mem, state.q, 0.0)

    return Policy(init, act)


def replay_policy(game: RacingGame, car: int, lookahead: float, t0: float = 0.0, dt: float = DT) -> Policy:
    """Car `car` follows a recording (`replay_step`); params = (rec_t [M] s, rec_q [M, 4]), the
    race's tick k at sim time t0 + k dt."""

    def init(params, q0, track):
        return Memory(game.zero_controls(q0.dtype), jnp.zeros((game.n_cars, K_OPTIONS), q0.dtype), jnp.array(True))

    def act(params, mem, state, track):
        rec_t, rec_q = params
        args = StepArgs(jnp.asarray(car), None, None, jnp.zeros((game.n_cars, K_OPTIONS)), jnp.asarray(2.0))
        t = t0 + state.t * dt
        return replay_step(game, track, args, mem, state.q, t, rec_t, rec_q, lookahead)

    return Policy(init, act)

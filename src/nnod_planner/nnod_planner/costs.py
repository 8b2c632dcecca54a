"""Racing costs of the opinion-guided game: residual terms and option (basis) terms.

Car 0 is the ego, cars 1..N-1 its rivals. Limits (track edges with a margin, lateral
acceleration, speed) are one-sided quadratic penalties: better conditioned for the Gauss-Newton
game solver than the exponential barriers of KLGame, which overflow from infeasible starts. Player i's stage cost is
  c^i = cbar^i(x, u) + sum_l theta^i_l c^i_l(x, u),
with the residual cost cbar^i (progress, racing-line tracking, speed, control effort, soft
limits on track edges, lateral acceleration and speed, and for the ego only collision
avoidance) and the basis costs c^i_l >= 0 whose weights theta^i_l are the opinion states z^i_l
(paper eq. opn_stage_cost). The residual cost also holds an optional smooth term on the lateral
acceleration the racing line does not need, alat_dev * (v^2 tan(delta) / L - v^2 kappa_race(s))^2,
off by default (alat_dev = 0, bit for bit the game without it). Without it the steering is nearly
free (weight 1 on delta^2, while a_lat = v^2 tan(delta) / L moves 140 m/s^2 per rad at 20 m/s):
plans chatter between the +-4.5 m/s^2 onsets of the a_lat hinges, the Gauss-Newton model is flat
in those directions and the line search cuts its steps to a few percent. alat_dev = 1 makes the
receding solves converge in about 2 iterations (5x faster), but a rival whose plans no longer
chatter blocks better and the overtaking rate of every game-based ego halves on validation races
(docs/results/experiments/alat_dev.txt), so it is not the default. Options (slot order in z [N, K], K = 4):
  ego:   overtake, follow, inside, outside
  rival: block, inside, outside, (unused)
Basis terms, with ds = s_ego - s_rival (m, wrapped on the lap), after the racing game of
KLGame (Lidard et al. 2024, *Blending Data-Driven Priors in Dynamic Games*):
  overtake  20 - clip(ds, -40, 20)             (linear: rewards getting ahead, up to 20 m)
  follow    max(ds + 5, 0)                      (penalises not staying 5 m behind)
  inside    lane * (e - e_in(s))^2,  e_in  = midpoint of racing line and left (inner) edge
  outside   lane * (e - e_out(s))^2, e_out = midpoint of racing line and right (outer) edge
            (each pulled towards the racing line where that offset path is tighter than the car
            can turn: Track.lane_in / lane_out, race_sim.reference.lane_fraction)
            Both are passing lanes: a game with one car (a solo lap) has none. With them, the
            4.2 s plans (plan_dt 0.2) of a solo car crawled through tight corners where the
            racing line and the inside lane part (docs/results/experiments/plan_dt/solo_kink/).
  block     gate(-ds) * (e_rival - e_ego)^2,  gate = sigmoid((-ds + 5)/2) sigmoid((20 + ds)/2):
            the rival matches the ego's lateral position while the ego is up to 20 m behind.
All terms are `ilq_game.ResidualCost` residuals, so the solver's Gauss-Newton quadratisation
applies; a negative opinion weight keeps its gradient but adds no curvature.
Optional (racing_cost's `toll`, RacingGame.lane_toll; off by default): each car's cost less the
least its contour and lane terms can cost where it is (`lane_toll`), a toll that depends only on
the arc length and that a finite-horizon plan otherwise lowers by crawling where the lanes meet
the racing line (docs/results/experiments/lane_toll/README.txt).
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from race_sim import track as trk
from race_sim.vehicle import VehicleParams, lateral_accel

from .defaults import EGO_V_SCALE, RIVAL_BLOCK
from .ilq_game import HINGE_SQ, LINEAR, SQUARE, ResidualCost

EGO_OPTIONS = ("overtake", "follow", "inside", "outside")
RIVAL_OPTIONS = ("block", "inside", "outside")
K_OPTIONS = 4


def option_mask(n_cars: int) -> np.ndarray:
    """[N, K] bool: which opinion slots exist (ego 4 options, each rival 3)."""
    mask = np.zeros((n_cars, K_OPTIONS), bool)
    mask[0, :4] = True
    mask[1:, :3] = True
    return mask


def option_labels(cars) -> tuple:
    """Labels 'car/option' of the active opinion slots, in row-major [N, K] order."""
    return tuple(f"{c}/{o}" for i, c in enumerate(cars) for o in (EGO_OPTIONS if i == 0 else RIVAL_OPTIONS))


def default_weights(n_cars: int, block: float = RIVAL_BLOCK) -> np.ndarray:
    """Default option weights theta [N, K]: every rival blocks with weight `block` (30, the
    paper's nominal rival), the ego prefers the inside line with weight 1, all else 0."""
    theta = np.zeros((n_cars, K_OPTIONS))
    theta[0, 2] = 1.0
    theta[1:, 0] = block
    return theta


# Opinions -> cost weights for the learned opinion games (RacingGame.weight_map "bounded"):
#   theta_l = w_max_l * sigmoid(z_l + logit(w0_l / w_max_l))
# a bounded, non-negative, increasing function of the opinion: z = 0 (neutral) gives the nominal
# weight w0, z -> -inf (disfavour) drives the weight to 0, z -> +inf saturates at w_max. So no
# opinion value makes a term a reward (a negative lane or follow weight would), and every lane
# term keeps a positive Gauss-Newton curvature. Slots as EGO_OPTIONS / RIVAL_OPTIONS.
OPINION_W0 = {"ego": (1.0, 1.0, 0.5, 0.5), "rival": (15.0, 0.5, 0.5)}
OPINION_WMAX = {"ego": (4.0, 4.0, 4.0, 4.0), "rival": (100.0, 2.0, 2.0)}  # ego lanes 4: the expert uses 3


def _weight_bounds(n_cars: int):
    """(w0 [N, K], w_max [N, K]) of the weight map; masked slots 0 and 1."""
    w0 = np.zeros((n_cars, K_OPTIONS))
    wmax = np.ones((n_cars, K_OPTIONS))
    w0[0, :4], wmax[0, :4] = OPINION_W0["ego"], OPINION_WMAX["ego"]
    w0[1:, :3], wmax[1:, :3] = OPINION_W0["rival"], OPINION_WMAX["rival"]
    return w0, wmax


def opinion_weights(z):
    """Cost weights theta [..., N, K] of opinions z [..., N, K] (the map above; masked slots 0)."""
    n = z.shape[-2]
    w0, wmax = _weight_bounds(n)
    mask = option_mask(n)
    r = np.where(mask, w0 / wmax, 0.5)
    c = np.log(r) - np.log1p(-r)  # logit(w0 / w_max) (0 in masked slots)
    return jnp.where(mask, jnp.asarray(wmax, z.dtype) * jax.nn.sigmoid(z + jnp.asarray(c, z.dtype)), 0.0)


def weight_opinions(theta, floor: float = 0.01):
    """The inverse map: opinions z [..., N, K] whose weights are theta [..., N, K] (numpy),
    each weight first clipped into [floor, 1 - floor] * w_max (a weight of 0 has no finite
    opinion: it becomes floor * w_max)."""
    theta = np.asarray(theta, float)
    n = theta.shape[-2]
    w0, wmax = _weight_bounds(n)
    f = np.clip(theta / wmax, floor, 1 - floor)
    r0 = np.clip(w0 / wmax, floor, 1 - floor)
    z = (np.log(f) - np.log1p(-f)) - (np.log(r0) - np.log1p(-r0))
    return np.where(option_mask(n), z, 0.0)


class CostParams(NamedTuple):
    """Weights and shapes of the residual costs (floats; a traced pytree)."""

    contour: float = 10.0  # on (e - e_race)^2
    speed: float = 2.0  # on (v - v_scale v_ref)^2; v_ref is the track's feasible speed profile
    v_scale: float = EGO_V_SCALE  # scalar or [N], per car
    progress: float = 1.0  # on -(s - s0)
    accel: float = 1.0  # on a^2
    steer: float = 1.0  # on delta^2
    edge: float = 1000.0  # on hinge(|e| beyond the edge minus the margin)^2 (1/m^2)
    edge_margin: float = 1.0  # m kept between the car's centre line and an edge
    alat: float = 500.0  # on hinge(|a_lat| - (a_lat_max - alat_margin))^2
    alat_margin: float = 0.5  # m/s^2
    speed_limit: float = 10.0  # on hinge(v - v_max)^2 and hinge(v_min - v)^2
    prox: float = 2000.0  # ego's collision penalty on hinge(d_safe - d)^2
    prox_radius: float = 1.6  # m, RacingGame.prox_circles circles per car (two: at +-prox_offset along the
    # heading, covering the 5 x 2 m footprint)
    prox_offset: float = 1.25  # m, half the spacing of the circles (footprint_cover gives both for n circles)
    prox_margin: float = 0.6  # m
    lane: float = 20.0  # scale of the inside / outside terms (2 x contour, as KLGame: 100 vs 50)
    overtake_cap: float = 20.0  # m
    follow_gap: float = 10.0  # m between the cars' centres (5 m cars: a 5 m bumper gap)
    alat_dev: float = 0.0  # on (a_lat - v^2 kappa_race)^2 ((m/s^2)^-2), scalar or [N] per car; off by default (module docstring)


class GameArgs(NamedTuple):
    """Traced data of one racing game solve."""

    track: trk.Track
    s0: jax.Array  # [N] each car's arc length at the start of the plan (progress origin)
    cost: CostParams
    nod: object = None  # NODParams with a leading time axis [T, ...] in opinion mode "nod"
    Z: jax.Array | None = None  # [T+1, N, K] cost weights along the plan (RacingGame.weights of the opinions)


def footprint_cover(n: int, vp: VehicleParams = VehicleParams()) -> tuple[float, float]:
    """(prox_offset, prox_radius) (m) of n equal circles along the heading that just cover the
    car's length x width footprint: centres (n - 1 - 2k) * offset, offset = length / (2n),
    radius = hypot(offset, width / 2). n = 2: (1.25, 1.6008); CostParams' 1.6 is that, rounded."""
    off = vp.length / (2 * n)
    return off, float(np.hypot(off, vp.width / 2))


def collision_circles(q, p: CostParams, n: int = 2):
    """Centres of a car's n collision circles, front first, 2 prox_offset apart. q [4] -> [n, 2]."""
    h = jnp.stack([jnp.cos(q[2]), jnp.sin(q[2])])
    k = jnp.array(np.array(n - 1 - 2 * np.arange(n), float)[:, None])
    return q[None, :2] + k * p.prox_offset * h[None]


def _term_layout(n_cars: int, circles: int = 2):
    """Static layout of the residual vector: per-car blocks, then ego-vs-rival terms (3 option
    terms and circles^2 proximity pairs). Returns (names, kinds) tuples of the K residuals."""
    names, kinds = [], []
    per_car = [("contour", SQUARE), ("speed", SQUARE), ("progress", LINEAR), ("accel", SQUARE),
               ("steer", SQUARE), ("alat_hi", HINGE_SQ), ("alat_lo", HINGE_SQ), ("edge_left", HINGE_SQ),
               ("edge_right", HINGE_SQ), ("v_hi", HINGE_SQ), ("v_lo", HINGE_SQ), ("inside", SQUARE), ("outside", SQUARE), ("alat_dev", SQUARE)]
    for c in range(n_cars):
        for nm, kd in per_car:
            names.append(f"{c}.{nm}")
            kinds.append(kd)
    for j in range(1, n_cars):
        names += [f"0-{j}.overtake", f"0-{j}.follow", f"{j}-0.block"] + [f"0-{j}.prox{k}" for k in range(circles**2)]
        kinds += [LINEAR, LINEAR, SQUARE] + [HINGE_SQ] * circles**2
    return tuple(names), tuple(kinds)


N_PER_CAR = 14


def lane_toll(w_contour, w_in, w_out, d_in, d_out):
    """The least lateral cost a car can pay at one point of the track, min over e of
    w_contour e^2 + w_in (e - d_in)^2 + w_out (e - d_out)^2 (offsets d_in, d_out (m) of the
    passing lanes from the racing line; weights >= 0, shapes broadcast):
    (w_c w_in d_in^2 + w_c w_out d_out^2 + w_in w_out (d_in - d_out)^2) / (w_c + w_in + w_out).
    It depends on where the car is along the track (s), not on the lateral choice: a toll for
    being where the lanes part from the racing line (racing_cost's `toll`)."""
    num = w_contour * w_in * d_in**2 + w_contour * w_out * d_out**2 + w_in * w_out * (d_in - d_out) ** 2
    return num / (w_contour + w_in + w_out)


def racing_cost(n_cars: int, vp: VehicleParams = VehicleParams(), circles: int = 2,
                toll: bool = False) -> ResidualCost:
    """The racing game's ResidualCost for n_cars cars, each car's collision footprint `circles`
    circles (CostParams.prox_offset / prox_radius; footprint_cover gives an exact cover).

    The game state is x = (physical states [N*4], opinions z [N*K]); controls u [N, 2];
    args is a GameArgs. Player i's option weights are read from z[i], so they follow the plan
    (or from args.Z[t] when x holds the physical states only, as in RacingGame's solves).

    toll (two or more cars): each car's cost also gets -lane_toll (a linear term of weight 1) of its contour and
    lane weights at its arc length, so that its lateral terms cost 0 at their best offset
    everywhere. Without it a car pays an unavoidable toll for being where its lanes part from
    the racing line, and a finite-horizon plan lowers it by getting there later: by crawling
    through a turn where the lanes are pulled in towards the racing line
    (docs/results/experiments/lane_toll/README.txt). False: the game without it, bit
    for bit.
    """
    names, kinds = _term_layout(n_cars, circles)
    N = n_cars
    nx = 4 * N
    K0 = len(kinds)
    toll = toll and N > 1  # a solo game has no passing lanes, so no toll
    if toll:
        names, kinds = names + tuple(f"{c}.toll" for c in range(N)), kinds + (LINEAR,) * N
    lane_slot = np.array([(2, 3) if c == 0 else (1, 2) for c in range(N)])  # z slots of inside, outside

    def residuals(x, u, t, args: GameArgs):
        p = args.cost
        q = x[:nx].reshape(N, 4)
        s, e = trk.frenet(args.track, q[:, :2])
        tp = trk.lookup(args.track, s)
        prog = trk.wrap_ds(args.track, s - args.s0)
        alat = lateral_accel(q, u, vp)
        # passing lanes: the midpoints of racing line and edge, pulled towards the racing line
        # where they would be too tight to drive (Track.lane_in / lane_out < 1; exactly these
        # midpoints where the fractions are 1)
        e_in = 0.5 * (tp.e_race + tp.w_left) - (1.0 - tp.lane_in) * 0.5 * (tp.w_left - tp.e_race)
        e_out = 0.5 * (tp.e_race - tp.w_right) + (1.0 - tp.lane_out) * 0.5 * (tp.e_race + tp.w_right)
        car = jnp.stack([
            e - tp.e_race,
            q[:, 3] - p.v_scale * tp.v_ref,
            -prog,
            u[:, 0],
            u[:, 1],
            alat - (vp.a_lat_max - p.alat_margin),
            -alat - (vp.a_lat_max - p.alat_margin),
            e - (tp.w_left - p.edge_margin),
            -(tp.w_right - p.edge_margin) - e,
            q[:, 3] - vp.v_max,
            vp.v_min - q[:, 3],
            e - e_in,
            e - e_out,
            alat - q[:, 3] ** 2 * tp.kappa_race,
        ], axis=1)  # [N, N_PER_CAR]
        if N == 1:  # no car to pass: no passing lanes (module docstring)
            car = car.at[:, 11:13].set(0.0)
        pairs = []
        c0 = collision_circles(q[0], p, circles)
        d_safe = 2 * p.prox_radius + p.prox_margin
        for j in range(1, N):
            ds = trk.wrap_ds(args.track, s[0] - s[j])
            gate = jax.nn.sigmoid((-ds + 5.0) / 2.0) * jax.nn.sigmoid((20.0 + ds) / 2.0)
            # For a distant car the gate underflows to 0 (about 1.5 km away in float64, 230 m in
            # float32), where sqrt's derivative is 0/0: that NaN made the whole LQ step NaN. So the
            # root is taken only where the gate is a normal float (above finfo.tiny) and is 0
            # below it, in value and derivative; elsewhere it is bit for bit what it was.
            live = gate > jnp.finfo(gate.dtype).tiny
            root_gate = jnp.where(live, jnp.sqrt(jnp.where(live, gate, 1.0)), 0.0)
            cj = collision_circles(q[j], p, circles)
            diff = c0[:, None, :] - cj[None, :, :]
            dist = jnp.sqrt(jnp.sum(diff**2, -1) + 1e-6).reshape(circles**2)
            pairs.append(jnp.concatenate([
                jnp.stack([
                    p.overtake_cap - jnp.clip(ds, -2 * p.overtake_cap, p.overtake_cap),
                    jnp.maximum(ds + p.follow_gap, 0.0),
                    root_gate * (e[j] - e[0]),
                ]),
                d_safe - dist,
            ]))
        if toll:
            zt = x[nx:].reshape(N, K_OPTIONS) if x.shape[0] > nx else args.Z[t]
            w_lane = jnp.maximum(p.lane * jnp.take_along_axis(zt, jnp.asarray(lane_slot), 1), 0.0)  # [N, 2]
            pairs.append(-lane_toll(p.contour, w_lane[:, 0], w_lane[:, 1], e_in - tp.e_race, e_out - tp.e_race))
        return jnp.concatenate([car.reshape(-1)] + pairs)

    fixed_sel, z_sel = _weight_selectors(N, len(kinds), circles)
    toll_sel = np.zeros((N, len(kinds)))  # car c pays its own toll, weight 1
    if toll:
        toll_sel[np.arange(N), K0 + np.arange(N)] = 1.0
    alat_sel = np.zeros((N, len(kinds), N))  # car c's alat_dev slot <- CostParams.alat_dev[c]
    for c in range(N):
        alat_sel[c, c * N_PER_CAR + 13, c] = 1.0

    def weights(x, t, args: GameArgs):
        # w[i, k] = sum_j fixed_sel[j, i, k] * fixed_j + sum_o z_sel[i, k, o] * scale_o * z_o:
        # two constant selection tensors instead of scattered updates (smaller program, and
        # the Jacobian in z is a constant).
        p = args.cost
        fixed = jnp.stack([jnp.asarray(v, x.dtype) for v in (p.contour, p.speed, p.progress, p.accel, p.steer,
                                                             p.alat, p.edge, p.speed_limit, p.prox)])
        scale = jnp.asarray(z_sel[1], x.dtype) * p.lane + jnp.asarray(z_sel[2], x.dtype)
        alat_dev = jnp.broadcast_to(jnp.asarray(p.alat_dev, x.dtype), (N,))
        w = (jnp.einsum("jik,j->ik", jnp.asarray(fixed_sel, x.dtype), fixed) + jnp.einsum("iko,o->ik", scale, x[nx:])
             + jnp.einsum("ikc,c->ik", jnp.asarray(alat_sel, x.dtype), alat_dev))
        return w + jnp.asarray(toll_sel, x.dtype) if toll else w

    return ResidualCost(residuals, weights, kinds, n_res=nx)


def _weight_selectors(N: int, K: int, circles: int = 2):
    """Constant tensors mapping cost parameters and opinions to the weight matrix [N, K].
    Returns fixed_sel [9, N, K] (contour, speed, progress, accel, steer, alat, edge,
    speed_limit, prox) and (unused, lane_sel, option_sel), each [N, K, N*K_OPTIONS]: lane terms
    are scaled by CostParams.lane, option terms taken as they are."""
    fixed = np.zeros((9, N, K))
    lane = np.zeros((N, K, N * K_OPTIONS))
    opt = np.zeros((N, K, N * K_OPTIONS))
    per_car_param = [0, 1, 2, 3, 4, 5, 5, 6, 6, 7, 7]  # residual slot -> fixed parameter index
    for c in range(N):
        o = c * N_PER_CAR
        for slot, j in enumerate(per_car_param):
            fixed[j, c, o + slot] = 1.0
        inside, outside = (2, 3) if c == 0 else (1, 2)
        lane[c, o + 11, c * K_OPTIONS + inside] = 1.0
        lane[c, o + 12, c * K_OPTIONS + outside] = 1.0
    for j in range(1, N):
        o = N * N_PER_CAR + (j - 1) * (3 + circles**2)
        opt[0, o, 0] = 1.0  # ego overtake
        opt[0, o + 1, 1] = 1.0  # ego follow
        opt[j, o + 2, j * K_OPTIONS + 0] = 1.0  # rival j block
        fixed[8, 0, o + 3:o + 3 + circles**2] = 1.0  # ego proximity
    return fixed, (None, lane, opt)


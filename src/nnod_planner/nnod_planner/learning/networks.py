"""The three learned models (Flax linen MLPs) and their input features.

Notation as in the core: car state q = (x, y, psi, v) [4], joint physical state q [N, 4] (car
0 the ego), opinions / cost weights z, theta [N, K] (K = 4 padded option slots, `option_mask`
marks the real ones: ego overtake, follow, inside, outside; rival block, inside, outside).

Features (`features`, F = 3 + 3 N + 3 (N - 1), 12 for two cars): everything is relative to the
track and to the ego, so a model does not depend on where on the lap a race happens:
  track at the ego:  kappa(s_0) (1/m), w_left(s_0), w_right(s_0) (m)
  per car i:         e_i (m, lateral offset, left +), psi_i - heading(s_i) (rad, wrapped), v_i (m/s)
  per rival j >= 1:  wrap(s_j - s_0) (m, arc-length gap), e_j - e_0 (m), v_j - v_0 (m/s)
E2E-BC also sees the road ahead (`lookahead`: per car the curvature 5, 10, 20, 30 m ahead, the
offset from the racing line and the feasible speed v_ref; F = 24 for two cars): without a plan
it cannot anticipate a corner. Networks see the features standardised, (f - mean) / std with
the training set's statistics (`data.windows.normalisation_stats`, stored in each checkpoint's
sidecar).

Models (paper, "Neural Synthesis of NOD"; baselines of the experiments):
  NeuralNOD  h_eta(x_t) -> every NOD parameter eta_t (d, b, alpha, gamma, beta, delta, lam; all
             agents, `nod.constrain` makes them valid) and h_z0(x_0) -> z_0 [N, K] (opinions;
             the game's weights are `costs.opinion_weights` of them).
  MLPIG      x_t -> theta_t [N, K] = opinion_weights(z_p + network output) (bounded weights).
  E2EBC      x_t -> u_t [N, 2], tanh-bounded to the actuator box (a in [a_min, a_max],
             delta in [-delta_max, delta_max]).
Each MLP has `hidden` layers (default 5 x 256, ReLU) and a linear output layer initialised
small, so that an untrained model starts near its prior (`prior_params`: exactly at it): the
fixed-weight game's weights (`prior_weights`: ego overtake 2, inside 1; rival block 15) as the
opinions z_p (`prior_opinions`), an equilibrium of the prior NOD (d = alpha = 1, lam =
PRIOR_LAM = 1.5, beta = 0.01, gamma = delta = 0: `NOD_RAW_OFFSET`; b = d z_p - lam S(z_p) +
network term), controls at the middle of the box. Parameters are float32; inputs may be
float64 (computation promotes).

`Predictor` bundles a model with its normalisation as pure functions of (params, track, q),
used by the losses in training and by a planner at run time.
"""
from __future__ import annotations

from typing import NamedTuple, Sequence

import flax
import flax.linen as nn
import flax.traverse_util
import jax
import jax.numpy as jnp
import numpy as np

from race_sim import track as trk
from race_sim.vehicle import VehicleParams

from .. import nod as nodm
from ..costs import K_OPTIONS, default_weights, opinion_weights, option_mask, weight_opinions

MODEL_KINDS = ("neural_nod", "mlp_ig", "e2e_bc")
DEFAULT_HIDDEN = (256,) * 5


LOOKAHEAD = (5.0, 10.0, 20.0, 30.0)  # m ahead of each car at which E2E-BC sees the curvature


def lookahead(kind: str) -> bool:
    """E2E-BC maps states to controls directly, so it also sees the road ahead (the game models'
    plans look ahead themselves)."""
    return kind == "e2e_bc"


def n_features(n_cars: int, ahead: bool = False) -> int:
    return 3 + 3 * n_cars + 3 * (n_cars - 1) + (len(LOOKAHEAD) + 2) * n_cars * ahead


def features(track: trk.Track, q: jax.Array, ahead: bool = False) -> jax.Array:
    """Relative features of joint states q [..., N, 4] -> [..., F] (module docstring); with
    `ahead` also per car the curvature LOOKAHEAD m ahead (1/m), the offset from the racing line
    and the feasible speed v_ref (m/s) at the car."""
    s, e, dpsi = trk.frenet_pose(track, q[..., :2], q[..., 2])  # [..., N]
    tp = trk.lookup(track, s[..., 0])
    v = q[..., 3]
    ds = trk.wrap_ds(track, s[..., 1:] - s[..., :1])
    parts = [jnp.stack([tp.kappa, tp.w_left, tp.w_right], -1), e, dpsi, v,
             ds, e[..., 1:] - e[..., :1], v[..., 1:] - v[..., :1]]
    if ahead:
        at = trk.lookup(track, s)
        parts += [trk.lookup(track, jnp.mod(s + d, track.length)).kappa for d in LOOKAHEAD]
        parts += [e - at.e_race, at.v_ref]
    return jnp.concatenate(parts, -1)


def std_floor(n_cars: int, ahead: bool = False) -> np.ndarray:
    """Smallest standard deviation used to standardise each feature [F] (a feature that barely
    varies in a small dataset, e.g. the width of a constant-width track, is not blown up)."""
    base = [[5e-3, 0.5, 0.5], np.full(n_cars, 0.2), np.full(n_cars, 0.02), np.full(n_cars, 0.5),
            np.full(n_cars - 1, 1.0), np.full(n_cars - 1, 0.2), np.full(n_cars - 1, 0.5)]
    if ahead:
        base += [np.full(n_cars, 5e-3)] * len(LOOKAHEAD) + [np.full(n_cars, 0.2), np.full(n_cars, 0.5)]
    return np.concatenate(base)


def prior_weights(n_cars: int, block: float = 15.0) -> np.ndarray:
    """The weights an untrained model gives [N, K]: the fixed-weight game's ego (overtake 2,
    inside 1, `evaluation.methods.ego_weights`), rivals blocking with `block` (the middle of the
    data's U[0, 30]), all else (nearly) 0."""
    theta = default_weights(n_cars, block)
    theta[0, 0] = 2.0
    return theta


def prior_opinions(n_cars: int) -> np.ndarray:
    """Opinions z_p [N, K] whose cost weights (`costs.opinion_weights`) are `prior_weights`
    (weights of 0 become 1 % of their bound)."""
    return weight_opinions(prior_weights(n_cars))


def _softplus_inv(y: float) -> float:
    return float(np.log(np.expm1(y)))


PRIOR_LAM = 1.5  # the prior's attention: 1.5 x lam* (= 1 for d = alpha = 1), away from the bifurcation
# Offsets of the raw h_eta outputs, so that an untrained network gives the NOD prior
# d = alpha = 1, lam = PRIOR_LAM and (almost) no inter-option coupling beta (softplus never
# reaches 0: 0.01).
NOD_RAW_OFFSET = {"d": _softplus_inv(1.0 - 1e-3), "alpha": _softplus_inv(1.0), "lam": _softplus_inv(PRIOR_LAM - 1e-3),
                  "beta": _softplus_inv(0.01)}
# The "neutral" NOD prior (`NeuralNOD.prior`, `nnod-train --nod-prior neutral`): the ego's four
# option opinions start undecided (z_p = 0, b = 0: the bifurcation's neutral point) and the
# attention is NEUTRAL_LAM = 3 lam*. The stable branches of z = 3 tanh z, z = +-2.98, are what the
# weight map sends to "on" (overtake / follow 3.5, inside / outside 2.95) and "off" (0.03-0.07):
# the expert's option values (learning/expert.py), so that committing an opinion is choosing an
# option. In the "game" prior (the default) an option that is off sits at z_p = -2.7 to -3.5, deep
# in tanh's saturation, where the NOD is linear and lam cannot move it.
NOD_PRIORS = ("game", "neutral")
NEUTRAL_LAM = 3.0


def check_nod_prior(kind: str, nod_prior: str) -> None:
    """ValueError unless `nod_prior` is one of NOD_PRIORS, and "game" for a model without a NOD."""
    if nod_prior not in NOD_PRIORS or (kind != "neural_nod" and nod_prior != "game"):
        raise ValueError(f"nod_prior must be one of {', '.join(NOD_PRIORS)}, and 'game' for {kind} (only "
                         f"neural_nod has a NOD), got {nod_prior!r}")


def nod_sizes(n_cars: int) -> dict:
    """Leaf shapes of one step's NODParams for n_cars agents with K slots."""
    N, K = n_cars, K_OPTIONS
    return dict(d=(N, K), b=(N, K), alpha=(N, K), gamma=(N, N, K), beta=(N, K, K), delta=(N, N, K, K), lam=())


class MLP(nn.Module):
    """hidden ReLU layers, then a linear layer of `out` units initialised with std `out_std`."""

    hidden: Sequence[int]
    out: int
    out_std: float = 1e-2

    @nn.compact
    def __call__(self, f):
        for k, h in enumerate(self.hidden):
            f = nn.relu(nn.Dense(h, name=f"hidden_{k}")(f))
        return nn.Dense(self.out, kernel_init=nn.initializers.normal(self.out_std),
                        bias_init=nn.initializers.zeros, name="out")(f)


def _unflatten_active(v, n_cars):
    """Active option values v [..., A] -> [..., N, K] with zeros in the masked slots."""
    mask = option_mask(n_cars)
    idx = np.flatnonzero(mask.reshape(-1))
    out = jnp.zeros(v.shape[:-1] + (mask.size,), v.dtype).at[..., idx].set(v)
    return out.reshape(v.shape[:-1] + mask.shape)


class NeuralNOD(nn.Module):
    """h_eta: features(x_t) -> NOD parameters eta_t; h_z0: features(x_0) -> z_0 [N, K].
    `prior`: the untrained model's NOD (`NOD_PRIORS`; "game" the fixed-weight game's opinions as
    an equilibrium at lam = PRIOR_LAM, "neutral" the ego's options undecided at NEUTRAL_LAM)."""

    n_cars: int = 2
    hidden: Sequence[int] = DEFAULT_HIDDEN
    prior: str = "game"

    def prior_z(self) -> np.ndarray:
        """The prior opinions z_p [N, K] (numpy)."""
        zp = prior_opinions(self.n_cars)
        if self.prior == "neutral":
            zp = zp.copy()
            zp[0, :4] = 0.0
        return zp

    def setup(self):
        if self.prior not in NOD_PRIORS:
            raise ValueError(f"unknown NOD prior {self.prior!r}; known: {', '.join(NOD_PRIORS)}")
        self.sizes = nod_sizes(self.n_cars)
        n_eta = int(sum(np.prod(s, dtype=int) for s in self.sizes.values()))
        self.h_eta = MLP(self.hidden, n_eta)
        self.h_z0 = MLP(self.hidden, int(option_mask(self.n_cars).sum()))

    def __call__(self, f0, ft):
        """f0 [..., F] (features of x_0), ft [..., F] -> (z0 [..., N, K], NODParams [...])."""
        return self.z0(f0), self.eta(ft)

    def eta(self, f):
        """NOD parameters of features f [..., F]. The bias b = d z_p - lam S(z_p) + (network
        term) makes the prior opinions z_p an equilibrium of the untrained NOD."""
        raw = self.h_eta(f)
        lead = raw.shape[:-1]
        raw = raw.reshape((-1, raw.shape[-1]))
        leaves, o = {}, 0
        for name, shape in self.sizes.items():
            n = int(np.prod(shape, dtype=int))
            leaves[name] = raw[:, o:o + n].reshape((raw.shape[0],) + tuple(shape))
            o += n
        offsets = dict(NOD_RAW_OFFSET)
        if self.prior == "neutral":
            offsets["lam"] = _softplus_inv(NEUTRAL_LAM - 1e-3)
        for name, off in offsets.items():
            leaves[name] = leaves[name] + jnp.asarray(off, raw.dtype)
        p = nodm.constrain(nodm.NODParams(**leaves))
        mask = option_mask(self.n_cars)
        zp = jnp.asarray(self.prior_z(), raw.dtype)
        sat = jax.vmap(lambda q: nodm.saturation(zp, q, mask))(p)
        p = p._replace(b=p.b + p.d * zp - p.lam[:, None, None] * sat)
        return jax.tree_util.tree_map(lambda a: a.reshape(lead + a.shape[1:]), p)

    def z0(self, f):
        z = _unflatten_active(self.h_z0(f), self.n_cars)
        return jnp.asarray(self.prior_z(), z.dtype) + z


class MLPIG(nn.Module):
    """features(x_t) -> theta_t [N, K] (zeros in masked slots)."""

    n_cars: int = 2
    hidden: Sequence[int] = DEFAULT_HIDDEN

    @nn.compact
    def __call__(self, f):
        z = _unflatten_active(MLP(self.hidden, int(option_mask(self.n_cars).sum()), name="h_theta")(f), self.n_cars)
        return opinion_weights(jnp.asarray(prior_opinions(self.n_cars), z.dtype) + z)


def steer_feedforward(track: trk.Track, q: jax.Array, wheelbase: float) -> jax.Array:
    """The steering that holds each car on the racing line's curvature at its position,
    atan(L kappa_race(s_i)) (rad) [..., N], for joint states q [..., N, 4]."""
    s, _ = trk.frenet(track, q[..., :2])
    return jnp.arctan(wheelbase * trk.lookup(track, s).kappa_race)


class E2EBC(nn.Module):
    """features(x_t) -> u_t [N, 2] = centre + half_range * tanh(out), inside the actuator box.

    With `feedforward` the network gives the steering relative to the racing line's
    feed-forward `steer_feedforward` (passed as `ff` [..., N]; the sum is clipped to the box): a
    steering error of 0.01 rad at 35 m/s is a lateral acceleration of 4 m/s^2, far below what a
    regression on the absolute angle resolves. With `modes` M > 1 the head is a mixture
    (`mixture=True` returns the M means [..., N, M, 2] and their logits [..., N, M]); the
    control is the mean of the most probable mode. One mean regressed on demonstrations that
    pass either side of a rival (or brake behind it) from the same state lands between them;
    a mode picks one of them."""

    n_cars: int = 2
    hidden: Sequence[int] = DEFAULT_HIDDEN
    modes: int = 1
    feedforward: bool = False
    vehicle: VehicleParams = VehicleParams()

    @nn.compact
    def __call__(self, f, ff=None, mixture: bool = False):
        M, N = self.modes, self.n_cars
        out = MLP(self.hidden, (2 if M == 1 else 3 * M) * N, out_std=1e-1, name="h_u")(f)
        vp = self.vehicle
        lo = jnp.array([vp.a_min, -vp.delta_max], out.dtype)
        hi = jnp.array([vp.a_max, vp.delta_max], out.dtype)

        def box(o):  # o [..., N, (M,) 2]
            u = 0.5 * (hi + lo) + 0.5 * (hi - lo) * jnp.tanh(o)
            if not self.feedforward:
                return u
            off = ff.reshape(ff.shape + (1,) * (o.ndim - ff.ndim - 1))
            return u.at[..., 1].set(jnp.clip(u[..., 1] + off, -vp.delta_max, vp.delta_max))

        if M == 1:
            u = box(out.reshape(out.shape[:-1] + (N, 2)))
            return (u[..., None, :], jnp.zeros(u.shape[:-1] + (1,), u.dtype)) if mixture else u
        out = out.reshape(out.shape[:-1] + (N, M, 3))
        mu, logits = box(out[..., :2]), out[..., 2]
        return (mu, logits) if mixture else mode_control(mu, logits)


def mode_control(mu, logits):
    """The mean of the most probable mode [..., N, 2] of a control mixture (E2EBC)."""
    k = jnp.argmax(logits, -1)
    return jnp.take_along_axis(mu, k[..., None, None], -2)[..., 0, :]


def prior_params(params):
    """`params` with every output layer zeroed: the model's exact prior (an untrained network's
    small random output layer moves it slightly), a candidate of checkpoint selection."""
    flat = flax.traverse_util.flatten_dict(params)
    return flax.traverse_util.unflatten_dict({k: (jnp.zeros_like(v) if "out" in k else v) for k, v in flat.items()})


class Norm(NamedTuple):
    """Standardisation of the features: (f - mean) / std, each [F]."""

    mean: jax.Array
    std: jax.Array

    def apply(self, f):
        return (f - self.mean) / self.std

    @staticmethod
    def identity(n_cars: int) -> "Norm":
        F = n_features(n_cars)
        return Norm(np.zeros(F), np.ones(F))

    @staticmethod
    def identity_for(kind: str, n_cars: int) -> "Norm":
        F = n_features(n_cars, lookahead(kind))
        return Norm(np.zeros(F), np.ones(F))


def make_module(kind: str, n_cars: int = 2, hidden: Sequence[int] = DEFAULT_HIDDEN, modes: int = 1,
                feedforward: bool = False, nod_prior: str = "game") -> nn.Module:
    """The Flax module of a model kind (`MODEL_KINDS`)."""
    hidden = tuple(int(h) for h in hidden)
    if kind == "neural_nod":
        return NeuralNOD(n_cars, hidden, nod_prior)
    if kind == "mlp_ig":
        return MLPIG(n_cars, hidden)
    if kind == "e2e_bc":
        return E2EBC(n_cars, hidden, modes, feedforward)
    raise ValueError(f"unknown model kind {kind!r}; known: {', '.join(MODEL_KINDS)}")


class Predictor(NamedTuple):
    """A model with its normalisation as pure functions of (params, track, q).

    neural_nod: z0(params, track, q0 [N, 4]) -> [N, K];
                eta(params, track, Q [T, N, 4]) -> NODParams with leading axis [T]
    mlp_ig:     theta(params, track, Q [T+1, N, 4]) -> [T+1, N, K]
    e2e_bc:     control(params, track, Q [..., N, 4]) -> [..., N, 2]
    """

    kind: str
    module: nn.Module
    norm: Norm

    @property
    def n_cars(self) -> int:
        return self.module.n_cars

    def init(self, key, dtype=jnp.float32):
        F = n_features(self.module.n_cars, lookahead(self.kind))
        f = jnp.zeros((F,), dtype)
        if self.kind == "neural_nod":
            return jax.jit(self.module.init)(key, f, f)["params"]
        if self.kind == "e2e_bc" and self.module.feedforward:
            return jax.jit(self.module.init)(key, f, jnp.zeros((self.module.n_cars,), dtype))["params"]
        return jax.jit(self.module.init)(key, f)["params"]

    def _f(self, track, q):
        return self.norm.apply(features(track, q, lookahead(self.kind)))

    def z0(self, params, track, q0):
        return self.module.apply({"params": params}, self._f(track, q0), method=NeuralNOD.z0)

    def eta(self, params, track, Q):
        return self.module.apply({"params": params}, self._f(track, Q), method=NeuralNOD.eta)

    def theta(self, params, track, Q):
        return self.module.apply({"params": params}, self._f(track, Q))

    def _ff(self, track, Q):
        return steer_feedforward(track, Q, self.module.vehicle.wheelbase) if self.module.feedforward else None

    def control(self, params, track, Q):
        return self.module.apply({"params": params}, self._f(track, Q), self._ff(track, Q))

    def mixture(self, params, track, Q):
        """e2e_bc: (means [..., N, M, 2], logits [..., N, M]) of the control modes."""
        return self.module.apply({"params": params}, self._f(track, Q), self._ff(track, Q), mixture=True)


def make_predictor(kind: str, n_cars: int = 2, hidden: Sequence[int] = DEFAULT_HIDDEN,
                   norm: Norm | None = None, modes: int = 1, feedforward: bool = False,
                   nod_prior: str = "game") -> Predictor:
    """`modes`, `feedforward`: e2e_bc's control head (E2EBC); the game models have neither.
    `nod_prior`: neural_nod's prior NOD (`NOD_PRIORS`)."""
    if int(modes) < 1 or (kind != "e2e_bc" and (int(modes) != 1 or feedforward)):
        raise ValueError(f"modes must be >= 1, and 1 without feedforward for {kind!r} (only e2e_bc has a "
                         f"control head), got modes={modes!r}, feedforward={feedforward!r}")
    check_nod_prior(kind, nod_prior)
    norm = Norm.identity_for(kind, n_cars) if norm is None else Norm(jnp.asarray(norm.mean), jnp.asarray(norm.std))
    return Predictor(kind, make_module(kind, n_cars, hidden, int(modes), bool(feedforward), nod_prior), norm)

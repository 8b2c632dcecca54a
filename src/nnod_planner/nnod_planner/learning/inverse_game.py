"""The differentiable inverse game (maximum likelihood) and the three models' losses.

Notation as in `ilq_game`: game state x = (q [N*4], z [N*K]), controls u [N, 2], horizon T.
A *window* is an observed stretch of a race: states x [T+1, N*4] (physical only), controls
u [T, N, 2], and boolean masks of the same shapes (True = observed). Masked values are never
read: they are replaced before any arithmetic, so changing them cannot change a loss.

Inverse game, after Li et al. (2023, *Cost inference for feedback dynamic games from noisy
partial state observations and incomplete trajectories*):
  1. Opinion inputs from the model, as the run-time policy forms them (learned_policy):
     neural_nod carries its opinions into the window from the race before it (`carried_opinions`)
     and holds eta = h_eta(x_0) along the plan (opinion mode "nod", bounded weight map);
     mlp_ig gives theta = h(x_0) (a fixed-weight game).
     x_t here are the observed states with unobserved entries interpolated in time from the
     observed ones (`fill_masked`); at run time a planner feeds its warm-start plan instead.
  2. Forward game: the ILQ feedback-Nash solve (`RacingGame.solve`) from x_0 with every input
     under `jax.lax.stop_gradient` -> (X*, U*), warm-started from the observed controls and
     restarted from its own solution until the controls stop moving (`forward_solve`). No
     gradient flows through the solver's iterations (a `while_loop`), which keeps compile time
     and memory bounded and the gradient defined even where the solver stopped early.
  3. The LQ approximation is rebuilt at the converged trajectory with the *parameter-
     dependent* costs: the solver's own `ilq_game.lq_approximation` at (X*, U*) with the player
     weights read from the model's opinion trajectory z_t(phi) (`RacingGame.opinions`: the NOD
     rollout from z_0 with eta_t, or theta_t; numerically equal to X*'s opinions). As in the
     forward solve, the game is played on the physical states (n = 4 N; opinions are
     autonomous, racing_game's docstring); it is solved differentiably with the solver's
     regularisation (`ilq_game.solve_lq_approximation`: ordinary autodiff through the Riccati
     recursion).
  4. The affine feedback policy u_t = U*_t - P_t (x_t - X*_t) - alpha_t is rolled out through
     the physical dynamics from x_0 (`ilq_game.feedback_rollout`, the solver's forward pass). d alpha / d phi is the first-order sensitivity of the LQ
     game's equilibrium to the cost weights, which is the gradient path (P propagates the
     deviations it causes). alpha's *value* at the forward solution is a solver residual
     (the ILQ stops on a small cost change, or where the box limits or the line search block
     a step); it is subtracted (alpha - stop_gradient(alpha)), so the prediction equals the
     forward solution in value and the loss of noise-free data at the true parameters is ~0.
  5. Loss = Gaussian negative log-likelihood of the observed entries only:
       0.5 * sum_obs (x_pred - x_obs)^2 / sigma_x^2 + 0.5 * sum_obs (u_pred - u_obs)^2 / sigma_u^2,
     divided by the number of observed entries (heading differences wrapped). x_0 is the
     rollout's start, so only t >= 1 states count.
E2E-BC: u_t = h(x_t) against the observed controls, the same masked Gaussian (i.e. a masked
MSE scaled by sigma_u), no game.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import logsumexp

from race_sim import track as trk
from race_sim.timing import DT

from .. import nod as nodm
from ..costs import CostParams, GameArgs, option_mask
from ..ilq_game import GameSolution, feedback_rollout, lq_approximation, solve_lq_approximation
from ..racing_game import RacingGame, planned_cost
from .learned_policy import opinion_eta
from .networks import NEUTRAL_LAM, Predictor, mode_control


class Sigma(NamedTuple):
    """Observation standard deviations of the Gaussian likelihood (per car component)."""

    x: tuple = (0.5, 0.5, 0.05, 0.5)  # x, y (m), psi (rad), v (m/s)
    u: tuple = (1.0, 0.02)  # a (m/s^2), delta (rad)


class Window(NamedTuple):
    """Observed window (any extra leading batch axes allowed)."""

    x: jax.Array  # [T+1, N*4]
    mask_x: jax.Array  # [T+1, N*4] bool
    u: jax.Array  # [T, N, 2]
    mask_u: jax.Array  # [T, N, 2] bool
    u_warm: jax.Array | None = None  # [T, N, 2] warm start of the forward solve (previous equilibrium)
    warm: jax.Array | None = None  # [] bool: start the forward solve from u_warm
    ctx: "OpinionContext | None" = None  # neural_nod: where the window's carried opinions come from
    theta: jax.Array | None = None  # [N, K] the recorded weights at the first tick (NaN: none; `weight_error`)


class OpinionContext(NamedTuple):
    """The L ticks of the race before a window, so that its opinions are carried as at run time
    (`carried_opinions`): z_hist [N, K] the opinions at tick start - L (the race unrolled with
    the current parameters, held fixed: truncated backpropagation through L ticks), q_hist
    [L, N, 4] the (filled) states of ticks start - L .. start - 1, valid [L] (tick >= 0), first
    [L] (tick == 0: z = h_z0 there), at_start [] (the window starts the race: z = h_z0(x_0))."""

    z_hist: jax.Array
    q_hist: jax.Array
    valid: jax.Array
    first: jax.Array
    at_start: jax.Array


def check_observed(mask_x, mask_u) -> None:
    """Raise ValueError if some window (leading axes allowed) has no observed entry at all.
    Needs concrete masks (numpy or a non-traced array)."""
    mx = np.asarray(mask_x, bool)
    mu = np.asarray(mask_u, bool)
    bx = mx.reshape((-1,) + mx.shape[-2:]).any(axis=(1, 2))
    bu = mu.reshape((-1,) + mu.shape[-3:]).any(axis=(1, 2, 3))
    empty = np.flatnonzero(~(bx | bu))
    if empty.size:
        raise ValueError(f"window(s) {empty.tolist()} have no observed entry (every state and control "
                         f"masked): nothing to learn from; drop them")


def _concrete(*arrays) -> bool:
    return not any(isinstance(a, jax.core.Tracer) for a in arrays)


def fill_masked(x, mask):
    """Unobserved entries of x [T+1, D] replaced by linear interpolation in time between the
    nearest observed values of the same entry (the nearest one at the ends; 0 where an entry
    is never observed). Reads observed values only."""
    T1 = x.shape[0]
    t = jnp.arange(T1)[:, None]
    xv = jnp.where(mask, x, 0.0)
    prev = jax.lax.cummax(jnp.where(mask, t, -1), axis=0)
    nxt = jax.lax.cummin(jnp.where(mask, t, T1), axis=0, reverse=True)
    xp = jnp.take_along_axis(xv, jnp.clip(prev, 0, T1 - 1), 0)
    xn = jnp.take_along_axis(xv, jnp.clip(nxt, 0, T1 - 1), 0)
    hp, hn = prev >= 0, nxt < T1
    w = (t - prev) / jnp.maximum(nxt - prev, 1)
    interp = jnp.where(hp & hn, xp + w * (xn - xp), jnp.where(hp, xp, jnp.where(hn, xn, 0.0)))
    return jnp.where(mask, xv, interp)


def forward_solve(game: RacingGame, track, cost: CostParams, q0, z0, opin, U0, restarts: int = 8,
                  du_tol: float = 1e-5):
    """The forward game with gradients stopped: q0 [N, 4], z0 [N, K], U0 [T, N, 2] -> GameSolution.

    The ILQ solve is restarted from its own solution until the controls move by less than
    `du_tol` (at most `restarts` solves): the solver stops on a small change of the summed
    cost, which a Nash step blocked by the line search can fake; a restart that leaves the
    controls in place is a fixed point of the LQ step (alpha ~ 0), i.e. an equilibrium."""
    sg = jax.lax.stop_gradient
    q0, z0, U0, opin = sg(q0), sg(z0), sg(U0), sg(opin)
    T, N, m = U0.shape
    dt = U0.dtype
    empty = GameSolution(jnp.zeros((T + 1, game.nx), dt), U0, jnp.zeros((T, N, m, 4 * N), dt), jnp.zeros((T, N, m), dt),
                         jnp.zeros((N,), dt), jnp.array(0), jnp.array(False))

    def cond(s):
        return (s[0] < restarts) & (s[2] > du_tol)

    def body(s):
        k, sol, _ = s
        new = game.solve(track, q0, z0, sol.U, cost, opin)
        return k + 1, new, jnp.max(jnp.abs(new.U - sol.U))

    _, sol, _ = jax.lax.while_loop(cond, body, (0, empty, jnp.asarray(jnp.inf, dt)))
    return sol


def lq_policy_rollout(game: RacingGame, track, cost: CostParams, sol, q0, z0, opin):
    """Steps 3-4 of the module docstring: the LQ game rebuilt at the (stop-gradient) forward
    solution with the parameter-dependent opinions, solved differentiably, and its affine
    policy rolled out from q0. Returns (Q [T+1, N, 4], U [T, N, 2]).

    The game is the forward solve's: physical states (n = 4 N), weights read from the
    opinion trajectory z_t(phi) (`racing_game.planned_cost`). `ilq_game.lq_approximation`
    builds it at the stopped-gradient trajectory, so z_t(phi) enters through the
    weights only and no second derivative of the residuals is ever formed."""
    N, T = game.n_cars, game.horizon
    nq = 4 * N
    sg = jax.lax.stop_gradient
    s0, _ = trk.frenet(track, q0[:, :2])
    Z = game.opinions(z0, opin)  # [T+1, N, K], depends on the parameters
    args = GameArgs(track=track, s0=sg(s0), cost=cost, Z=game.weights(Z))
    Xs, Us = sg(sol.X[:, :nq]), sg(sol.U)
    lq = lq_approximation(game.physical_dynamics, planned_cost(N, game.vehicle, game.prox_circles, game.lane_toll), Xs, Us, args)
    P, ff = solve_lq_approximation(lq._replace(A=sg(lq.A), B=sg(lq.B)))  # ff: the LQ alpha (not NOD's)

    # The feed-forward's value at the forward solution is a residual of the solver (it stops on
    # a small cost change, or with a step the box limits or the line search block): it is
    # removed, its gradient kept, so the rollout reproduces the forward solution in value.
    ff = ff - sg(ff)
    q_start = q0.reshape(-1).astype(Xs.dtype)
    Qp, Up = feedback_rollout(game.physical_dynamics, q_start, Xs, Us, P, ff, args, project_u=game.project_u)
    return Qp.reshape(T + 1, N, 4), Up


def masked_gaussian(Qp, Up, w: Window, sigma: Sigma):
    """(sum of 0.5 r^2 / sigma^2 over observed entries, number of observed entries) of one
    window; states from t = 1 on (x_0 starts the rollout)."""
    N = Qp.shape[-2]
    x = jnp.where(w.mask_x, w.x, 0.0)
    u = jnp.where(w.mask_u, w.u, 0.0)
    dx = Qp.reshape(Qp.shape[0], N * 4) - x
    is_psi = jnp.tile(jnp.arange(4) == 2, N)
    dx = jnp.where(is_psi, trk.wrap_angle(dx), dx)
    sx = jnp.tile(jnp.asarray(sigma.x, dx.dtype), N)
    rx = jnp.where(w.mask_x, dx / sx, 0.0)[1:]
    ru = jnp.where(w.mask_u, (Up - u) / jnp.asarray(sigma.u, dx.dtype), 0.0)
    n = jnp.sum(w.mask_x[1:]) + jnp.sum(w.mask_u)
    return 0.5 * (jnp.sum(rx * rx) + jnp.sum(ru * ru)), n


def mixture_nll(mu, logits, w: Window, sigma: Sigma):
    """(sum over observed (tick, car) of -log sum_m pi_m exp(-0.5 |r_m|^2), number of observed
    control entries) of one window for a control mixture: means mu [T, N, M, 2], logits
    [T, N, M], r_m = (u - mu_m) / sigma.u over the observed entries; pi = softmax(logits).
    With M = 1 this is the control part of `masked_gaussian`."""
    u = jnp.where(w.mask_u, w.u, 0.0)
    r = jnp.where(w.mask_u[..., None, :], (mu - u[..., None, :]) / jnp.asarray(sigma.u, mu.dtype), 0.0)
    logp = jax.nn.log_softmax(logits, -1) - 0.5 * jnp.sum(r * r, -1)  # [T, N, M]
    nll = -logsumexp(logp, -1)
    return jnp.sum(jnp.where(jnp.any(w.mask_u, -1), nll, 0.0)), jnp.sum(w.mask_u)


def filled_states(w: Window, n_cars: int):
    """A window's states with the unobserved entries filled (`fill_masked`) -> [T+1, N, 4]."""
    return fill_masked(w.x, w.mask_x).reshape(w.x.shape[0], n_cars, 4)


def _filled(game: RacingGame, track, w: Window):
    """Filled states Qf [T+1, N, 4] and the forward solve's warm start U0 [T, N, 2]: w.u_warm
    where w.warm, else the observed controls where observed and the centre-line cold start."""
    Qf = filled_states(w, game.n_cars)
    U_cold = game.initial_controls(track, Qf[0])
    U0 = jnp.where(w.mask_u, jnp.where(w.mask_u, w.u, 0.0), U_cold)
    if w.u_warm is not None:  # amortised warm start: the window's equilibrium of a previous step
        U0 = jnp.where(w.warm, w.u_warm.astype(U0.dtype), U0)
    return Qf, U0


def carried_opinions(pred: Predictor, game: RacingGame, params, track, ctx: OpinionContext, q_start, guard: bool = True):
    """The opinions z [N, K] the run-time policy carries into a window that starts at q_start
    [N, 4]: `learned_policy.opinion_unroll`'s step over the context's L ticks (differentiable in
    the parameters over those ticks)."""
    mask = option_mask(pred.n_cars)

    def body(z, inp):
        q, valid = inp
        # one tick of the recorded race (DT, not the plan step game.dt)
        zn = nodm.nod_step(z, opinion_eta(pred, params, track, q, guard), mask, DT, game.nod_method)
        return jnp.where(valid, zn, z), None

    # a context that reaches back to the race's tick 0 starts there from h_z0 (the ticks before
    # it are not valid), one network evaluation instead of one per tick
    start = jnp.where(jnp.any(ctx.first), pred.z0(params, track, ctx.q_hist[jnp.argmax(ctx.first)]), ctx.z_hist)
    z, _ = jax.lax.scan(body, start, (ctx.q_hist, ctx.valid))
    return jnp.where(ctx.at_start, pred.z0(params, track, q_start), z)


def opinion_inputs(pred: Predictor, game: RacingGame, params, track, Qf, ctx=None, guard: bool = True):
    """The model's opinion inputs of a window with filled states Qf [T+1, N, 4]: (z0, opin).
    neural_nod: the carried opinions (`carried_opinions`; h_z0(x_0) without a context) and
    eta = opinion_eta(x_0) with a leading [1] axis (held along the plan, as at run time);
    mlp_ig: theta = h(x_0) as fixed weights (opin None)."""
    if pred.kind == "neural_nod":
        z = pred.z0(params, track, Qf[0]) if ctx is None else carried_opinions(pred, game, params, track, ctx, Qf[0], guard)
        eta = opinion_eta(pred, params, track, Qf[0], guard)
        return z, jax.tree_util.tree_map(lambda a: a[None], eta)
    if pred.kind == "mlp_ig":
        return pred.theta(params, track, Qf[0]), None
    raise ValueError(f"{pred.kind} plays no game")


WEIGHT_TARGETS = ("weights", "options", "margin")
OPTION_ON = 1.0  # a recorded ego weight above this marks its option slot as on (the expert's are 0, 2 or 3)


def option_margin(lam: float = NEUTRAL_LAM) -> float:
    """The stable branch z_b > 0 of z = lam tanh z (the neutral NOD prior's: 2.98, where the weight
    map gives the expert's option values): the margin of target "margin"."""
    z = lam
    for _ in range(200):
        z = lam * np.tanh(z)
    return float(z)


def check_weight_target(kind: str, target: str) -> None:
    """ValueError unless `target` is one of WEIGHT_TARGETS, and "weights" for a model without opinions."""
    if target not in WEIGHT_TARGETS or (target != "weights" and kind != "neural_nod"):
        raise ValueError(f"weight_target must be one of {', '.join(WEIGHT_TARGETS)}, and 'weights' for {kind} "
                         f"(only neural_nod has opinions), got {target!r}")


def weight_error(pred: Predictor, game: RacingGame, params, track, batch: Window, target: str = "weights"):
    """The ego's recorded option as a training signal (`nnod-train --weight-loss`): over a batch
    (leading axis B) of windows, (sum, count) of a per-slot error of the model's 4 ego slots at
    each window's first tick against the recorded weights (batch.theta [B, N, K],
    /ego/cost_weights; a window whose ego row is not recorded counts 0).
      target "weights": squared error of the weights (weight^2). Neural NOD's weights are the
        bounded map of its carried opinions (`opinion_inputs`), MLP-IG's h(x_0).
      target "options" (neural_nod): each carried opinion z_l read as the log-odds that slot l is
        on (recorded weight > OPTION_ON), the logistic loss log(1 + exp(-y_l z_l)), y_l = +-1
        (nats). Its minimiser is the calibrated log-odds, so undecided where the option is hard to
        predict (docs/results/experiments/option_logits/).
      target "margin" (neural_nod): the hinge max(0, m - y_l z_l), m = `option_margin()`. Its
        minimiser is the decision: z = +m where P(on | x) > 1/2, else -m (a committed branch).
    Units of the count: entries."""
    from ..costs import opinion_weights

    check_weight_target(pred.kind, target)
    m = option_margin() if target == "margin" else None

    def one(w):
        Qf = filled_states(w, pred.n_cars)
        z, _ = opinion_inputs(pred, game, params, track, Qf, w.ctx)
        rec = w.theta[0, :4]
        ok = jnp.all(jnp.isfinite(rec))
        rec = jnp.where(ok, rec, 0.0)
        if target == "weights":
            th = opinion_weights(z) if pred.kind == "neural_nod" else z
            e = (th[0, :4] - rec) ** 2
        else:
            yz = jnp.where(rec > OPTION_ON, 1.0, -1.0) * z[0, :4]  # y_l z_l
            e = jax.nn.softplus(-yz) if target == "options" else jax.nn.relu(m - yz)
        return jnp.sum(jnp.where(ok, e, 0.0)), 4.0 * ok

    err, n = jax.vmap(one)(batch)
    return jnp.sum(err), jnp.sum(n)


class ConstantWeights(NamedTuple):
    """A stand-in for MLP-IG whose cost weights are free parameters, constant over the window:
    theta = base with slots `free` ((car, option) pairs) set to params["theta"] [len(free)].
    For parameter recovery (a game's known weight fitted by the same inverse game)."""

    base: np.ndarray  # [N, K]
    free: tuple  # ((i, l), ...)
    kind: str = "mlp_ig"

    @property
    def n_cars(self) -> int:
        return int(np.shape(self.base)[0])

    def init(self, value) -> dict:
        return {"theta": jnp.full((len(self.free),), value, jnp.float64)}

    def theta(self, params, track, q):
        """theta [N, K] (the same for every state q)."""
        i, l = zip(*self.free)
        return jnp.asarray(self.base, params["theta"].dtype).at[np.array(i), np.array(l)].set(params["theta"])


def game_for(kind: str, n_cars: int, horizon: int, max_iter: int = 50, tol: float = 1e-6,
             dt: float = DT) -> RacingGame:
    """The racing game a model kind's inverse game solves ("nod" opinions or fixed weights),
    with plan steps of `dt` s.
    The forward solve is run tighter than a planner's (50 iterations, relative cost change
    1e-6): the LQ rebuild assumes an equilibrium, where the Newton step alpha is ~0; the
    planner's 5e-3 stops on a small cost change that can leave alpha at metres per step. For the
    same reason it never stops on a stall (stall_stop 0): a planner's anytime answer is not an
    equilibrium."""
    opinion = {"neural_nod": "nod", "mlp_ig": "fixed"}.get(kind)
    if opinion is None:
        raise ValueError(f"{kind} plays no game")
    return RacingGame(n_cars=n_cars, horizon=horizon, dt=dt, opinion=opinion, max_iter=max_iter, tol=tol, stall_stop=0,
                      weight_map="bounded" if kind == "neural_nod" else "identity")


def forward_batch(game: RacingGame, track, cost: CostParams, q0, z0, opin, U0, restarts: int = 8):
    """`forward_solve` of every window of a batch (leading axis B of q0, z0, opin, U0) ->
    GameSolution with leading axis B. On several devices `steps.make_steps` runs it per device
    (shard_map), so each device iterates until its own windows are done."""
    sg = jax.lax.stop_gradient
    one = lambda q, z, o, u: forward_solve(game, track, cost, q, z, o, u, restarts)
    return jax.vmap(one)(sg(q0), sg(z0), sg(opin), sg(U0))


def model_predictions(pred: Predictor, game: RacingGame | None, cost: CostParams, params, track, batch: Window,
                      restarts: int = 8):
    """A model's predictions for a batch (leading axis B) of windows: (Q [B, T+1, N, 4],
    U [B, T, N, 2]). The inverse game's equilibrium for neural_nod / mlp_ig (`forward_batch`,
    then `lq_policy_rollout`); for e2e_bc the filled observed states and h(x_t)."""
    N = pred.n_cars
    if pred.kind == "e2e_bc":
        def bc(w):
            Qf = filled_states(w, N)
            return Qf, pred.control(params, track, Qf[:-1])

        return jax.vmap(bc)(batch)

    def inputs(w):
        Qf, U0 = _filled(game, track, w)
        return (Qf[0], U0) + opinion_inputs(pred, game, params, track, Qf, w.ctx)

    q0, U0, z0, opin = jax.vmap(inputs)(batch)
    sol = forward_batch(game, track, cost, q0, z0, opin, U0, restarts)
    return jax.vmap(lambda s, q, z, o: lq_policy_rollout(game, track, cost, s, q, z, o))(sol, q0, z0, opin)


def batch_loss(pred: Predictor, game, cost: CostParams, sigma: Sigma, params, track, batch: Window,
               predictions: bool = False, restarts: int = 8):
    """Mean NLL per observed entry over a batch (leading axis B) of windows: the inverse game
    (neural_nod, mlp_ig) or behaviour cloning (e2e_bc, controls only; with control modes the
    mixture's NLL, `mixture_nll`). Returns (loss, aux) with
    aux = (sse sum, observed count) and, with `predictions`, the predictions Q [B, T+1, N, 4],
    U [B, T, N, 2]. `restarts` bounds the forward solves (`forward_solve`). Raises ValueError
    for a window with nothing observed when the masks are concrete (outside jit); under jit such
    a window simply contributes nothing."""
    if _concrete(batch.mask_x, batch.mask_u):
        check_observed(batch.mask_x, batch.mask_u)
    if pred.kind == "e2e_bc" and pred.module.modes > 1:  # one network pass for the loss and the controls
        Qp = jax.vmap(lambda w: filled_states(w, pred.n_cars))(batch)
        mu, logits = jax.vmap(lambda q: pred.mixture(params, track, q[:-1]))(Qp)
        Up = mode_control(mu, logits)
        sse, n = jax.vmap(lambda m, lg, w: mixture_nll(m, lg, w, sigma))(mu, logits, batch)
    else:
        Qp, Up = model_predictions(pred, game, cost, params, track, batch, restarts)
        if pred.kind == "e2e_bc":
            batch = batch._replace(mask_x=jnp.zeros_like(batch.mask_x))
        sse, n = jax.vmap(lambda q, u, w: masked_gaussian(q, u, w, sigma))(Qp, Up, batch)
    S, C = jnp.sum(sse), jnp.sum(n)
    aux = (S, C) + ((Qp, Up) if predictions else ())
    return S / jnp.maximum(C, 1), aux

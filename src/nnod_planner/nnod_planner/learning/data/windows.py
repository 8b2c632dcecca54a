"""The training view of a dataset: fixed-length windows of its episodes, the races' filled
states and opinion contexts, and the normalisation statistics of the features.
"""
from __future__ import annotations

from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ...costs import K_OPTIONS
from .bags import Episode


class Windows(NamedTuple):
    """Fixed-length windows (numpy): x [B, W+1, N*4], mask_x, u [B, W, N, 2], mask_u;
    episode [B] (index into the episode list), start [B] (first tick); skipped = windows left
    out because some state entry is never observed in them (the game cannot be started);
    theta [B, N, K] the recorded weights at the first tick (NaN where not recorded)."""

    x: np.ndarray
    mask_x: np.ndarray
    u: np.ndarray
    mask_u: np.ndarray
    episode: np.ndarray
    start: np.ndarray
    skipped: int = 0
    theta: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def take(self, idx) -> "Windows":
        idx = np.asarray(idx)
        return Windows(self.x[idx], self.mask_x[idx], self.u[idx], self.mask_u[idx], self.episode[idx],
                       self.start[idx], 0, None if self.theta is None else self.theta[idx])


def make_windows(episodes: Sequence[Episode], length: int, stride: int | None = None,
                 episode_ids: Sequence[int] | None = None, every: int = 1) -> Windows:
    """Cut episodes into windows of `length` plan steps (length + 1 states), one window every
    `stride` ticks. A plan step spans `every` recorded ticks (`ticks_per_step`: plan step /
    control period): a window samples the states of ticks k, k + every, ..., k + length * every
    and the controls applied at ticks k, k + every, ..., so that plan step j is compared with
    tick k + j * every (the control a receding-horizon planner applies at a tick is its plan's
    first). Raises ValueError for a window with nothing observed; skips (and counts) windows
    where a state entry is never observed."""
    from ..inverse_game import check_observed

    stride = length if stride is None else int(stride)
    if length < 1 or stride < 1 or every < 1:
        raise ValueError("window length, stride and ticks per plan step must be >= 1")
    ids = range(len(episodes)) if episode_ids is None else episode_ids
    span = length * every  # ticks a window covers
    xs, mxs, us, mus, ep, st, th = [], [], [], [], [], [], []
    skipped = 0
    for e_i in ids:
        e = episodes[e_i]
        S = e.u.shape[0]
        for k in range(0, S - span + 1, stride):
            tx, tu = slice(k, k + span + 1, every), slice(k, k + span, every)
            mx, mu = e.mask_x[tx], e.mask_u[tu]
            check_observed(mx[None], mu[None])
            if not mx.any(axis=0).all():
                skipped += 1
                continue
            xs.append(np.where(mx, e.x[tx], 0.0))
            mxs.append(mx)
            us.append(np.where(mu, e.u[tu], 0.0))
            mus.append(mu)
            ep.append(e_i)
            st.append(k)
            th.append(np.full(e.u.shape[1:2] + (K_OPTIONS,), np.nan) if e.theta is None else e.theta[k])
    if not xs:
        raise ValueError(f"no usable window of {length} steps ({span} ticks) in {len(list(ids))} episode(s)")
    return Windows(np.stack(xs), np.stack(mxs), np.stack(us), np.stack(mus), np.asarray(ep), np.asarray(st), skipped,
                   np.stack(th))


def ticks_per_step(plan_dt: float) -> int:
    """Recorded ticks (control periods, race_sim.timing.DT) per plan step of `plan_dt` s; raises
    ValueError unless plan_dt is a whole number of control periods (the windows sample ticks)."""
    from race_sim.timing import DT

    n = int(round(plan_dt / DT))
    if n < 1 or abs(n * DT - plan_dt) > 1e-9:
        raise ValueError(f"plan_dt {plan_dt} s is not a whole number of control periods ({DT} s): training "
                         f"windows sample the recorded ticks")
    return n


def interacting(w: Windows, track, n_cars: int, behind: float = 20.0) -> np.ndarray:
    """[B] bool: at the window's first state the ego is 0-`behind` m (along the track) behind
    some rival whose position is observed there: the windows where a pass is decided."""
    q0 = w.x[:, 0].reshape(len(w), n_cars, 4)
    seen = w.mask_x[:, 0].reshape(len(w), n_cars, 4)[..., :2].all(-1)  # [B, N]
    lead = np.asarray(_ego_lead(track, jnp.asarray(q0[..., :2])))  # [B, N-1]: ego ahead > 0
    near = (lead < 0) & (lead > -behind) & seen[:, :1] & seen[:, 1:]
    return near.any(-1)


@jax.jit  # one compile per window count (op by op, the Frenet query compiled ~10 s of kernels)
def _ego_lead(track, xy):
    """[B, N-1] m along the track the ego (car 0) is ahead of each rival; xy [B, N, 2]."""
    from race_sim.track import frenet, wrap_ds

    s, _ = frenet(track, xy.reshape(-1, 2))
    s = s.reshape(xy.shape[:2])
    return wrap_ds(track, s[:, :1] - s[:, 1:])


def epoch_order(n: int, rng: np.random.Generator, extra: np.ndarray | None = None, factor: int = 1) -> np.ndarray:
    """One epoch's window order: a permutation of range(n) in which the windows flagged in
    `extra` [n] bool appear `factor` times (oversampling; factor 1 = a plain permutation)."""
    idx = np.arange(n)
    if factor > 1 and extra is not None:
        idx = np.concatenate([idx] + [np.flatnonzero(extra)] * (factor - 1))
    return rng.permutation(idx)


def concat_windows(a: Windows, b: Windows) -> Windows:
    """The windows of a then b (b's episode indices shifted past a's)."""
    off = int(a.episode.max()) + 1 if len(a) else 0
    cat = lambda f: np.concatenate([getattr(a, f), getattr(b, f)])
    nan = lambda w: np.full(w.u.shape[:1] + w.u.shape[2:3] + (K_OPTIONS,), np.nan) if w.theta is None else w.theta
    return Windows(cat("x"), cat("mask_x"), cat("u"), cat("mask_u"), np.concatenate([a.episode, b.episode + off]),
                   cat("start"), a.skipped + b.skipped, np.concatenate([nan(a), nan(b)]))


def pad_windows(w: Windows, horizon: int) -> Windows:
    """Windows of W steps extended to `horizon` >= W steps with unobserved (masked) entries:
    the inverse game then plays the planners' horizon and is compared with the first W steps."""
    B, W1, D = w.x.shape
    extra = horizon + 1 - W1
    if extra < 0:
        raise ValueError(f"horizon {horizon} is shorter than the windows ({W1 - 1} steps)")
    if extra == 0:
        return w
    pad = lambda a, n: np.concatenate([a, np.zeros((B, n) + a.shape[2:], a.dtype)], 1)
    return Windows(pad(w.x, extra), pad(w.mask_x, extra), pad(w.u, extra), pad(w.mask_u, extra), w.episode,
                   w.start, w.skipped, w.theta)


def filled_races(episodes: Sequence[Episode], n_cars: int = 2) -> np.ndarray:
    """Every race's states with unobserved entries filled as the losses fill them
    (`inverse_game.fill_masked`) -> [E, S+1, N, 4] (races of equal length)."""
    from ..inverse_game import fill_masked

    lengths = {e.x.shape[0] for e in episodes}
    if len(lengths) != 1:
        raise ValueError(f"races of different lengths {sorted(lengths)}: one dataset has one race duration")
    fill = jax.jit(jax.vmap(fill_masked))
    X = np.asarray(fill(jnp.asarray(np.stack([e.x for e in episodes])), jnp.asarray(np.stack([e.mask_x for e in episodes]))))
    return X.reshape(X.shape[0], X.shape[1], n_cars, 4)


def opinion_context(races: np.ndarray, Z: np.ndarray, episode, start, L: int):
    """`inverse_game.OpinionContext` of windows (episode [B], start [B] ticks) from the filled
    races [E, S+1, N, 4] and their unrolled opinions Z [E, S+1, N, K] (numpy arrays)."""
    from ..inverse_game import OpinionContext

    episode, start = np.asarray(episode), np.asarray(start)
    ticks = start[:, None] - L + np.arange(L)[None]  # [B, L]
    q_hist = races[episode[:, None], np.maximum(ticks, 0)]
    z_hist = Z[episode, np.maximum(start - L, 0)]
    return OpinionContext(z_hist, q_hist, ticks >= 0, ticks == 0, start == 0)


def normalisation_stats(windows: Windows, track, n_cars: int = 2, kind: str = "neural_nod") -> dict:
    """Feature mean/std over every state of the windows (filled as the losses fill them),
    and the observed controls' mean/std. -> dict of lists."""
    from ..inverse_game import fill_masked
    from ..networks import features, lookahead, std_floor

    fill = jax.jit(jax.vmap(fill_masked))
    Q = np.asarray(fill(jnp.asarray(windows.x), jnp.asarray(windows.mask_x)))
    Q = Q.reshape(-1, n_cars, 4)
    ahead = lookahead(kind)
    f = np.asarray(jax.jit(jax.vmap(lambda q: features(track, q, ahead)))(jnp.asarray(Q)))
    u = np.where(windows.mask_u, windows.u, np.nan).reshape(-1, 2)
    return dict(feature_mean=f.mean(0).tolist(), feature_std=np.maximum(f.std(0), std_floor(n_cars, ahead)).tolist(),
                u_mean=np.nanmean(u, 0).tolist(), u_std=np.nanstd(u, 0).tolist(),
                windows=int(len(windows)), states=int(Q.shape[0]))

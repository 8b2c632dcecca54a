"""The indecision study (paper, Theorem 1): a symmetric overtaking scenario in which the
unguarded NOD stays undecided and the guard `nod_guard.break_indecision` makes it commit.

Example: python -m nnod_planner.evaluation.indecision --out docs/results/indecision.png
         (also writes --game-out docs/results/indecision_game.png; --no-game skips it)

Bare NOD (`run_study`): the rival drives straight ahead of the ego and passing inside or
outside is equally good, so the NOD has no bias (b = 0) and identical parameters for the two
options; the opinions start from a tiny random perturbation z0 ~ eps * N(0, 1) of the neutral
z = 0 (the racing game's option layout: ego overtake/follow/inside/outside, rival
block/inside/outside). With attention lam < lam* the linearisation -D + lam J0 at z = 0 is
stable: the opinions decay back to z ~ 0 (indecision). `break_indecision` raises lam (and alpha
if needed) above lam*, so z = 0 becomes unstable, the perturbation grows exponentially and the
opinions commit to a non-zero equilibrium (a pitchfork; its branch is picked by the
perturbation's sign).

Racing game (`run_game_study`): the same question with the opinions driving the game's cost
weights. On a straight of a symmetric stadium (`symmetric_track`, racing line = centre line)
the rival starts 12 m ahead on the centre line, both at 15 m/s, and drives straight on
(block weight 0). Three ego planners solve the joint game every tick: fixed weights with
inside = outside, the NOD game with mutual inhibition between inside and outside and
lam < lam* (`game_nod_params`), and the same NOD guarded by `break_indecision`; the NOD egos
start at the fixed weights with inside/outside split by +-eps. Measured (6 s, horizon 21):
the fixed-weight and the unguarded egos stay within ~0.5 m of the rival's line and follow it
~6-7 m behind, their steering flipping sign most ticks (the symmetric plan flips sides); the
guarded ego's choice mode z_in - z_out grows at rate 3/s, it moves ~4.5 m to the side eps
picks and passes (`game_summary`, `game_figure`).
"""
from __future__ import annotations
# JAX and the core are imported inside the functions that use them: main() sets JAX's precision
# and cache (race_sim.jax_setup.configure) before the first JAX import.

import argparse
import functools
import json
import pathlib
import sys

import numpy as np
from race_sim.timing import DT


def run_study(lam: float = 0.5, eps: float = 1e-3, duration: float = 20.0, dt: float = 0.1, seed: int = 0,
              margin: float = 0.5) -> dict:
    """Simulate the unguarded and the guarded NOD from the same perturbed neutral opinion.

    Returns a dict with "t" [S+1], "z_unguarded" / "z_guarded" [S+1, N, K] (numpy), the
    growth rates max Re sigma(-D + lam J0) of both, lam*, and the guarded lam.
    """
    import jax
    import jax.numpy as jnp

    from .. import nod as nodm
    from .. import nod_guard
    from ..costs import K_OPTIONS, option_mask

    mask = option_mask(2)
    p = nodm.default_params(2, K_OPTIONS, d=1.0, b=0.0, alpha=1.0, lam=lam)
    g = nod_guard.break_indecision(p, mask, margin=margin)
    z0 = eps * jax.random.normal(jax.random.PRNGKey(seed), mask.shape)
    z0 = jnp.where(mask, z0, 0.0)
    steps = int(round(duration / dt))
    zu = nodm.nod_rollout(z0, p, mask, dt, steps)
    zg = nodm.nod_rollout(z0, g, mask, dt, steps)
    return {
        "t": np.arange(steps + 1) * dt,
        "z_unguarded": np.asarray(zu),
        "z_guarded": np.asarray(zg),
        "lam": float(p.lam),
        "lam_guarded": float(g.lam),
        "lam_star": float(nod_guard.critical_attention(p, mask)),
        "growth_unguarded": float(nod_guard.neutral_growth_rate(p, mask)),
        "growth_guarded": float(nod_guard.neutral_growth_rate(g, mask)),
        "unstable_unguarded": bool(nod_guard.is_neutral_unstable(p, mask)),
        "unstable_guarded": bool(nod_guard.is_neutral_unstable(g, mask)),
        "mask": mask,
    }


def summary(r: dict) -> dict:
    """JSON-ready numbers of a study: parameters, growth rates, the final |z| of both runs."""
    m = r["mask"]
    return {
        "lam": r["lam"], "lam_star": r["lam_star"], "lam_guarded": r["lam_guarded"],
        "growth_rate_unguarded": r["growth_unguarded"], "growth_rate_guarded": r["growth_guarded"],
        "neutral_unstable_unguarded": r["unstable_unguarded"], "neutral_unstable_guarded": r["unstable_guarded"],
        "max_abs_z0": float(np.abs(r["z_unguarded"][0][m]).max()),
        "max_abs_z_end_unguarded": float(np.abs(r["z_unguarded"][-1][m]).max()),
        "min_abs_z_end_guarded": float(np.abs(r["z_guarded"][-1][m]).min()),
        "commit_time_s": commit_time(r),
        "duration_s": float(r["t"][-1]),
    }


def commit_time(r: dict, level: float = 0.5):
    """First time (s) every active guarded opinion has |z| > level; None if never."""
    z = np.abs(r["z_guarded"][:, r["mask"]])
    hit = np.nonzero((z > level).all(axis=1))[0]
    return float(r["t"][hit[0]]) if hit.size else None


def figure(r: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..costs import option_labels

    labels = option_labels(("ego", "rival"))
    m = r["mask"]
    fig, ax_all = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    axes = ax_all[0]
    axes[1].sharey(axes[0])
    for ax, key, title in ((axes[0], "z_unguarded", f"unguarded: lam = {r['lam']:.2f} < lam* = {r['lam_star']:.2f}"),
                           (axes[1], "z_guarded", f"break_indecision: lam = {r['lam_guarded']:.2f}")):
        z = r[key][:, m]
        for j, lab in enumerate(labels):
            ax.plot(r["t"], z[:, j], lw=1.3, label=lab, ls="-" if lab.startswith("ego") else "--")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_title(title)
        ax.set_xlabel("time (s)")
    axes[0].set_ylabel("opinion z")
    for ax, key in zip(ax_all[1], ("z_unguarded", "z_guarded")):
        ax.semilogy(r["t"], np.abs(r[key][:, m]).max(axis=1), color="k", lw=1.2)
        ax.set_ylabel("max |z|")
        ax.set_xlabel("time (s)")
        ax.set_ylim(1e-9, 10)
    axes[1].legend(fontsize=7, loc="center right")
    fig.suptitle("Symmetric scenario (b = 0, inside = outside): indecision and its breaking")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------------------
# The game version: a symmetric overtake on a straight, three ego planners.
# ----------------------------------------------------------------------------------------

GAME_VARIANTS = ("fixed", "nod_unguarded", "nod_guarded")
GAME_LABELS = {"fixed": "fixed-weight game (in = out)", "fixed_perturbed": "fixed-weight game (in/out +-eps)",
               "nod_unguarded": "NOD game, unguarded", "nod_guarded": "NOD game + break_indecision"}
EGO_IN, EGO_OUT = 2, 3  # the ego's opinion slots (overtake, follow, inside, outside)
COMMIT_OFFSET = 1.5  # m: an ego this far to one side of the rival has picked a side


def symmetric_track(straight: float = 1000.0, radius: float = 100.0, half_width: float = 6.0,
                    step: float = 2.0, path=None):
    """A stadium: two straights of `straight` m joined by half circles of `radius` m, driven
    counter-clockwise, 2 * half_width m wide, written as a TUMFTM CSV and read by
    `race_sim.track.load_track`. By design of the study its racing line is the centre line
    (e_race = 0, replacing the computed minimum-curvature line, which swings wide through the
    bends) and v_ref the feasible speed of the centre line (40 m/s, the cap, from ~110 m after
    a bend to ~60 m before the next). s = 0 is the start of the first straight (heading +x,
    inside = left); in its middle the fitted centre line is straight to ~1e-7 m and both widths
    equal, so the inside and outside basis costs are mirror images of each other.
    The CSV goes to `path`, else to a temporary folder."""
    import tempfile

    from race_sim.track import load_track

    n = int(round(straight / step))
    m = int(round(np.pi * radius / step))
    xs = np.arange(n) * (straight / n)
    a = np.pi * np.arange(m) / m
    pts = np.concatenate([
        np.stack([xs, np.full(n, -radius)], 1),
        np.stack([straight + radius * np.sin(a), -radius * np.cos(a)], 1),
        np.stack([straight - xs, np.full(n, radius)], 1),
        np.stack([-radius * np.sin(a), radius * np.cos(a)], 1),
    ])
    text = "# x_m,y_m,w_tr_right_m,w_tr_left_m\n" + "".join(
        f"{x:.6f},{y:.6f},{half_width:.3f},{half_width:.3f}\n" for x, y in pts)
    if path is not None:
        path = pathlib.Path(path)
        path.write_text(text)
        return _centre_reference(load_track(path))
    with tempfile.TemporaryDirectory() as d:
        p = pathlib.Path(d) / "stadium.csv"
        p.write_text(text)
        return _centre_reference(load_track(p))


def _centre_reference(tr):
    """The track with the centre line as its racing line and that line's feasible speed."""
    import jax.numpy as jnp

    from race_sim.reference import speed_profile

    v = speed_profile(np.asarray(tr.kappa), np.full(tr.kappa.shape[0], float(tr.ds)))
    return tr._replace(e_race=jnp.zeros_like(tr.e_race), v_ref=jnp.asarray(v, tr.v_ref.dtype), kappa_race=tr.kappa)


STUDY_CONTOUR = 50.0  # CostParams.contour of the study's games
STUDY_LANE = 100.0  # CostParams.lane of the study's games


def game_weights(overtake: float = 2.0, lane: float = 0.5) -> np.ndarray:
    """Symmetric fixed weights theta [2, K]: ego overtake, follow 0, inside = outside = lane;
    rival: the default weights with block 0 (it keeps to its racing line, the centre line)."""
    from ..costs import default_weights

    theta = default_weights(2, block=0.0)
    theta[0] = [overtake, 0.0, lane, lane]
    return theta


def game_nod_params(lam: float = 0.125, d: float = 1.5, inhibition: float = 8.0, overtake: float = 2.0):
    """Symmetric NOD parameters of the ego's opinion game: damping d on every option, no
    self-reinforcement (alpha = 0), bias 0 except b_overtake = d * overtake (that opinion sits at
    `overtake`), and mutual inhibition beta[in, out] = beta[out, in] = -inhibition (no other
    coupling). J0 is zero except its inside/outside block [[0, -c], [-c, 0]] with eigenvalues
    +-c: the mode z_in - z_out (a choice between the two) is the one that can grow, the common
    mode z_in + z_out always decays, and lam* = d / c.

    Note the sign: the paper asks beta >= 0, but with beta >= 0 the common mode's eigenvalue
    alpha + beta is the larger one, so a symmetric pair of options would grow (or shrink)
    together instead of splitting; inhibition needs beta < 0."""
    import jax.numpy as jnp

    from .. import nod as nodm
    from ..costs import K_OPTIONS

    p = nodm.default_params(2, K_OPTIONS, d=d, b=0.0, alpha=0.0, lam=lam)
    beta = np.zeros((2, K_OPTIONS, K_OPTIONS))
    beta[0, EGO_IN, EGO_OUT] = beta[0, EGO_OUT, EGO_IN] = -inhibition
    b = np.zeros((2, K_OPTIONS))
    b[0, 0] = d * overtake
    return p._replace(b=jnp.asarray(b, p.b.dtype), beta=jnp.asarray(beta, p.beta.dtype))


def _logged_game_policy(game):
    """planner_step.game_step of the car in params (StepArgs, traced: one compile serves every
    variant's weights and NOD parameters), memory as `planner_step.game_policy`; its info adds
    plan_lateral, the ego-minus-rival lateral offset in the plan 1 s ahead."""
    import jax.numpy as jnp

    from race_sim import track as trk
    from race_sim.runner import Policy

    from ..planner_step import Memory, command, game_step

    ahead = min(10, game.horizon)

    def init(args, q0, track):
        return Memory(game.zero_controls(q0.dtype), args.z0.astype(q0.dtype), jnp.array(True))

    def act(args, mem, state, track):
        u, mem, info = game_step(game, track, args, mem, state.q, 0.0)
        _, pe = trk.frenet(track, info.plan[:, ahead, :2])
        return command(u, info), mem, (info, pe[0] - pe[1])

    return Policy(init, act)


def _race_logged_impl(game_e, game_r, steps, track, q0, args_e, args_r):
    """Ego (car 0, `game_e`) and rival (car 1, `game_r`) game planners (`planner_step.game_step`:
    warm start, guards, fallback, exactly as `planner_step.game_policy`) for `steps` ticks
    (race_sim.runner.run_race), logging the ego's opinions and applied steering and its plan
    1 s ahead. Returns q [S+1, 2, 4], z [S+1, 2, K] (opinions used at each tick; z[S] the next
    ones), steer [S], plan_lateral [S] (ego minus rival lateral offset in the ego's plan, 1 s
    ahead), fallback [S, 2], collided [2], off_track [2]."""
    import jax.numpy as jnp

    from race_sim.timing import DT
    from race_sim.runner import run_race

    pols = (_logged_game_policy(game_e), _logged_game_policy(game_r))
    res = run_race(track, q0, pols, steps, DT, game_e.vehicle, params=(args_e, args_r))
    (ie, plan_lat), (ir, _) = res.info
    z = jnp.concatenate([ie.z, res.memory[0].z[None]], 0)
    fb = jnp.stack([ie.fallback, ir.fallback], 1)
    return res.q, z, res.u[:, 0, 1], plan_lat, fb, res.final.collided, res.final.off_track


@functools.lru_cache(maxsize=1)
def _race_logged():
    import jax

    return jax.jit(_race_logged_impl, static_argnums=(0, 1, 2))


def run_game_study(duration: float = 6.0, gap: float = 12.0, speed: float = 15.0, s_ego: float = 300.0,
                   horizon: int = 21, overtake: float = 2.0, lane: float = 0.5, lam: float = 0.125,
                   d: float = 1.5, inhibition: float = 8.0, eps: float = 1e-3, margin: float = 2.0,
                   v_scale=(0.8, 0.5), variants=GAME_VARIANTS, track=None) -> dict:
    """The indecision study inside the racing game.

    Scenario (`symmetric_track`): on the first straight the rival starts `gap` m ahead of the
    ego, both on the centre line (= racing line) at `speed` m/s; speed targets v_scale * v_ref
    (ego 0.8 * 40 = 32 m/s, rival 20 m/s). The rival is a fixed-weight game planner with block
    weight 0: it drives straight along the centre line and ignores the ego. The ego is one of
      "fixed":         fixed weights theta (`game_weights`: overtake 2, inside = outside = lane);
      "nod_unguarded": opinion game with `game_nod_params` (lam < lam*), z0 = theta with
                       +eps on inside and -eps on outside;
      "nod_guarded":   the same with `nod.break_indecision(params, margin)`;
      "fixed_perturbed" (not in the default set): fixed weights split like the NOD's z0.
    Every ego solves the joint game each tick (horizon `horizon`, 0.1 s) and applies its own
    first control, as `planner_step.game_policy` does.

    Returns a dict: "t" [S+1] (s); per variant v: v + "/q" [S+1, 2, 4], v + "/z" [S+1, K] (the
    ego's opinions), v + "/lateral" [S+1] (ego minus rival lateral offset e, m, left/inside +),
    v + "/gap" [S+1] (ego minus rival arc length, m), v + "/rival_e" [S+1], v + "/steer" [S]
    (rad), v + "/plan_lateral" [S] (the plan's ego-minus-rival offset 1 s ahead), v +
    "/collided", v + "/off_track", v + "/fallbacks"; and the NOD parameters' lam, lam_guarded,
    lam_star, growth rates and neutral-instability flags (unguarded / guarded).
    """
    import jax.numpy as jnp

    from race_sim import track as trk
    from race_sim.runner import grid_start

    from .. import nod_guard
    from ..costs import CostParams, option_mask
    from ..planner_step import StepArgs
    from ..racing_game import RacingGame, constant_nod

    track = symmetric_track() if track is None else track
    mask = option_mask(2)
    steps = int(round(duration / DT))
    q0 = grid_start(track, s_ego, jnp.array([0.0, gap]), jnp.zeros(2), jnp.full(2, speed))
    dt = q0.dtype
    # The scenario is posed with KLGame's lateral weights (contour 50, lane scale 100; the
    # racing default is 10 / 20): strong symmetric lane terms hold the undecided ego centred
    # behind the rival, the indecision the study is about.
    cost = CostParams(v_scale=jnp.asarray(v_scale, dt), contour=STUDY_CONTOUR, lane=STUDY_LANE)
    theta = jnp.asarray(game_weights(overtake, lane), dt)
    fixed = RacingGame(n_cars=2, horizon=horizon, opinion="fixed")
    opinion = RacingGame(n_cars=2, horizon=horizon, opinion="nod")
    off_margin = jnp.asarray(2.0, dt)
    args_r = StepArgs(jnp.asarray(1), cost, None, theta, off_margin)
    p_u = game_nod_params(lam, d, inhibition, overtake)
    p_g = nod_guard.break_indecision(p_u, mask, margin=margin)
    z0 = theta.at[0, EGO_IN].add(eps).at[0, EGO_OUT].add(-eps)
    out = {"t": np.arange(steps + 1) * DT, "variants": tuple(variants), "eps": eps}
    for v in variants:
        if v == "fixed":
            game, args = fixed, StepArgs(jnp.asarray(0), cost, None, theta, off_margin)
        elif v == "fixed_perturbed":
            game, args = fixed, StepArgs(jnp.asarray(0), cost, None, z0, off_margin)
        elif v in ("nod_unguarded", "nod_guarded"):
            p = p_u if v == "nod_unguarded" else p_g
            game, args = opinion, StepArgs(jnp.asarray(0), cost, constant_nod(p, horizon), z0, off_margin)
        else:
            raise ValueError(f"unknown variant {v!r}; use {', '.join(GAME_VARIANTS)}")
        q, z, steer, plan_lat, fb, coll, off = _race_logged()(game, fixed, steps, track, q0, args, args_r)
        s, e = trk.frenet(track, q[..., :2])
        out[v + "/q"] = np.asarray(q)
        out[v + "/z"] = np.asarray(z[:, 0])
        out[v + "/lateral"] = np.asarray(e[:, 0] - e[:, 1])
        out[v + "/rival_e"] = np.asarray(e[:, 1])
        out[v + "/gap"] = np.asarray(trk.wrap_ds(track, s[:, 0] - s[:, 1]))
        out[v + "/steer"] = np.asarray(steer)
        out[v + "/plan_lateral"] = np.asarray(plan_lat)
        out[v + "/collided"] = bool(coll[0])
        out[v + "/off_track"] = bool(off[0])
        out[v + "/fallbacks"] = int(np.asarray(fb[:, 0]).sum())
    out.update(
        lam=float(p_u.lam), lam_guarded=float(p_g.lam), lam_star=float(nod_guard.critical_attention(p_u, mask)),
        growth_unguarded=float(nod_guard.neutral_growth_rate(p_u, mask)),
        growth_guarded=float(nod_guard.neutral_growth_rate(p_g, mask)),
        unstable_unguarded=bool(nod_guard.is_neutral_unstable(p_u, mask)),
        unstable_guarded=bool(nod_guard.is_neutral_unstable(p_g, mask)),
    )
    return out


def game_summary(r: dict) -> dict:
    """JSON-ready numbers of `run_game_study`: per variant the final and largest |lateral
    offset| from the rival, the final gap, whether/when it committed (|lateral| >= 1.5 m) and
    passed, the final inside/outside opinions, steering sign flips, safety; plus the NOD's
    attention and growth rates."""
    out = {k: r[k] for k in ("lam", "lam_star", "lam_guarded", "growth_unguarded", "growth_guarded",
                             "unstable_unguarded", "unstable_guarded", "eps")}
    out["neutral_unstable_unguarded"] = out.pop("unstable_unguarded")
    out["neutral_unstable_guarded"] = out.pop("unstable_guarded")
    t = r["t"]
    for v in r["variants"]:
        lat, gap, z, steer = r[v + "/lateral"], r[v + "/gap"], r[v + "/z"], r[v + "/steer"]
        hit = np.nonzero(np.abs(lat) >= COMMIT_OFFSET)[0]
        passed = np.nonzero(gap > 0)[0]
        out[v] = {
            "lateral_end_m": float(lat[-1]),
            "max_abs_lateral_m": float(np.abs(lat).max()),
            "gap_end_m": float(gap[-1]),
            "committed": bool(hit.size),
            "commit_time_s": float(t[hit[0]]) if hit.size else None,
            "passed": bool(gap[-1] > 0),
            "pass_time_s": float(t[passed[0]]) if passed.size else None,
            "z_inside_end": float(z[-1, EGO_IN]),
            "z_outside_end": float(z[-1, EGO_OUT]),
            "z_overtake_end": float(z[-1, 0]),
            "steer_sign_flips": int(np.sum(np.sign(steer[1:]) * np.sign(steer[:-1]) < 0)),
            "ego_speed_end": float(r[v + "/q"][-1, 0, 3]),
            "max_abs_rival_e_m": float(np.abs(r[v + "/rival_e"]).max()),
            "collided": r[v + "/collided"], "off_track": r[v + "/off_track"], "fallbacks": r[v + "/fallbacks"],
        }
    out["duration_s"] = float(t[-1])
    return out


def game_figure(r: dict, path) -> None:
    """Lateral offset of the ego from the rival, the gap, and the ego's inside/outside opinions
    over time for the three egos (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = r["t"]
    colors = {"fixed": "tab:blue", "nod_unguarded": "tab:orange", "nod_guarded": "tab:green"}
    fig, ax = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for v in r["variants"]:
        c, lab = colors.get(v, None), GAME_LABELS.get(v, v)
        ax[0, 0].plot(t, r[v + "/lateral"], color=c, lw=1.5, label=lab)
        ax[0, 1].plot(t, r[v + "/gap"], color=c, lw=1.5, label=lab)
        z = r[v + "/z"]
        ax[1, 0].plot(t, z[:, EGO_IN], color=c, lw=1.5)
        ax[1, 0].plot(t, z[:, EGO_OUT], color=c, lw=1.5, ls="--")
        split = np.abs(z[:, EGO_IN] - z[:, EGO_OUT])
        if split.max() > 0:  # the fixed-weight ego has no opinion dynamics: z_in - z_out = 0
            ax[1, 1].semilogy(t, split, color=c, lw=1.5, label=lab)
    for y in (COMMIT_OFFSET, -COMMIT_OFFSET):
        ax[0, 0].axhline(y, color="0.6", lw=0.8, ls=":")
    ax[0, 0].axhline(0.0, color="k", lw=0.6)
    ax[0, 0].set_ylabel("ego - rival lateral offset (m, inside +)")
    ax[0, 0].set_title(f"lateral offset from the rival (dotted: +-{COMMIT_OFFSET:g} m)")
    ax[0, 0].legend(fontsize=8)
    ax[0, 1].axhline(0.0, color="k", lw=0.6)
    ax[0, 1].set_ylabel("ego - rival arc length (m)")
    ax[0, 1].set_title("gap (> 0: ego ahead)")
    ax[1, 0].axhline(0.0, color="k", lw=0.6)
    ax[1, 0].set_ylabel("ego opinion z (= cost weight)")
    ax[1, 0].set_title("ego inside (solid) / outside (dashed) opinions")
    ax[1, 1].set_ylabel("|z_in - z_out|")
    ax[1, 1].set_title(f"choice mode of the NOD egos (z0 split 2 eps = {2 * abs(r['eps']):g})")
    ax[1, 1].legend(fontsize=8)
    for a in ax[1]:
        a.set_xlabel("time (s)")
    fig.suptitle(f"Symmetric overtake on a straight (rival 12 m ahead, in = out): lam = {r['lam']:.3g} < "
                 f"lam* = {r['lam_star']:.3g}; guarded lam = {r['lam_guarded']:.3g}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="nnod-indecision", description=__doc__.split("\n")[0])
    ap.add_argument("--lam", type=float, default=0.5, help="unguarded attention (below lam* = 1)")
    ap.add_argument("--eps", type=float, default=1e-3, help="size of the initial perturbation")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--margin", type=float, default=0.5, help="break_indecision's eigenvalue margin")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="docs/results/indecision.png")
    ap.add_argument("--game-out", default="docs/results/indecision_game.png",
                    help="figure of the racing-game version (fixed-weight, NOD, guarded NOD ego); "
                         "its numbers go to the --out JSON under 'game'")
    ap.add_argument("--game-duration", type=float, default=6.0, help="race length of the game version (s)")
    ap.add_argument("--no-game", action="store_true", help="only the bare-NOD study")
    args = ap.parse_args(argv)
    from race_sim.jax_setup import configure

    configure(float64=True)
    r = run_study(args.lam, args.eps, args.duration, seed=args.seed, margin=args.margin)
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure(r, out)
    s = summary(r)
    print(" ".join(f"{k}={v}" for k, v in s.items()))
    wrote = [out]
    if not args.no_game:
        rg = run_game_study(duration=args.game_duration, eps=args.eps)
        game_out = pathlib.Path(args.game_out)
        game_out.parent.mkdir(parents=True, exist_ok=True)
        game_figure(rg, game_out)
        s["game"] = game_summary(rg)
        for v in rg["variants"]:
            g = s["game"][v]
            print(f"game {v}: lateral_end={g['lateral_end_m']:+.2f} m max|lateral|={g['max_abs_lateral_m']:.2f} m "
                  f"gap_end={g['gap_end_m']:+.1f} m z_in={g['z_inside_end']:+.3g} z_out={g['z_outside_end']:+.3g} "
                  f"passed={g['passed']} collided={g['collided']}")
        wrote.append(game_out)
    out.with_suffix(".json").write_text(json.dumps(s, indent=2))
    wrote.append(out.with_suffix(".json"))
    print("wrote " + ", ".join(map(str, wrote)))
    return 0

if __name__ == "__main__":
    sys.exit(main())

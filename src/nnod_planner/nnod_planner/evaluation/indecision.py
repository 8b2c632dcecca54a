"""The indecision study (paper, Theorem 1): a symmetric overtaking scenario in which the
unguarded NOD stays undecided and the guard `nod.break_indecision` makes it commit.

Example: python -m nnod_planner.evaluation.indecision --out docs/results/indecision.png

Scenario: the rival drives straight ahead of the ego and passing inside or outside is equally
good, so the NOD has no bias (b = 0) and identical parameters for the two options; the
opinions start from a tiny random perturbation z0 ~ eps * N(0, 1) of the neutral z = 0 (the
racing game's option layout: ego overtake/follow/inside/outside, rival block/inside/outside).
With attention lam < lam* the linearisation -D + lam J0 at z = 0 is stable: the opinions decay
back to z ~ 0 (indecision). `break_indecision` raises lam (and alpha if needed) above lam*, so
z = 0 becomes unstable, the perturbation grows exponentially and the opinions commit to a
non-zero equilibrium (a pitchfork; its branch is picked by the perturbation's sign).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np


def run_study(lam: float = 0.5, eps: float = 1e-3, duration: float = 20.0, dt: float = 0.1, seed: int = 0,
              margin: float = 0.5) -> dict:
    """Simulate the unguarded and the guarded NOD from the same perturbed neutral opinion.

    Returns a dict with "t" [S+1], "z_unguarded" / "z_guarded" [S+1, N, K] (numpy), the
    growth rates max Re sigma(-D + lam J0) of both, lam*, and the guarded lam.
    """
    import jax
    import jax.numpy as jnp

    from .. import nod as nodm
    from ..costs import K_OPTIONS, option_mask

    mask = option_mask(2)
    p = nodm.default_params(2, K_OPTIONS, d=1.0, b=0.0, alpha=1.0, lam=lam)
    g = nodm.break_indecision(p, mask, margin=margin)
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
        "lam_star": float(nodm.critical_attention(p, mask)),
        "growth_unguarded": float(nodm.neutral_growth_rate(p, mask)),
        "growth_guarded": float(nodm.neutral_growth_rate(g, mask)),
        "unstable_unguarded": bool(nodm.is_neutral_unstable(p, mask)),
        "unstable_guarded": bool(nodm.is_neutral_unstable(g, mask)),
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
EGO_IN, EGO_OUT = 2, 3  # ego opinion slots (overtake, follow, inside, outside)


def symmetric_track(straight: float = 1000.0, radius: float = 100.0, half_width: float = 6.0,
                    step: float = 2.0, path=None):
    """A stadium (two straights of `straight` m joined by half circles of `radius` m), driven
    counter-clockwise, 2 * half_width m wide, as a TUMFTM CSV without a racing-line file, loaded
    with `race_sim.track.load_track`: the racing line is then the centre line (e_race = 0) and
    v_ref is the speed profile of the centre line (40 m/s, the cap, on most of a straight).
    On the first straight (s in [0, straight], heading +x, inside = left) the inside and outside
    basis costs are mirror images. The CSV goes to `path`, else to a temporary folder."""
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
    rows = "".join(f"{x:.6f},{y:.6f},{half_width:.3f},{half_width:.3f}\n" for x, y in pts)
    text = "# x_m,y_m,w_tr_right_m,w_tr_left_m\n" + rows
    if path is not None:
        path = pathlib.Path(path)
        path.write_text(text)
        return load_track(path)
    with tempfile.TemporaryDirectory() as d:
        p = pathlib.Path(d) / "stadium.csv"
        p.write_text(text)
        return load_track(p)


def game_weights(overtake: float = 2.0, lane: float = 0.5) -> np.ndarray:
    """Symmetric fixed weights theta [2, K]: ego overtake, follow 0, inside = outside = lane;
    rival: the default weights with block 0 (it drives its racing line, the centre line)."""
    from ..costs import default_weights

    theta = default_weights(2, block=0.0)
    theta[0] = [overtake, 0.0, lane, lane]
    return theta


def game_nod_params(lam: float = 0.25, d: float = 1.5, inhibition: float = 4.0, overtake: float = 2.0):
    """Symmetric NOD parameters of the ego's game: damping d everywhere, no self-reinforcement,
    b = 0 except the overtake bias d * overtake (its opinion stays at `overtake`), and mutual
    inhibition beta[in, out] = beta[out, in] = -inhibition between inside and outside (no other
    coupling). J0 is then zero but for the inside/outside block [[0, -c], [-c, 0]], eigenvalues
    +-c: the unstable mode is z_in - z_out (a choice), the common mode z_in + z_out decays, and
    lam* = d / c."""
    from .. import nod as nodm
    from ..costs import K_OPTIONS

    p = nodm.default_params(2, K_OPTIONS, d=d, b=0.0, alpha=0.0, lam=lam)
    beta = np.zeros((2, K_OPTIONS, K_OPTIONS))
    beta[0, EGO_IN, EGO_OUT] = beta[0, EGO_OUT, EGO_IN] = -inhibition
    b = np.zeros((2, K_OPTIONS))
    b[0, 0] = d * overtake
    return p._replace(b=jnp_asarray(b, p.b.dtype), beta=jnp_asarray(beta, p.beta.dtype))


def jnp_asarray(a, dtype):
    import jax.numpy as jnp

    return jnp.asarray(a, dtype)


def _race_logged_impl(game_e, game_r, track, q0, args_e, args_r, steps):
    """Ego (game_e, car 0) and rival (game_r, car 1) game planners for `steps` ticks, logging
    the ego's opinions. Returns (q [S+1, 2, 4], z [S+1, 2, K], fallback [S, 2], collided,
    off_track)."""
    import jax
    import jax.numpy as jnp

    from race_sim.race import init_race, race_step

    from ..policies import DT, Memory, game_step

    def mem0(game, args):
        return Memory(game.zero_controls(q0.dtype), args.z0.astype(q0.dtype), jnp.array(True))

    def tick(carry, _):
        state, me, mr = carry
        ue, me, ie = game_step(game_e, track, args_e, me, state.q, 0.0)
        ur, mr, ir = game_step(game_r, track, args_r, mr, state.q, 0.0)
        new, _ = race_step(track, state, jnp.stack([ue, ur]), DT, game_e.vehicle)
        return (new, me, mr), (new.q, me.z, jnp.stack([ie.fallback, ir.fallback]))

    first = init_race(track, q0)
    (last, _, _), (q, z, fb) = jax.lax.scan(tick, (first, mem0(game_e, args_e), mem0(game_r, args_r)), None,
                                             length=steps)
    q = jnp.concatenate([q0[None], q], 0)
    z = jnp.concatenate([args_e.z0[None].astype(z.dtype), z], 0)
    return q, z, fb, last.collided, last.off_track


_race_logged = None


def race_logged(game_e, game_r, track, q0, args_e, args_r, steps):
    global _race_logged
    if _race_logged is None:
        import jax

        _race_logged = jax.jit(_race_logged_impl, static_argnums=(0, 1, 6))
    return _race_logged(game_e, game_r, track, q0, args_e, args_r, steps)


def run_game_study(duration: float = 6.0, gap: float = 12.0, speed: float = 15.0, s_ego: float = 250.0,
                   horizon: int = 21, lane: float = 0.5, overtake: float = 2.0, lam: float = 0.25,
                   d: float = 1.5, inhibition: float = 4.0, eps: float = 1e-3, margin: float = 2.0,
                   v_scale=(0.8, 0.5), variants=GAME_VARIANTS, track=None) -> dict:
    """The indecision study inside the racing game (see the module docstring).

    Returns a dict: "t" [S+1]; per variant v in `variants`: v + "/q" [S+1, 2, 4], v + "/z"
    [S+1, K] (the ego's opinions), v + "/lateral" [S+1] (ego minus rival lateral offset, m),
    v + "/gap" [S+1] (ego minus rival arc length, m), v + "/collided", v + "/off_track",
    v + "/fallbacks"; the NOD parameters' lam, lam*, growth rates and instability flags."""
    import jax.numpy as jnp

    from race_sim import track as trk
    from race_sim.runner import grid_start

    from .. import nod as nodm
    from ..costs import CostParams, option_mask
    from ..policies import StepArgs
    from ..racing_game import RacingGame, constant_nod

    track = symmetric_track() if track is None else track
    mask = option_mask(2)
    steps = int(round(duration / 0.1))
    q0 = grid_start(track, s_ego, jnp.array([0.0, gap]), jnp.zeros(2), jnp.full(2, speed))
    cost = CostParams(v_scale=jnp.asarray(v_scale, q0.dtype))
    theta = jnp.asarray(game_weights(overtake, lane), q0.dtype)
    fixed = RacingGame(n_cars=2, horizon=horizon, opinion="fixed")
    nodg = RacingGame(n_cars=2, horizon=horizon, opinion="nod")
    marg = jnp.asarray(2.0, q0.dtype)
    args_r = StepArgs(jnp.asarray(1), cost, None, theta, marg)
    p_u = game_nod_params(lam, d, inhibition, overtake)
    p_g = nodm.break_indecision(p_u, mask, margin=margin)
    z0 = theta.at[0, EGO_IN].add(eps).at[0, EGO_OUT].add(-eps)
    out = {"t": np.arange(steps + 1) * 0.1, "mask": mask, "variants": tuple(variants)}
    for v in variants:
        if v == "fixed":
            game, args = fixed, StepArgs(jnp.asarray(0), cost, None, theta, marg)
        else:
            p = p_u if v == "nod_unguarded" else p_g
            game, args = nodg, StepArgs(jnp.asarray(0), cost, constant_nod(p, horizon), z0, marg)
        q, z, fb, coll, off = race_logged(game, fixed, track, q0, args, args_r, steps)
        s, e = trk.frenet(track, q[..., :2])
        out[v + "/q"] = np.asarray(q)
        out[v + "/z"] = np.asarray(z[:, 0])
        out[v + "/lateral"] = np.asarray(e[:, 0] - e[:, 1])
        out[v + "/gap"] = np.asarray(trk.wrap_ds(track, s[:, 0] - s[:, 1]))
        out[v + "/collided"] = bool(coll[0])
        out[v + "/off_track"] = bool(off[0])
        out[v + "/fallbacks"] = int(np.asarray(fb[:, 0]).sum())
    out.update(
        lam=float(p_u.lam), lam_guarded=float(p_g.lam), lam_star=float(nodm.critical_attention(p_u, mask)),
        growth_unguarded=float(nodm.neutral_growth_rate(p_u, mask)),
        growth_guarded=float(nodm.neutral_growth_rate(p_g, mask)),
        unstable_unguarded=bool(nodm.is_neutral_unstable(p_u, mask)),
        unstable_guarded=bool(nodm.is_neutral_unstable(p_g, mask)),
    )
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="nnod-indecision", description=__doc__.split("\n")[0])
    ap.add_argument("--lam", type=float, default=0.5, help="unguarded attention (below lam* = 1)")
    ap.add_argument("--eps", type=float, default=1e-3, help="size of the initial perturbation")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--margin", type=float, default=0.5, help="break_indecision's eigenvalue margin")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="docs/results/indecision.png")
    args = ap.parse_args(argv)
    from race_sim.jax_setup import configure

    configure(float64=True)
    r = run_study(args.lam, args.eps, args.duration, seed=args.seed, margin=args.margin)
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure(r, out)
    s = summary(r)
    out.with_suffix(".json").write_text(json.dumps(s, indent=2))
    print(" ".join(f"{k}={v}" for k, v in s.items()))
    print(f"wrote {out} and {out.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

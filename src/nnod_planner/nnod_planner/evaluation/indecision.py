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

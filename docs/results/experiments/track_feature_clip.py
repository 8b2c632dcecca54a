"""Do the learned egos fail on Thunderhill because its track features are outside training? (2026-12-22)

The shipped models were trained on the default track only, whose half-widths are 6 m everywhere:
the width features (networks.features: w_left, w_right at the ego) never varied in training, so
their first-layer weights kept their random initialisation (their standardised input was always
0). On Thunderhill the half-widths are 3.4-9.0 m, |z| > 3 on 97 % of the lap, and the curvature
reaches 0.081 1/m against the default track's 0.059. This clips the three track features at the
ego (kappa, w_left, w_right) to the range they take on the default track before the networks see
them (variant "clip"; "none" is the shipped behaviour) and races the settled starts
(`nnod-eval --start settled`, dev seed 11, not the table's seed 0) with Neural NOD and MLP-IG.
On the default track the clip is the identity.

  .venv/bin/python docs/results/experiments/track_feature_clip.py {clip,none} TRACK [TRIALS]
"""
import pathlib
import sys

from race_sim.jax_setup import configure

configure()
import jax.numpy as jnp  # noqa: E402

from nnod_planner.evaluation import eval as ev  # noqa: E402
from nnod_planner.learning import networks  # noqa: E402
from race_sim import track as trk  # noqa: E402

HERE = pathlib.Path(__file__).parent


def track_feature_range(name="default", ds=0.5):
    """[3] lo, hi of (kappa, w_left, w_right) over the whole track."""
    t = trk.load_track(name)
    tp = trk.lookup(t, jnp.arange(0.0, t.length, ds))
    f = jnp.stack([tp.kappa, tp.w_left, tp.w_right], -1)
    return f.min(0), f.max(0)


def main():
    variant, track = sys.argv[1], sys.argv[2]
    trials = sys.argv[3] if len(sys.argv) > 3 else "20"
    if variant == "clip":
        lo, hi = track_feature_range()
        apply = networks.Norm.apply

        def clipped(self, f):
            return apply(self, f.at[..., :3].set(jnp.clip(f[..., :3], lo.astype(f.dtype), hi.astype(f.dtype))))

        networks.Norm.apply = clipped
    elif variant != "none":
        raise SystemExit("variant: clip or none")
    out = HERE / f"track_feature_clip_{variant}_{track}.json"
    return ev.main(["--setting", "id", "--start", "settled", "--track", track, "--methods", "neural_nod,mlp_ig",
                    "--trials", trials, "--batch", "10", "--duration", "30", "--seed", "11", "--no-progress",
                    "--json", str(out)])


if __name__ == "__main__":
    sys.exit(main())

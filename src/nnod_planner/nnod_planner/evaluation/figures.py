"""The paper's qualitative figures (Fig. 2 and Fig. 4) from headless races, as PNGs.

Example:
  python -m nnod_planner.evaluation.figures --out-dir docs/results --track default --seed 0

fig2_snapshots.png  (paper Fig. 2) One race of `--duration` s (default 8) on `--track`: the
    ego is the shipped Neural NOD checkpoint (learning.learned_policy.learned_step, Theorem-1
    guard), the rival the fixed-weight game with weights the ego cannot see (trial 0 of
    trials.draw_trials(seed, 1, track, "id"): randomised start, ego behind, rival block weight
    ~ U[0, 30]). Three snapshots at 1/8, 4/8 and 7/8 of the race show the local track (edges,
    racing line dashed black), both cars' 5 x 2 m footprints and every car's trajectory as
    planned by the ego (transparent); below, the cost weights the ego's game plays over time,
    costs.opinion_weights(z) of its opinions z [N, K] (Neural NOD's bounded map), one line per
    active slot (costs.option_labels / option_mask).
fig4_replay.png  (paper Fig. 4) Ground truth against simulation: the recorded joint states
    (/race/state) of one expert bag (`--bag`, default the first bags/expert/*.mcap written by
    nnod-collect), and a race from the recorded initial state in which the ego is the Neural
    NOD and the rival replays its recorded trajectory by pure pursuit (planner_step.replay_step).
    Panels: x-y paths of both cars (recorded solid, simulated dashed) over the track, ego
    speed (m/s) over time (recorded vs simulated), the simulated ego's cost weights over time.
    The bag's own track (nnod_collect metadata) is used when it names one.

Units: m, rad, s, m/s; states q = (x, y, psi, v), joint states [N, 4] with car 0 = ego and
car 1 = rival; the control period is 0.1 s. Exit status: 0 when both figures were written,
2 when either could not be (missing bag, checkpoint or track; the other is still made).
"""
from __future__ import annotations
# JAX and the core are imported inside the functions that use them: main() sets JAX's precision
# and cache (race_sim.jax_setup.configure) before the first JAX import.

import argparse
import json
import pathlib
import sys
import time
from typing import NamedTuple

import numpy as np
from race_sim.timing import DT

from ..defaults import CONTACT_GUARD, EGO_V_SCALE, HORIZON, PLAN_DT, RIVAL_V_SCALE, SCENARIO_STALL_STOP, STALL_STOP

CARS = ("ego", "rival")
EXPERT_DIR = pathlib.Path("bags/expert")
SNAPSHOT_FRACTIONS = (1 / 8, 4 / 8, 7 / 8)  # of the race duration: 1, 4, 7 s of an 8 s race
COLORS = {"ego": "tab:red", "rival": "tab:gray"}
LOOKAHEAD = 0.6  # s, the replayed rival's pure-pursuit look-ahead (config/planner.yaml)
MAKE_BAGS_HINT = "make one with `make models` or `nnod-collect --races 16 --out bags/expert`"


class FigureError(RuntimeError):
    """A figure cannot be made here (missing bag, checkpoint or track); the message says why."""


class Rollout(NamedTuple):
    """A simulated race of S ticks (numpy)."""

    t: np.ndarray  # [S+1] s
    q: np.ndarray  # [S+1, N, 4] joint states
    plan: np.ndarray  # [S, N, T+1, 4] the ego's plan of every car at each tick
    z: np.ndarray  # [S, N, K] the ego's opinions used at each tick
    fallbacks: int  # ticks on which the ego applied the minimal-risk control
    collided: bool  # the ego ever overlapped the rival
    off_track: bool  # the ego was ever completely off the track


# ----------------------------------------------------------------------------------------
# Policies and the race loop.
# ----------------------------------------------------------------------------------------


def neural_nod_ego(game, cost):
    """The shipped Neural NOD as car 0 (a race_sim.runner.Policy, info its StepInfo). Raises
    FigureError without a usable checkpoint."""
    from ..learning.learned_policy import learned_policy
    from ..learning.checkpoint import CheckpointError

    try:
        return learned_policy("neural_nod", None, game, 0, cost)
    except CheckpointError as e:
        raise FigureError(f"neural_nod checkpoint: {e} (see docs/LEARNING.md)") from None


def game_rival(game, cost):
    """The fixed-weight game rival (car 1); its params are its weights theta [N, K]."""
    from ..planner_step import game_policy

    return game_policy(game, 1, None, cost)


def replay_rival(game, t0: float, lookahead: float = LOOKAHEAD):
    """Car 1 following a recording; params (rec_t [M] s, rec_q [M, 4]), tick k at t0 + k dt."""
    from ..planner_step import replay_policy

    return replay_policy(game, 1, lookahead, t0, DT)


def simulate(track, q0, ego, rival, rival_params, steps: int, t0: float = 0.0, dt: float = DT) -> Rollout:
    """Race the ego and rival policies from q0 [N, 4] for `steps` ticks
    (race_sim.runner.run_race), keeping the ego's StepInfo every tick."""
    import jax.numpy as jnp

    from race_sim.runner import run_race

    res = run_race(track, jnp.asarray(q0), (ego, rival), steps, dt, params=(None, rival_params))
    info = res.info[0]
    return Rollout(t0 + dt * np.arange(steps + 1), np.asarray(res.q), np.asarray(info.plan), np.asarray(info.z),
                   int(np.asarray(info.fallback).sum()), bool(res.final.collided[0]), bool(res.final.off_track[0]))


# ----------------------------------------------------------------------------------------
# Bags.
# ----------------------------------------------------------------------------------------


def default_bag(folder: pathlib.Path | None = None) -> pathlib.Path:
    """The first *.mcap (by name) under folder (default EXPERT_DIR, relative to the working
    directory); FigureError naming the folder if there is none."""
    folder = pathlib.Path(EXPERT_DIR if folder is None else folder)
    bags = sorted(folder.glob("*.mcap")) if folder.is_dir() else []
    if not bags:
        raise FigureError(f"no expert bag (*.mcap) under {folder.resolve()}; {MAKE_BAGS_HINT}, or pass --bag PATH")
    return bags[0]


def bag_track(bag: pathlib.Path) -> str | None:
    """The track an nnod-collect bag was recorded on (its nnod_collect metadata), else None."""
    from nnod_msgs_py.bag import BagReader

    meta = BagReader(bag).metadata().get("nnod_collect", {})
    try:
        return json.loads(meta["config"])["track"]
    except (KeyError, TypeError, ValueError):
        return None


def interp_state(t: float, rec_t: np.ndarray, rec_q: np.ndarray) -> np.ndarray:
    """State [4] at time t by linear interpolation of rec_q [M, 4] (heading unwrapped)."""
    q = np.array(rec_q, float)
    q[:, 2] = np.unwrap(q[:, 2])
    return np.array([np.interp(t, rec_t, q[:, k]) for k in range(4)])


def read_recording(bag: pathlib.Path) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
    """(common start time t0 s, [t_c [M_c]] and [q_c [M_c, 4]] per car in CARS) of a bag's
    /race/state. Raises FigureError for an unreadable bag or a missing car."""
    from nnod_msgs_py.bag import BagError

    from ..planner_core import PlannerConfigError, load_recording

    ts, qs = [], []
    for car in CARS:
        try:
            t, q = load_recording(str(bag), car)
        except (BagError, PlannerConfigError) as e:
            raise FigureError(f"cannot read the recording: {e}") from None
        ts.append(t)
        qs.append(q)
    t0 = max(t[0] for t in ts)
    if t0 >= min(t[-1] for t in ts):
        raise FigureError(f"{bag}: the cars' recordings do not overlap in time")
    return t0, ts, qs


# ----------------------------------------------------------------------------------------
# Plotting.
# ----------------------------------------------------------------------------------------


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw_track(ax, track) -> None:
    """Track edges (solid) and the racing line (dashed black), map frame (m)."""
    from race_sim import track as trk

    left, right, race = edges_closed(*trk.edges(track))
    ax.plot(left[:, 0], left[:, 1], color="0.35", lw=1.0)
    ax.plot(right[:, 0], right[:, 1], color="0.35", lw=1.0)
    ax.plot(race[:, 0], race[:, 1], "k--", lw=0.8, label="racing line")


def edges_closed(*lines):
    """Each closed polyline [M, 2] with its first point repeated at the end."""
    return tuple(np.vstack([ln, ln[:1]]) for ln in lines)


def draw_car(ax, q, color, alpha=1.0, label=None) -> None:
    """The 5 x 2 m footprint of a car at state q [4]."""
    from matplotlib.patches import Polygon

    from race_sim.vehicle import footprint

    corners = np.asarray(footprint(np.asarray(q)))
    ax.add_patch(Polygon(corners, closed=True, facecolor=color, edgecolor="k", lw=0.6, alpha=alpha, label=label))


def frame(ax, pts: np.ndarray, pad: float) -> None:
    """Equal-aspect limits around the finite points pts [..., 2], padded by pad m."""
    p = pts.reshape(-1, 2)
    p = p[np.all(np.isfinite(p), axis=1)]
    lo, hi = p.min(0) - pad, p.max(0) + pad
    c, h = 0.5 * (lo + hi), 0.5 * (hi - lo).max()
    ax.set_xlim(c[0] - h, c[0] + h)
    ax.set_ylim(c[1] - h, c[1] + h)
    ax.set_aspect("equal")


def plot_opinions(ax, t: np.ndarray, z: np.ndarray, marks=()) -> None:
    """One line per active option slot: the cost weight costs.opinion_weights(z) of opinions
    z [S, N, K] over t [S] (s); dotted lines at marks."""
    import jax.numpy as jnp

    from ..costs import opinion_weights, option_labels, option_mask

    mask = option_mask(z.shape[1])
    labels = option_labels(CARS[: z.shape[1]])
    theta = np.asarray(opinion_weights(jnp.asarray(z)))  # what the game sees (Neural NOD's bounded map)
    for lab, col in zip(labels, theta[:, mask].T):
        ax.plot(t, col, lw=1.3, ls="-" if lab.startswith("ego/") else "--", label=lab)
    for tm in marks:
        ax.axvline(tm, color="k", lw=0.6, ls=":")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("cost weight (of opinion z)")
    ax.legend(ncol=4, fontsize=7, loc="best")
    ax.grid(alpha=0.3)


def fig2_png(path: pathlib.Path, track, ro: Rollout, snap_ticks, title: str) -> None:
    """Snapshots at ticks snap_ticks (states ro.q[k], the ego's plan ro.plan[k]) above the
    ego's opinions over time."""
    plt = _pyplot()
    fig = plt.figure(figsize=(12, 7.5))
    gs = fig.add_gridspec(2, len(snap_ticks), height_ratios=(1.3, 1.0))
    for j, k in enumerate(snap_ticks):
        ax = fig.add_subplot(gs[0, j])
        draw_track(ax, track)
        plan = ro.plan[min(k, len(ro.plan) - 1)]  # [N, T+1, 4]
        for i, car in enumerate(CARS):
            c = COLORS[car]
            ax.plot(plan[i, :, 0], plan[i, :, 1], "-", color=c, lw=1.2, alpha=0.5)
            for qp in plan[i, 4::4]:
                if np.all(np.isfinite(qp)):
                    draw_car(ax, qp, c, alpha=0.15)
            draw_car(ax, ro.q[k, i], c, label=f"{car} (v = {ro.q[k, i, 3]:.1f} m/s)")
        frame(ax, np.concatenate([ro.q[k, :, None, :2], plan[..., :2]], 1), pad=8.0)
        ax.set_title(f"t = {ro.t[k]:.1f} s")
        ax.set_xlabel("x (m)")
        if j == 0:
            ax.set_ylabel("y (m)")
        ax.legend(fontsize=7, loc="best")
    ax = fig.add_subplot(gs[1, :])
    plot_opinions(ax, ro.t[:-1], ro.z, marks=[ro.t[k] for k in snap_ticks])
    ax.set_title("ego's cost weights from its opinions (Neural NOD): its own options and its model of the rival's")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def fig4_png(path: pathlib.Path, track, rec_t, rec_q, ro: Rollout, title: str) -> None:
    """rec_t, rec_q: per car (CARS order) the recorded times [M_c] (s) and states [M_c, 4]
    over the simulated window."""
    plt = _pyplot()
    fig = plt.figure(figsize=(12, 8))
    gs = fig.add_gridspec(2, 2, width_ratios=(1.1, 1.0))
    ax = fig.add_subplot(gs[:, 0])
    draw_track(ax, track)
    for i, car in enumerate(CARS):
        c = COLORS[car]
        ax.plot(rec_q[i][:, 0], rec_q[i][:, 1], "-", color=c, lw=2.0, label=f"{car} recorded")
        ax.plot(ro.q[:, i, 0], ro.q[:, i, 1], "--", color=c, lw=1.5, label=f"{car} simulated")
        draw_car(ax, ro.q[0, i], c, alpha=0.6)
        draw_car(ax, ro.q[-1, i], c, alpha=0.3)
    frame(ax, np.concatenate([ro.q[..., :2].reshape(-1, 2)] + [q[:, :2] for q in rec_q]), pad=10.0)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("paths (start: opaque footprints, end: faint)")
    ax.legend(fontsize=7, loc="best")
    ax = fig.add_subplot(gs[0, 1])
    ax.plot(rec_t[0], rec_q[0][:, 3], "-", color=COLORS["ego"], lw=2.0, label="ego recorded")
    ax.plot(ro.t, ro.q[:, 0, 3], "--", color="k", lw=1.5, label="ego simulated (Neural NOD)")
    ax.plot(rec_t[1], rec_q[1][:, 3], "-", color=COLORS["rival"], lw=1.5, alpha=0.8, label="rival recorded")
    ax.plot(ro.t, ro.q[:, 1, 3], "--", color=COLORS["rival"], lw=1.0, label="rival simulated (replay)")
    ax.set_xlim(ro.t[0], ro.t[-1])
    ax.set_xlabel("time (s)")
    ax.set_ylabel("speed (m/s)")
    ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3)
    plot_opinions(fig.add_subplot(gs[1, 1]), ro.t[:-1], ro.z)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ----------------------------------------------------------------------------------------
# The two figures.
# ----------------------------------------------------------------------------------------


def _setup(track_name: str):
    import jax.numpy as jnp

    from race_sim.track import TrackError, load_track

    from ..costs import CostParams
    from ..racing_game import RacingGame

    try:
        track = load_track(track_name)
    except TrackError as e:
        raise FigureError(str(e)) from None
    cost = CostParams(v_scale=jnp.array([EGO_V_SCALE, RIVAL_V_SCALE]))
    return track, cost, RacingGame(n_cars=2, horizon=HORIZON, dt=PLAN_DT, stall_stop=SCENARIO_STALL_STOP)  # the rival's


def make_fig2(out: pathlib.Path, track_name: str, seed: int, duration: float) -> str:
    """Race and draw fig2_snapshots.png; returns a one-line summary."""
    import jax.numpy as jnp

    from .trials import draw_trials

    track, cost, game = _setup(track_name)
    ego = neural_nod_ego(game._replace(contact_guard=CONTACT_GUARD, stall_stop=STALL_STOP), cost)
    q0s, thetas, blocks = draw_trials(seed, 1, track, "id")
    q0 = q0s[0].astype(jnp.result_type(float))
    steps = max(int(round(duration / DT)), 1)
    ro = simulate(track, q0, ego, game_rival(game, cost), thetas[0].astype(q0.dtype), steps, dt=DT)
    snaps = sorted({min(max(int(round(f * duration / DT)), 0), steps - 1) for f in SNAPSHOT_FRACTIONS})
    lead = lambda k: _lead(track, ro.q[k])
    title = (f"Neural NOD ego vs fixed-weight game rival (block weight {float(blocks[0]):.1f}), track "
             f"{track_name}, seed {seed}: ego lead {lead(0):+.1f} m -> {lead(-1):+.1f} m, "
             f"{'collision' if ro.collided else 'no collision'}, {ro.fallbacks} fallback ticks")
    path = out / "fig2_snapshots.png"
    fig2_png(path, track, ro, snaps, title)
    return f"wrote {path} ({title})"


def _lead(track, q) -> float:
    """Ego minus rival arc length (m), wrapped to half a lap. q [N, 4]."""
    import jax.numpy as jnp

    from race_sim import track as trk

    s, _ = trk.frenet(track, jnp.asarray(q[:, :2]))
    return float(trk.wrap_ds(track, s[0] - s[1]))


def make_fig4(out: pathlib.Path, track_name: str, bag: pathlib.Path | None, duration: float | None) -> str:
    """Replay a bag and draw fig4_replay.png; returns a one-line summary."""
    bag = default_bag() if bag is None else pathlib.Path(bag)
    if not bag.is_file():
        raise FigureError(f"no such bag file: {bag}")
    recorded = bag_track(bag)
    note = ""
    if recorded is not None and recorded != track_name:
        note = f" (the bag's track; --track {track_name} ignored)"
        track_name = recorded
    t0, rec_t, rec_q = read_recording(bag)
    track, cost, game = _setup(track_name)
    ego = neural_nod_ego(game._replace(contact_guard=CONTACT_GUARD, stall_stop=STALL_STOP), cost)
    span = min(t[-1] for t in rec_t) - t0
    steps = max(int(np.floor((span if duration is None else min(duration, span)) / DT + 1e-9)), 1)
    q0 = np.stack([interp_state(t0, t, q) for t, q in zip(rec_t, rec_q)])
    rec = (np.asarray(rec_t[1]), np.asarray(rec_q[1]))
    ro = simulate(track, q0, ego, replay_rival(game, float(t0)), rec, steps, t0=t0, dt=DT)
    title = (f"recorded ({bag.name}) vs simulated (ego Neural NOD, rival replayed), track {track_name}{note}: "
             f"{steps * DT:.1f} s, ego lead at the end {_lead(track, ro.q[-1]):+.1f} m simulated, "
             f"{_lead(track, np.stack([interp_state(ro.t[-1], t, q) for t, q in zip(rec_t, rec_q)])):+.1f} m "
             f"recorded")
    path = out / "fig4_replay.png"
    window = [(t >= ro.t[0] - 1e-6) & (t <= ro.t[-1] + 1e-6) for t in rec_t]
    fig4_png(path, track, [t[w] for t, w in zip(rec_t, window)], [q[w] for q, w in zip(rec_q, window)], ro, title)
    return f"wrote {path} ({title})"


# ----------------------------------------------------------------------------------------
# CLI.
# ----------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m nnod_planner.evaluation.figures",
                                 description=__doc__.split("\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n", 2)[2])
    ap.add_argument("--out-dir", default="docs/results", help="where the PNGs go (created)")
    ap.add_argument("--track", default="default", help="default | thunderhill | a TUMFTM name | CSV path")
    ap.add_argument("--seed", type=int, default=0, help="Fig. 2's trial (trials.draw_trials)")
    ap.add_argument("--duration", type=float, default=8.0,
                    help="Fig. 2's race length (s); the snapshots sit at 1/8, 4/8, 7/8 of it")
    ap.add_argument("--bag", type=pathlib.Path,
                    help=f"Fig. 4's recording (default: the first {EXPERT_DIR}/*.mcap, from nnod-collect)")
    ap.add_argument("--replay-duration", type=float,
                    help="Fig. 4's simulated length (s); default the whole recording")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    prog = "figures"
    if args.duration <= 0:
        print(f"{prog}: --duration must be > 0", file=sys.stderr)
        return 2
    from race_sim.jax_setup import configure

    configure(float64=True)
    out = pathlib.Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    status = 0
    jobs = (("fig 2", lambda: make_fig2(out, args.track, args.seed, args.duration)),
            ("fig 4", lambda: make_fig4(out, args.track, args.bag, args.replay_duration)))
    for name, job in jobs:
        t0 = time.perf_counter()
        try:
            print(f"{prog}: {job()} [{time.perf_counter() - t0:.0f} s]")
        except FigureError as e:
            print(f"{prog}: {name} not made: {e}", file=sys.stderr)
            status = 2
    return status


if __name__ == "__main__":
    sys.exit(main())

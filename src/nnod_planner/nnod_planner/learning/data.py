"""nnod-collect: randomised expert races recorded as MCAP bags, and the dataset reader.

Example:
  nnod-collect --races 16 --out bags/expert --seed 0 --duration 15 --workers 2
  nnod-collect --races 16 --out bags/noisy --seed 0 --duration 15 --noisy

One race = one bag `race_NNNNN.mcap` in the ros2 profile, with the runtime's topics and types:
  /clock               rosgraph_msgs/msg/Clock        every tick (10 Hz), stamp k * 0.1 s
  /race/state          sensor_msgs/msg/JointState     all observed cars (wrappers.RaceState)
  /ego/control         sensor_msgs/msg/JointState     the applied control (wrappers.Control)
  /rival/control       sensor_msgs/msg/JointState
  /ego/cost_weights    sensor_msgs/msg/JointState     the weights theta of the ego's chosen game
                                                      (labels car/option, costs.option_labels)
and `manifest.json` beside the bags: format, seed, the full config, and per race its
metadata (start, rival weights, option switches, outcome, message counts, noise draws).

Races (car 0 = "ego", car 1 = "rival"): the scenario is drawn as the evaluation draws it
(`scenario.draw_scenario`: start, the rival's block weight ~ U[0, 30] and lane preference).
  rival  the evaluation's rival: a fixed-weight game player with its drawn weights
         (`planner_step.game_policy`), assuming the ego's default weights.
  ego    the expert (`expert.expert_policy`): it knows the rival's weights, solves the game
         once per option set every tick and commits, with hysteresis, to the plan that leads
         the rival most at the plan's end without coming close to it or to an edge.
Both plan with `RacingGame` (planner horizon 21, 15 ILQ iterations), warm-started from their
previous plans; a non-finite plan gives the minimal-risk control.

Noisy-partial variant (--noisy), a stand-in for human demonstrations seen by sensors:
  reaction delay   the ego applies the control it chose `delay` ticks earlier, delay ~ U{0..2}
                   per race (drawn per race, recorded in the manifest)
  control noise    Gaussian on the ego's applied control, sigma (0.5 m/s^2, 0.005 rad), then
                   clipped to the actuator limits; the recorded control is the applied one
  observation noise  Gaussian on the recorded states, sigma (0.15 m, 0.15 m, 0.01 rad,
                   0.2 m/s) for (x, y, psi, v); s, e and progress are recomputed from the
                   noisy position
  dropped steps    each tick's /race/state, controls and cost weights are missing with
                   probability 0.1 (/clock stays)
  unobserved entries  the rival is missing from /race/state with probability 0.1 (occlusion:
                   the message lists the ego only), and each car's control is missing with
                   probability 0.3
The reader turns every missing value into a False entry of the masks; nothing is imputed in
the data (the losses interpolate for their own inputs only, see inverse_game).

Determinism: race i draws everything from fold_in(PRNGKey(seed), i) (and numpy's
default_rng([seed, i]) for the observation model), so a dataset is the same for any
--workers. Resumable: a race whose bag and manifest entry exist is skipped; bags are written
under a temporary name and renamed when complete. Workers are spawned processes (each
compiles once; the persistent JAX cache makes later starts fast).
"""
from __future__ import annotations

import argparse
import functools
import hashlib
import json
import os
import sys
from pathlib import Path
from typing import NamedTuple, Sequence

import jax
import numpy as np
from race_sim.timing import CONTROL_HZ, DT

from ..defaults import EGO_V_SCALE, HORIZON, RIVAL_V_SCALE
from ..defaults import BLOCK_RANGE
from .expert import ExpertConfig

CARS = ("ego", "rival")
DT_NS = 10**9 // CONTROL_HZ
FORMAT = "nnod-dataset"
VERSION = 1

class NoisyConfig(NamedTuple):
    delay_max: int = 2  # ticks
    u_sigma: tuple = (0.5, 0.005)  # a (m/s^2), delta (rad)
    obs_sigma: tuple = (0.15, 0.15, 0.01, 0.2)  # x, y (m), psi (rad), v (m/s)
    drop_prob: float = 0.1
    occlude_prob: float = 0.1
    control_drop_prob: float = 0.3


class CollectConfig(NamedTuple):
    """Everything that defines a dataset (hashable: the race function's static argument)."""

    track: str = "default"
    duration: float = 15.0  # s
    horizon: int = HORIZON
    max_iter: int = 15
    tol: float = 5e-3
    ego_v_scale: float = EGO_V_SCALE
    rival_v_scale: float = RIVAL_V_SCALE
    block_range: tuple = BLOCK_RANGE["id"]  # the rival drawn as in evaluation (scenario.py)
    expert: ExpertConfig = ExpertConfig()
    noisy: bool = False
    noise: NoisyConfig = NoisyConfig()

    @property
    def steps(self) -> int:
        return int(round(self.duration / DT))

    def to_json(self) -> dict:
        d = self._asdict()
        d["noise"] = self.noise._asdict()
        d["expert"] = self.expert._asdict()
        d["expert"]["options"] = [[k, list(v)] for k, v in self.expert.options]  # ordered: option indices
        return json.loads(json.dumps(d))

    @staticmethod
    def from_json(d: dict) -> "CollectConfig":
        d = dict(d)
        d["noise"] = NoisyConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in d["noise"].items()})
        ex = {k: tuple(v) if isinstance(v, list) else v for k, v in d["expert"].items()}
        ex["options"] = tuple((k, tuple(v)) for k, v in ex["options"])
        d["expert"] = ExpertConfig(**ex)
        return CollectConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def cost_params(cfg: CollectConfig):
    """The residual-cost parameters every player uses (the learning assumes them known)."""
    import jax.numpy as jnp

    from ..costs import CostParams

    return CostParams(v_scale=jnp.array([cfg.ego_v_scale, cfg.rival_v_scale]))


# ------------------------------------------------------------------------------ races

def _game(cfg: CollectConfig):
    from ..racing_game import RacingGame

    return RacingGame(n_cars=2, horizon=cfg.horizon, max_iter=cfg.max_iter, tol=cfg.tol)


def race_draws(cfg: CollectConfig, seed: int, index: int) -> dict:
    """The random draws of race `index` of dataset `seed` (host values; `key` for the race):
    the scenario (`scenario.draw_scenario`, as the evaluation draws it) and the reaction delay."""
    from ..scenario import draw_scenario

    key = jax.random.fold_in(jax.random.PRNGKey(seed), index)
    k_scn, k_delay, k_run = jax.random.split(key, 3)
    sc = jax.tree_util.tree_map(np.asarray, draw_scenario(k_scn, _track(cfg.track), 2, cfg.block_range))
    delay = int(jax.random.randint(k_delay, (), 0, cfg.noise.delay_max + 1)) if cfg.noisy else 0
    return dict(q0=sc["q0"], theta_r=sc["theta_r"], block=float(sc["block"]),
                side="inside" if bool(sc["inside"]) else "outside", lane=float(sc["lane"]), delay=delay, key=k_run)


@functools.lru_cache(maxsize=4)
def _track(name: str):
    from race_sim.track import load_track

    return load_track(name)


def demonstrator(cfg: CollectConfig):
    """The recorded ego: the expert (`expert.expert_policy`) with the noisy variant's reaction
    delay and control noise. A race_sim.runner.Policy of car 0 with params (theta_r [N, K],
    delay [] int, key); info: the expert's."""
    import jax.numpy as jnp

    from race_sim.runner import Policy
    from race_sim.vehicle import VehicleParams, clip_controls

    from .expert import expert_policy

    ex = expert_policy(_game(cfg), cost_params(cfg), cfg.expert)
    D = cfg.noise.delay_max + 1
    u_sigma = jnp.asarray(cfg.noise.u_sigma)
    vp = VehicleParams()

    def init(params, q0, track):
        return ex.init(params[0], q0, track), jnp.full((D, 2), jnp.nan, q0.dtype)

    def act(params, mem, state, track):
        theta_r, delay, key = params
        m, fifo = mem
        u, m, info = ex.act(theta_r, m, state, track)
        fifo = jnp.concatenate([u[None], fifo[:-1]], 0)  # fifo[0]: the newest choice
        u_app = jnp.where(jnp.isfinite(fifo[delay]), fifo[delay], u)
        if cfg.noisy:
            u_app = u_app + u_sigma * jax.random.normal(jax.random.fold_in(key, state.t), (2,), u_app.dtype)
        return clip_controls(state.q[0], u_app, vp), (m, fifo), info

    return Policy(init, act)


@functools.lru_cache(maxsize=8)
def _policies(cfg: CollectConfig):
    from ..planner_step import game_policy

    return demonstrator(cfg), game_policy(_game(cfg), 1, None, cost_params(cfg))


@functools.partial(jax.jit, static_argnums=0)
def _race(cfg: CollectConfig, track, q0, theta_r, delay, key):
    """One race of the demonstrator against the rival (race_sim.runner.run_race).
    theta_r [N, K] (the rival's game), delay [] int. Returns per-tick arrays (see
    `simulate`)."""
    import jax.numpy as jnp

    from race_sim import track as trk
    from race_sim.runner import run_race

    res = run_race(track, q0, _policies(cfg), cfg.steps, DT, params=((theta_r, delay, key), theta_r))
    st, info = res.states, res.info[0]
    pre = lambda a: a[:-1]  # the state each tick's control answers
    _, e = jax.vmap(lambda q: trk.frenet(track, q[:, :2]))(pre(st.q))
    out = dict(q=pre(st.q), s=pre(st.s), e=e, progress=pre(st.progress), collided=pre(st.collided),
               off_track=pre(st.off_track), u=res.u, theta=info.theta, option=info.option, J=info.J,
               fallback=jnp.stack([info.fallback, res.info[1].fallback], -1),
               iterations=jnp.stack([info.iterations, res.info[1].iterations], -1))
    last = res.final
    _, e_last = trk.frenet(track, last.q[:, :2])
    final = dict(q=last.q, s=last.s, e=e_last, progress=last.progress, collided=last.collided,
                 off_track=last.off_track)
    return out, final, last.position, st.position[0]


def simulate(cfg: CollectConfig, seed: int, index: int) -> dict:
    """Race `index` of dataset `seed`: numpy arrays q [S+1, N, 4], s, e, progress [S+1, N],
    status [S+1, N], u [S, N, 2], theta [S, N, K], option [S] (index into cfg.expert.options),
    and metadata."""
    import jax.numpy as jnp

    draws = race_draws(cfg, seed, index)
    track = _track(cfg.track)
    out, final, pos_end, pos_start = _race(cfg, track, jnp.asarray(draws["q0"]), jnp.asarray(draws["theta_r"]),
                                           jnp.asarray(draws["delay"]), draws["key"])
    out = jax.tree_util.tree_map(np.asarray, out)
    final = jax.tree_util.tree_map(np.asarray, final)
    cat = lambda k: np.concatenate([out[k], final[k][None]], 0)
    status = (cat("collided").astype(np.int64) * 1) | (cat("off_track").astype(np.int64) * 2)
    names = [k for k, _ in cfg.expert.options]
    opt = out["option"].astype(int)
    pos_end, pos_start = np.asarray(pos_end), np.asarray(pos_start)
    meta = dict(
        index=index, q0=draws["q0"].tolist(), rival_block=draws["block"], rival_side=draws["side"],
        rival_lane=draws["lane"], delay=draws["delay"],
        ego_options={n: int(np.sum(opt == i)) for i, n in enumerate(names)},
        option_switches=int(np.sum(opt[1:] != opt[:-1])),
        first_option=names[opt[0]] if len(opt) else None,
        safe=bool(not (status[-1, 0] & 3)), start_gap_m=float(pos_start[1] - pos_start[0]),
        end_leading_distance_m=float(pos_end[0] - pos_end[1]),
        fallbacks=int(out["fallback"].sum()), finite=bool(np.isfinite(out["q"]).all()),
    )
    return dict(q=cat("q"), s=cat("s"), e=cat("e"), progress=cat("progress"), status=status,
                u=out["u"], theta=out["theta"], option=opt, meta=meta)


# ------------------------------------------------------------------------------ bags

def write_bag(path: Path, race: dict, cfg: CollectConfig, seed: int, index: int) -> dict:
    """Write one race as an MCAP bag (observation model of the noisy variant applied here).
    Returns message counts per topic."""
    import jax.numpy as jnp

    from nnod_msgs_py.bag import BagWriter
    from nnod_msgs_py.topics import TOPICS, topic_name
    from nnod_msgs_py.wrappers import Control, LabelledVector, RaceState, clock
    from race_sim import track as trk

    from ..costs import option_labels, option_mask

    q, s, e, prog, status = race["q"], race["s"], race["e"], race["progress"], race["status"]
    S = race["u"].shape[0]
    N = q.shape[1]
    rng = np.random.default_rng([seed, index])
    nz = cfg.noise
    keep_tick = np.ones(S + 1, bool)
    keep_car = np.ones((S + 1, N), bool)
    keep_u = np.ones((S, N), bool)
    if cfg.noisy:
        q = q + rng.normal(size=q.shape) * np.asarray(nz.obs_sigma)
        track = _track(cfg.track)
        s_n, e_n = jax.jit(trk.frenet)(track, jnp.asarray(q[..., :2]))
        s_n, e = np.asarray(s_n), np.asarray(e_n)
        L = float(track.length)
        ds = s_n - s
        prog = prog + ds - L * np.ceil(ds / L - 0.5)  # trk.wrap_ds
        s = s_n
        keep_tick = rng.random(S + 1) >= nz.drop_prob
        keep_car[:, 1:] = rng.random((S + 1, N - 1)) >= nz.occlude_prob
        keep_u = rng.random((S, N)) >= nz.control_drop_prob
    labels = option_labels(CARS)
    mask = option_mask(N)
    t_state, t_clock = topic_name("race_state"), topic_name("clock")
    ty = lambda k: TOPICS[k].ros_type
    t_ctrl = [topic_name("control", c) for c in CARS]
    t_w = topic_name("cost_weights", CARS[0])
    counts: dict[str, int] = {}

    def put(w, topic, key, msg, ns):
        w.write(topic, ty(key), msg, ns)
        counts[topic] = counts.get(topic, 0) + 1

    with BagWriter(path, overwrite=True) as w:
        w.add_metadata("nnod_collect", {"seed": str(seed), "index": str(index),
                                        "config": json.dumps(cfg.to_json(), sort_keys=True),
                                        "meta": json.dumps(race["meta"], sort_keys=True)})
        for k in range(S + 1):
            ns = k * DT_NS
            put(w, t_clock, "clock", clock(ns), ns)
            if not keep_tick[k]:
                continue
            cars = [i for i in range(N) if keep_car[k, i]]
            st = RaceState(ns, tuple(CARS[i] for i in cars), q[k, cars], s[k, cars], e[k, cars],
                           prog[k, cars], status[k, cars])
            put(w, t_state, "race_state", st.to_msg(), ns)
            if k == S:
                continue
            for i in range(N):
                if keep_u[k, i]:
                    put(w, t_ctrl[i], "control", Control(ns, float(race["u"][k, i, 0]),
                                                        float(race["u"][k, i, 1])).to_msg(), ns)
            put(w, t_w, "cost_weights", LabelledVector(ns, labels, race["theta"][k][mask]).to_msg(), ns)
    return counts


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def bag_name(index: int) -> str:
    return f"race_{index:05d}.mcap"


def _worker_init() -> None:
    from race_sim.jax_setup import configure

    configure(float64=True)


def collect_one(job: tuple) -> dict:
    """Simulate and write race `index`; returns its manifest entry. job = (cfg json, seed,
    index, out dir). Top level so that spawned workers can run it."""
    cfg_json, seed, index, out = job
    cfg = CollectConfig.from_json(cfg_json)
    out = Path(out)
    race = simulate(cfg, seed, index)
    final = out / bag_name(index)
    tmp = out / (bag_name(index) + ".tmp")
    counts = write_bag(tmp, race, cfg, seed, index)
    os.replace(tmp, final)
    return dict(race["meta"], bag=final.name, messages=counts, sha256=sha256(final))


# ------------------------------------------------------------------------------ manifest

def manifest_path(out: Path) -> Path:
    return Path(out) / "manifest.json"


def read_manifest(out: Path) -> dict | None:
    p = manifest_path(out)
    if not p.exists():
        return None
    try:
        m = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: not valid JSON ({exc})") from None
    if m.get("format") != FORMAT:
        raise ValueError(f"{p}: not an {FORMAT} manifest")
    return m


def _write_manifest(out: Path, m: dict) -> None:
    p = manifest_path(out)
    tmp = p.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(m, indent=1, sort_keys=True))
    os.replace(tmp, p)


def collect(out: Path, races: int, seed: int, cfg: CollectConfig, workers: int = 1, progress: bool = True) -> dict:
    """Collect races 0..races-1 into `out` (skipping finished ones). Returns the manifest."""
    from tqdm import tqdm

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    m = read_manifest(out)
    cj = cfg.to_json()
    if m is None:
        m = dict(format=FORMAT, version=VERSION, seed=seed, config=cj, cars=list(CARS), dt=DT, races={})
    elif m["seed"] != seed or m["config"] != cj:
        raise ValueError(f"{manifest_path(out)} was made with another seed/config; collect into a new --out "
                         f"(have seed {m['seed']}, asked {seed})")
    todo = [i for i in range(races) if not ((out / bag_name(i)).exists() and bag_name(i) in m["races"])]
    skipped = races - len(todo)
    jobs = [(cj, seed, i, str(out)) for i in todo]
    bar = tqdm(total=races, initial=skipped, desc="nnod-collect", unit="race", disable=not progress)

    def done(entry):
        m["races"][entry["bag"]] = entry
        m["races"] = dict(sorted(m["races"].items()))
        _write_manifest(out, m)
        bar.update(1)

    if workers <= 1 or not jobs:
        for j in jobs:
            done(collect_one(j))
    else:
        import multiprocessing as mp

        with mp.get_context("spawn").Pool(min(workers, len(jobs)), initializer=_worker_init) as pool:
            for entry in pool.imap_unordered(collect_one, jobs):
                done(entry)
    bar.close()
    _write_manifest(out, m)
    m["_skipped"] = skipped
    return m


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="nnod-collect", description=__doc__.split("\n")[0])
    ap.add_argument("--races", type=int, required=True, help="number of races (indices 0..N-1)")
    ap.add_argument("--out", required=True, help="dataset folder (bags + manifest.json)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=15.0, help="race length (s)")
    ap.add_argument("--noisy", action="store_true", help="the noisy-partial variant (module docstring)")
    ap.add_argument("--workers", type=int, default=1, help="parallel processes (spawned)")
    ap.add_argument("--horizon", type=int, default=HORIZON, help="planning horizon of both players (steps)")
    ap.add_argument("--track", default="default")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    if a.races < 0 or a.duration <= 0 or a.horizon < 1:
        print("nnod-collect: --races >= 0, --duration > 0 and --horizon >= 1 required", file=sys.stderr)
        return 2
    _worker_init()
    cfg = CollectConfig(track=a.track, duration=a.duration, horizon=a.horizon, noisy=a.noisy)
    try:
        m = collect(Path(a.out), a.races, a.seed, cfg, a.workers, progress=not a.quiet)
    except ValueError as exc:
        print(f"nnod-collect: {exc}", file=sys.stderr)
        return 2
    n_safe = sum(r["safe"] for r in m["races"].values())
    print(f"nnod-collect: {len(m['races'])} races in {a.out} ({m['_skipped']} skipped as done), "
          f"{n_safe} safe")
    return 0


# ------------------------------------------------------------------------------ reading

class Episode(NamedTuple):
    """One race on the 10 Hz grid; NaN where unobserved.
    x [S+1, N*4], mask_x [S+1, N*4], u [S, N, 2], mask_u [S, N, 2]."""

    name: str
    x: np.ndarray
    mask_x: np.ndarray
    u: np.ndarray
    mask_u: np.ndarray


def read_bag(path: Path | str, cars: Sequence[str] = CARS, steps: int | None = None) -> Episode:
    """A race bag -> Episode. Ticks from header stamps (k = stamp / 0.1 s); the number of
    steps from `steps` or the last /clock."""
    from nnod_msgs_py.bag import BagReader
    from nnod_msgs_py.topics import topic_name
    from nnod_msgs_py.wrappers import Control, RaceState

    path = Path(path)
    reader = BagReader(path)
    t_state, t_clock = topic_name("race_state"), topic_name("clock")
    t_ctrl = {topic_name("control", c): i for i, c in enumerate(cars)}
    states, ctrls, last = {}, {}, 0
    for m in reader.messages(topics=[t_state, t_clock, *t_ctrl]):
        if m.topic == t_clock:
            last = max(last, int(m.msg.clock.sec) * 10**9 + int(m.msg.clock.nanosec))
        elif m.topic == t_state:
            st = RaceState.from_msg(m.msg, m.topic)
            states[int(round(st.stamp_ns / DT_NS))] = st
        else:
            c = Control.from_msg(m.msg, m.topic)
            ctrls[(int(round(c.stamp_ns / DT_NS)), t_ctrl[m.topic])] = (c.a, c.delta)
    S = int(round(last / DT_NS)) if steps is None else int(steps)
    if S < 1:
        raise ValueError(f"{path}: no ticks recorded")
    N = len(cars)
    x = np.full((S + 1, N * 4), np.nan)
    u = np.full((S, N, 2), np.nan)
    for k, st in states.items():
        if 0 <= k <= S:
            for j, c in enumerate(st.cars):
                if c in cars:
                    i = cars.index(c)
                    x[k, 4 * i:4 * i + 4] = st.x[j]
    for (k, i), v in ctrls.items():
        if 0 <= k < S:
            u[k, i] = v
    return Episode(path.stem, x, np.isfinite(x), u, np.isfinite(u))


def load_dataset(folder: Path | str) -> tuple[dict, list[Episode]]:
    """(manifest, episodes in race order) of a dataset folder."""
    folder = Path(folder)
    m = read_manifest(folder)
    if m is None:
        raise ValueError(f"{folder}: no manifest.json (not an nnod-collect dataset)")
    steps = int(round(m["config"]["duration"] / DT))
    eps = [read_bag(folder / name, tuple(m["cars"]), steps) for name in sorted(m["races"])]
    if not eps:
        raise ValueError(f"{folder}: the manifest lists no races")
    return m, eps


class Windows(NamedTuple):
    """Fixed-length windows (numpy): x [B, W+1, N*4], mask_x, u [B, W, N, 2], mask_u;
    episode [B] (index into the episode list), start [B] (first tick); skipped = windows left
    out because some state entry is never observed in them (the game cannot be started)."""

    x: np.ndarray
    mask_x: np.ndarray
    u: np.ndarray
    mask_u: np.ndarray
    episode: np.ndarray
    start: np.ndarray
    skipped: int = 0

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def take(self, idx) -> "Windows":
        idx = np.asarray(idx)
        return Windows(self.x[idx], self.mask_x[idx], self.u[idx], self.mask_u[idx], self.episode[idx],
                       self.start[idx], 0)


def make_windows(episodes: Sequence[Episode], length: int, stride: int | None = None,
                 episode_ids: Sequence[int] | None = None) -> Windows:
    """Cut episodes into windows of `length` steps (length + 1 states), every `stride` ticks.
    Raises ValueError for a window with nothing observed; skips (and counts) windows where a
    state entry is never observed."""
    from .inverse_game import check_observed

    stride = length if stride is None else int(stride)
    if length < 1 or stride < 1:
        raise ValueError("window length and stride must be >= 1")
    ids = range(len(episodes)) if episode_ids is None else episode_ids
    xs, mxs, us, mus, ep, st = [], [], [], [], [], []
    skipped = 0
    for e_i in ids:
        e = episodes[e_i]
        S = e.u.shape[0]
        for k in range(0, S - length + 1, stride):
            mx, mu = e.mask_x[k:k + length + 1], e.mask_u[k:k + length]
            check_observed(mx[None], mu[None])
            if not mx.any(axis=0).all():
                skipped += 1
                continue
            xs.append(np.where(mx, e.x[k:k + length + 1], 0.0))
            mxs.append(mx)
            us.append(np.where(mu, e.u[k:k + length], 0.0))
            mus.append(mu)
            ep.append(e_i)
            st.append(k)
    if not xs:
        raise ValueError(f"no usable window of {length} steps in {len(list(ids))} episode(s)")
    return Windows(np.stack(xs), np.stack(mxs), np.stack(us), np.stack(mus), np.asarray(ep), np.asarray(st), skipped)


def concat_windows(a: Windows, b: Windows) -> Windows:
    """The windows of a then b (b's episode indices shifted past a's)."""
    off = int(a.episode.max()) + 1 if len(a) else 0
    cat = lambda f: np.concatenate([getattr(a, f), getattr(b, f)])
    return Windows(cat("x"), cat("mask_x"), cat("u"), cat("mask_u"), np.concatenate([a.episode, b.episode + off]),
                   cat("start"), a.skipped + b.skipped)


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
                   w.start, w.skipped)


def filled_races(episodes: Sequence[Episode], n_cars: int = 2) -> np.ndarray:
    """Every race's states with unobserved entries filled as the losses fill them
    (`inverse_game.fill_masked`) -> [E, S+1, N, 4] (races of equal length)."""
    import jax.numpy as jnp

    from .inverse_game import fill_masked

    lengths = {e.x.shape[0] for e in episodes}
    if len(lengths) != 1:
        raise ValueError(f"races of different lengths {sorted(lengths)}: one dataset has one race duration")
    fill = jax.jit(jax.vmap(fill_masked))
    X = np.asarray(fill(jnp.asarray(np.stack([e.x for e in episodes])), jnp.asarray(np.stack([e.mask_x for e in episodes]))))
    return X.reshape(X.shape[0], X.shape[1], n_cars, 4)


def opinion_context(races: np.ndarray, Z: np.ndarray, episode, start, L: int):
    """`inverse_game.OpinionContext` of windows (episode [B], start [B] ticks) from the filled
    races [E, S+1, N, 4] and their unrolled opinions Z [E, S+1, N, K] (numpy arrays)."""
    from .inverse_game import OpinionContext

    episode, start = np.asarray(episode), np.asarray(start)
    ticks = start[:, None] - L + np.arange(L)[None]  # [B, L]
    q_hist = races[episode[:, None], np.maximum(ticks, 0)]
    z_hist = Z[episode, np.maximum(start - L, 0)]
    return OpinionContext(z_hist, q_hist, ticks >= 0, ticks == 0, start == 0)


def normalisation_stats(windows: Windows, track, n_cars: int = 2, kind: str = "neural_nod") -> dict:
    """Feature mean/std over every state of the windows (filled as the losses fill them),
    and the observed controls' mean/std. -> dict of lists."""
    import jax
    import jax.numpy as jnp

    from .inverse_game import fill_masked
    from .networks import features, lookahead, std_floor

    fill = jax.jit(jax.vmap(fill_masked))
    Q = np.asarray(fill(jnp.asarray(windows.x), jnp.asarray(windows.mask_x)))
    Q = Q.reshape(-1, n_cars, 4)
    ahead = lookahead(kind)
    f = np.asarray(jax.jit(jax.vmap(lambda q: features(track, q, ahead)))(jnp.asarray(Q)))
    u = np.where(windows.mask_u, windows.u, np.nan).reshape(-1, 2)
    return dict(feature_mean=f.mean(0).tolist(), feature_std=np.maximum(f.std(0), std_floor(n_cars, ahead)).tolist(),
                u_mean=np.nanmean(u, 0).tolist(), u_std=np.nanstd(u, 0).tolist(),
                windows=int(len(windows)), states=int(Q.shape[0]))


if __name__ == "__main__":
    sys.exit(main())

"""The files of an nnod-collect dataset: race bags, the manifest, and reading them back.

One race = one bag `race_NNNNN.mcap` in the ros2 profile, with the runtime's topics and types:
  /clock               rosgraph_msgs/msg/Clock        every tick (10 Hz), stamp k * 0.1 s
  /race/state          sensor_msgs/msg/JointState     all observed cars (wrappers.RaceState)
  /ego/control         sensor_msgs/msg/JointState     the applied control (wrappers.Control)
  /rival/control       sensor_msgs/msg/JointState
  /ego/cost_weights    sensor_msgs/msg/JointState     the weights theta of the ego's chosen game
                                                      (labels car/option, costs.option_labels)
and `manifest.json` beside the bags: format, seed, the full config, and per race its
metadata (start, rival weights, option switches, outcome, message counts, noise draws).

`write_bag` applies the noisy-partial variant's observation model (`config`; drawn from
numpy's default_rng([seed, index])); `read_bag` turns every missing value into a False entry
of the masks (Episode); `load_dataset` reads a whole folder.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import NamedTuple, Sequence

import jax
import numpy as np
from race_sim.timing import DT

from .config import CARS, DT_NS, FORMAT, CollectConfig, race_track

# ------------------------------------------------------------------------------ writing

def write_bag(path: Path, race: dict, cfg: CollectConfig, seed: int, index: int) -> dict:
    """Write one race as an MCAP bag (observation model of the noisy variant applied here);
    race["reverse"] [S, N] (optional) marks reverse-gear controls. Returns message counts per
    topic."""
    import jax.numpy as jnp

    from nnod_msgs_py.bag import BagWriter
    from nnod_msgs_py.topics import TOPICS, topic_name
    from nnod_msgs_py.wrappers import Control, LabelledVector, RaceState, clock
    from race_sim import track as trk

    from ...costs import option_labels, option_mask

    q, s, e, prog, status = race["q"], race["s"], race["e"], race["progress"], race["status"]
    S = race["u"].shape[0]
    N = q.shape[1]
    reverse = np.asarray(race.get("reverse", np.zeros((S, N), bool)), bool)
    rng = np.random.default_rng([seed, index])
    nz = cfg.noise
    keep_tick = np.ones(S + 1, bool)
    keep_car = np.ones((S + 1, N), bool)
    keep_u = np.ones((S, N), bool)
    if cfg.noisy:
        q = q + rng.normal(size=q.shape) * np.asarray(nz.obs_sigma)
        track = race_track(cfg.track)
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
                    put(w, t_ctrl[i], "control", Control(ns, float(race["u"][k, i, 0]), float(race["u"][k, i, 1]),
                                                        bool(reverse[k, i])).to_msg(), ns)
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


def write_manifest(out: Path, m: dict) -> None:
    p = manifest_path(out)
    tmp = p.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(m, indent=1, sort_keys=True))
    os.replace(tmp, p)


# ------------------------------------------------------------------------------ reading

class Episode(NamedTuple):
    """One race on the 10 Hz grid; NaN where unobserved.
    x [S+1, N*4], mask_x [S+1, N*4], u [S, N, 2], mask_u [S, N, 2]; theta [S, N, K] the ego's
    recorded /ego/cost_weights per tick (NaN where not recorded; None: not read)."""

    name: str
    x: np.ndarray
    mask_x: np.ndarray
    u: np.ndarray
    mask_u: np.ndarray
    theta: np.ndarray | None = None


def read_bag(path: Path | str, cars: Sequence[str] = CARS, steps: int | None = None) -> Episode:
    """A race bag -> Episode. Ticks from header stamps (k = stamp / 0.1 s); the number of
    steps from `steps` or the last /clock."""
    from nnod_msgs_py.bag import BagReader
    from nnod_msgs_py.topics import topic_name
    from nnod_msgs_py.wrappers import Control, LabelledVector, RaceState

    from ...costs import option_mask

    path = Path(path)
    reader = BagReader(path)
    t_state, t_clock = topic_name("race_state"), topic_name("clock")
    t_ctrl = {topic_name("control", c): i for i, c in enumerate(cars)}
    t_w = topic_name("cost_weights", cars[0])
    states, ctrls, weights, last = {}, {}, {}, 0
    for m in reader.messages(topics=[t_state, t_clock, t_w, *t_ctrl]):
        if m.topic == t_clock:
            last = max(last, int(m.msg.clock.sec) * 10**9 + int(m.msg.clock.nanosec))
        elif m.topic == t_state:
            st = RaceState.from_msg(m.msg, m.topic)
            states[int(round(st.stamp_ns / DT_NS))] = st
        elif m.topic == t_w:
            lv = LabelledVector.from_msg(m.msg, m.topic)
            weights[int(round(lv.stamp_ns / DT_NS))] = np.asarray(lv.values, float)
        else:
            c = Control.from_msg(m.msg, m.topic)
            # a reverse-gear control (a stall manoeuvre, not a move of the game) counts as missing
            ctrls[(int(round(c.stamp_ns / DT_NS)), t_ctrl[m.topic])] = (np.nan, np.nan) if c.reverse else (c.a, c.delta)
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
    mask = option_mask(N)
    theta = np.full((S,) + mask.shape, np.nan)
    for k, v in weights.items():
        if 0 <= k < S and v.size == mask.sum():  # a vector of another layout counts as not recorded
            theta[k] = 0.0  # slots no option has
            theta[k][mask] = v
    return Episode(path.stem, x, np.isfinite(x), u, np.isfinite(u), theta)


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

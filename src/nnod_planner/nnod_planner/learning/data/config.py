"""What defines an nnod-collect dataset: CollectConfig (with NoisyConfig, the noisy-partial
variant's parameters) and the racing game, costs and track it implies.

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
The delay and the control noise act in the race (`races.demonstrator`), the rest when the
race is written (`bags.write_bag`). The reader turns every missing value into a False entry
of the masks; nothing is imputed in the data (the losses interpolate for their own inputs
only, see inverse_game).
"""
from __future__ import annotations

import functools
import json
from typing import NamedTuple

from race_sim.timing import CONTROL_HZ, DT

from ...defaults import EGO_V_SCALE, HORIZON, RIVAL_V_SCALE, SCENARIO_STALL_STOP
from ...defaults import BLOCK_RANGE
from ..expert import ExpertConfig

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
    settled_every: int = 0  # race i starts settled (scenario.settled_start) if i % settled_every == 0; 0: none
    plan_dt: float = DT  # s per plan step of both players' games (RacingGame.dt; a manifest without it: DT;
    # nnod-collect's default is defaults.PLAN_DT)
    stall_stop: int = SCENARIO_STALL_STOP  # both players' solver rule (RacingGame.stall_stop; a manifest without
    # it: 0, the rule the shipped data were collected with; the ego planners' default is defaults.STALL_STOP)

    @property
    def steps(self) -> int:
        return int(round(self.duration / DT))

    def to_json(self) -> dict:
        d = self._asdict()
        d["noise"] = self.noise._asdict()
        d["expert"] = self.expert._asdict()
        d["expert"]["options"] = [[k, list(v)] for k, v in self.expert.options]  # ordered: option indices
        for k, default in (("settled_every", 0), ("plan_dt", DT), ("stall_stop", 0)):  # left out at their defaults:
            if d[k] == default:  # datasets made before them still resume
                del d[k]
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

    from ...costs import CostParams

    return CostParams(v_scale=jnp.array([cfg.ego_v_scale, cfg.rival_v_scale]))



def race_game(cfg: CollectConfig):
    """The racing game both players plan with (horizon, plan step, ILQ iterations, tolerance and
    stall stop of cfg)."""
    from ...racing_game import RacingGame

    return RacingGame(n_cars=2, horizon=cfg.horizon, dt=cfg.plan_dt, max_iter=cfg.max_iter, tol=cfg.tol,
                      stall_stop=cfg.stall_stop)


@functools.lru_cache(maxsize=4)
def race_track(name: str):
    """The dataset's track by name (loaded once per process)."""
    from race_sim.track import load_track

    return load_track(name)

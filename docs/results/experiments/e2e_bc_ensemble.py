"""E2E-BC ensemble check (stop 36): does averaging the controls of independently trained clones
(the expert data's training seeds, each its DAgger round-1 policy) cut the collisions that every
single clone has (e2e_bc_closing_wd.txt)? The members and the ensemble race the 20 closed-loop
validation races of seed 7 exactly as checkpoint selection does (select.closed_loop_table).
Usage: python e2e_bc_ensemble.py RUN_DIR [RUN_DIR ...]  (each holding round1.msgpack)"""
import json
import sys
from typing import NamedTuple

from race_sim.jax_setup import configure

configure(float64=True)

from nnod_planner.learning.checkpoint import load_checkpoint  # noqa: E402
from nnod_planner.learning.data.config import CollectConfig, cost_params, race_game  # noqa: E402
from nnod_planner.learning.select import closed_loop_table  # noqa: E402
from race_sim.track import load_track  # noqa: E402


class Ensemble(NamedTuple):
    """Duck-typed e2e_bc Predictor: the mean control of its members (each with its own norm)."""
    kind: str
    members: tuple

    @property
    def n_cars(self):
        return self.members[0].n_cars

    def control(self, params, track, Q):
        return sum(m.control(p, track, Q) for m, p in zip(self.members, params)) / len(self.members)


runs = sys.argv[1:]
cks = [load_checkpoint(f"{r}/round1.msgpack", "e2e_bc") for r in runs]
ccfg = CollectConfig.from_json(json.load(open("bags/expert/manifest.json"))["config"])  # as train.py
track, cost, game = load_track(ccfg.track), cost_params(ccfg), race_game(ccfg)
out = {}
for r, ck in zip(runs, cks):
    out[r] = closed_loop_table(ck.predictor(), {"round1": ck.params}, track, cost, 20, 20.0, game=game)["round1"]
    print(r, json.dumps(out[r]), flush=True)
ens = Ensemble("e2e_bc", tuple(ck.predictor() for ck in cks))
out["ensemble"] = closed_loop_table(ens, {"mean": tuple(ck.params for ck in cks)}, track, cost, 20, 20.0,
                                    game=game)["mean"]
print("ensemble", json.dumps(out["ensemble"]), flush=True)

"""One source per constant: the YAML defaults the nodes load agree with the code's defaults."""
import inspect
import pathlib

import pytest

from nnod_msgs_py.node_params import yaml_defaults
from nnod_planner.costs import CostParams, default_weights
from nnod_planner.defaults import CONTACT_GUARD, HORIZON, PLAN_DT, RIVAL_BLOCK, STALL_STOP
from nnod_planner.planner_core import PlannerCore
from nnod_planner.racing_game import RacingGame
from race_sim.timing import CONTROL_HZ, DT

PLANNER_YAML = pathlib.Path(__file__).resolve().parents[1] / "src/nnod_planner/nnod_planner/config/planner.yaml"


def test_planner_yaml_cost_section_is_costparams():
    y = yaml_defaults(PLANNER_YAML)
    got = {k[len("cost."):]: v for k, v in y.items() if k.startswith("cost.")}
    assert set(got) == set(CostParams._fields), "every CostParams field is in planner.yaml, nothing else"
    for f, v in CostParams()._asdict().items():
        assert got[f] == pytest.approx(v), f


def test_planner_yaml_game_defaults_are_the_code_defaults():
    y = yaml_defaults(PLANNER_YAML)
    assert y["horizon"] == HORIZON == RacingGame().horizon
    assert y["block_weight"] == RIVAL_BLOCK == default_weights(2)[1, 0]
    core = inspect.signature(PlannerCore).parameters
    assert y["plan_dt"] == PLAN_DT == core["plan_dt"].default == 2 * DT
    assert y["contact_guard"] == CONTACT_GUARD == core["contact_guard"].default
    assert y["stall_stop"] == STALL_STOP == core["stall_stop"].default
    # the core's own defaults stay neutral: plan steps of one control period, no guard, no stall stop
    assert RacingGame().dt == DT == 1.0 / CONTROL_HZ and RacingGame().contact_guard == 0.0 == RacingGame().stall_stop


def test_nnod_race_rivals_play_the_scenario_and_the_ego_the_planner():
    """nnod-race: every rival node gets the contact guard off and the scenario's stall stop (as
    nnod-eval's rival); the ego keeps planner.yaml's."""
    from nnod_planner.defaults import SCENARIO_STALL_STOP
    from nnod_planner.launch import parse_args, race_plan

    cars, doc, per = race_plan(parse_args(["--rivals", "2"]))
    assert cars == ["ego", "rival1", "rival2"]
    for r in ("rival1", "rival2"):
        args = per[f"{r}_planner"]
        assert "contact_guard:=0.0" in args and f"stall_stop:={SCENARIO_STALL_STOP}" in args
    assert not any(a.startswith("stall_stop") for a in per["ego_planner"])
    assert yaml_defaults(PLANNER_YAML)["stall_stop"] == STALL_STOP

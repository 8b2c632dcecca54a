"""nnod-endurance with a rival that also has a lane preference, as the id rival always has one
(scenario.rival_theta: weight on the inside or outside lane term). Diagnostic only.

Usage: python docs/results/experiments/endurance_rivals/lane_rival.py SIDE WEIGHT <nnod-endurance args>
  e.g. ... lane_rival.py outside 0.5 --track default --method neural_nod --rival-block-weight 0 --json F
"""
import sys

import nnod_planner.costs as costs

side, lane = sys.argv[1], float(sys.argv[2])
if side not in ("inside", "outside"):
    sys.exit("SIDE: inside or outside")
_default_weights = costs.default_weights


def with_lane(n_cars, block=30.0):
    """default_weights plus the rival's lane preference (endurance.py reads it at call time)."""
    theta = _default_weights(n_cars, block).copy()
    theta[1:, 1 if side == "inside" else 2] = lane
    return theta


costs.default_weights = with_lane
from nnod_planner.evaluation.endurance import main  # noqa: E402

sys.exit(main(sys.argv[3:]))

"""Scenario defaults shared by the tools, the planner and the data collection, defined once.

No JAX import: entry points read these for their argparse defaults before they configure JAX.
"""
HORIZON = 21  # control steps T of every planner's game (the plan has T+1 states)
RIVAL_BLOCK = 30.0  # the rival's nominal block weight theta_bl (and the ego's model of it)
EGO_V_SCALE = 0.7  # the ego's reference-speed scale (fraction of the track's v_ref)
RIVAL_V_SCALE = 0.55  # the rival's reference-speed scale
BLOCK_RANGE = {"id": (0.0, 30.0), "ood": (60.0, 80.0)}  # the rival's block weight draws (scenario.py)
LANE_RANGE = (0.0, 1.0)  # the rival's lane-preference weight draws
PLAN_DT = 0.2  # s per plan step of every game (RacingGame.dt; two control periods: 21 steps see 4.2 s)
STALL_STOP = 0  # > 0: an ego planner's solve ends, not converged, after this many consecutive short line-search
#                steps that raised the summed cost (ilq_game.solve_game; 0: off; 1 is measured, not adopted:
#                faster solves, fewer safe races against strong blockers: docs/results/experiments/stall_stop/)
SCENARIO_STALL_STOP = 0  # the rivals' and the expert's solver rule: the scenario of the datasets (learning/data),
#                          unchanged by the ego planners' STALL_STOP
CONTACT_GUARD = 1.0  # s of each ego plan checked for contact with a car ahead (planner_step.planned_contact; rivals: 0)

"""nnod_planner."""

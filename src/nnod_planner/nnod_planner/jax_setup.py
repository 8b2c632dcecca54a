"""Moved to race_sim.jax_setup (the simulator needs it too); kept as an alias."""
from race_sim.jax_setup import cache_dir, configure, split_host  # noqa: F401

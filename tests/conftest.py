"""Test-wide setup: float64 (finite differences need it), the persistent JAX compilation
cache (a second run starts fast), and per-run ROS isolation for the integration tests."""
import os
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]
# The real tracks ship inside the repository as race_sim package data (nothing outside the
# clone is read).
PACKAGED_TRACKS = ROOT / "src" / "race_sim" / "race_sim" / "tracks"

os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(ROOT / ".cache" / "jax"))
os.environ.setdefault("JAX_ENABLE_X64", "1")
# Tests read the tracks shipped in the repository, whatever the caller's environment says.
os.environ.pop("NNOD_TRACKS_DIR", None)
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
# One DDS domain per test run so that parallel runs never hear each other.
os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def shared_tracks() -> pathlib.Path:
    """The folder of real tracks shipped with race_sim (src/race_sim/race_sim/tracks; the name
    is historical: they used to come from a sibling folder). Fails loudly if missing."""
    assert PACKAGED_TRACKS.is_dir(), f"packaged real tracks expected at {PACKAGED_TRACKS}"
    return PACKAGED_TRACKS

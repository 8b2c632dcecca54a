"""Test-wide setup: float64 (finite differences need it), the persistent JAX compilation
cache (a second run starts fast), per-run ROS isolation for the integration tests, test
tiers, and the `procs` fixture that starts child processes and kills what is left."""
import os
import pathlib
import signal
import subprocess

ROOT = pathlib.Path(__file__).resolve().parents[1]
# The real tracks ship inside the repository as race_sim package data (nothing outside the
# clone is read).
PACKAGED_TRACKS = ROOT / "src" / "race_sim" / "race_sim" / "tracks"

os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(ROOT / ".cache" / "jax"))
os.environ.setdefault("JAX_ENABLE_X64", "1")
# Tests read the tracks shipped in the repository, whatever the caller's environment says.
os.environ.pop("NNOD_TRACKS_DIR", None)
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
# One DDS domain per test run, and per pytest-xdist worker (`make test` runs the ROS tests on
# two), so that parallel runs and workers never hear each other. The run's base is chosen once,
# in the first process (workers inherit it); a ROS_DOMAIN_ID the caller set is kept.
if "ROS_DOMAIN_ID" not in os.environ or "NNOD_TEST_DOMAIN_BASE" in os.environ:
    _base = int(os.environ.setdefault("NNOD_TEST_DOMAIN_BASE", str(100 + 4 * (os.getpid() % 25))))
    os.environ["ROS_DOMAIN_ID"] = str(_base + int(os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:]) % 4)

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def packaged_tracks() -> pathlib.Path:
    """The folder of real tracks shipped with race_sim (src/race_sim/race_sim/tracks; the name
    is historical: they used to come from a sibling folder). Fails loudly if missing."""
    assert PACKAGED_TRACKS.is_dir(), f"packaged real tracks expected at {PACKAGED_TRACKS}"
    return PACKAGED_TRACKS


# Test tiers. `make test-fast` runs `-m "not ros and not slow"`: the pure core (track, dynamics,
# NOD, LQ/ILQ games, costs, race bookkeeping, planner fuzz, messages and bags) in a few
# minutes; `make test` runs everything. Tiers are set here by file (and by test for single long
# tests in otherwise fast files), so a new test lands in the fast tier unless it is listed (or is a
# test_ros_*.py file).
# Files that start nodes as processes over DDS: every test_ros_*.py, and these.
ROS_FILES = {"test_record_replay.py", "test_viz.py", "test_demo_guide.py", "test_colcon.py"}
SLOW_FILES = {"test_learning.py", "test_evaluation.py", "test_figures.py", "test_indecision_game.py",
              "test_laps.py", "test_tools_behave.py", "test_bag_repair.py", "test_opinion_learning.py"}
SLOW_TESTS = {"test_faster_ego_passes_slower_rival_safely_in_a_20s_race"}  # test_racing_game.py
# `make test` distributes whole files over the pytest-xdist workers (`--dist loadfile`), so an
# expensive module fixture (the indecision study, the compiled inverse game, the two-device
# training run, the fuzzed planners) is built once per run, not once per worker. (`loadgroup`
# cannot do it here: pytest-xdist 3.8 marks a group by rewriting `item._nodeid`, which pytest 9
# no longer reads.) The files that take longest go first, largest first, so that the small ones
# fill the end of both workers instead of one long file running alone at the end.
LONGEST_FILES = ("test_ros_eval.py", "test_ros_race.py", "test_ros_reverse.py",  # the ROS phase's longest
                 "test_opinion_learning.py", "test_learning.py", "test_indecision_game.py",
                 "test_tools_behave.py", "test_figures.py", "test_evaluation.py", "test_laps.py",
                 "test_planner_fuzz.py", "test_racing_game.py", "test_aot.py", "test_planner_poison.py")


def pytest_configure(config):
    config.addinivalue_line("markers", "ros: starts ROS nodes as processes (DDS); not in make test-fast")
    config.addinivalue_line("markers", "slow: long races, training or evaluation runs; not in make test-fast")


def pytest_collection_modifyitems(config, items):
    for item in items:
        name = item.path.name
        if name in ROS_FILES or name.startswith("test_ros_"):
            item.add_marker(pytest.mark.ros)
        if name in SLOW_FILES or item.originalname in SLOW_TESTS:
            item.add_marker(pytest.mark.slow)
    rank = {name: k for k, name in enumerate(LONGEST_FILES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: the rest keep their order


@pytest.fixture
def procs(tmp_path):
    """Start child processes (own process group, this test's ROS environment, output to a log
    file); every one still running at the end is SIGKILLed."""
    started = []

    def start(cmd, name):
        log = open(tmp_path / f"{name}.log", "w")
        p = subprocess.Popen([str(c) for c in cmd], env=dict(os.environ), stdout=log,
                             stderr=subprocess.STDOUT, start_new_session=True)
        p.log_path = tmp_path / f"{name}.log"
        started.append((p, log))
        return p

    yield start
    for p, log in started:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)
        log.close()


# Diagnostic: NNOD_COMPILE_REPORT=FILE appends "<s compiling> <s in all> <test id>" per test (this
# process's XLA compiles, module fixtures included; not those of child processes), and
# NNOD_COMPILE_LOG=FILE beside it "<s> <function> <test id>" per compiled program (a persistent
# cache hit counts its retrieval).
if os.environ.get("NNOD_COMPILE_REPORT"):
    import jax.monitoring

    _compile_s = [0.0]
    _log = os.environ.get("NNOD_COMPILE_LOG")
    _current = ["(collection)"]

    def _on_duration(event, secs, fun_name="?", **_):
        if event.endswith("backend_compile_duration"):
            _compile_s[0] += secs
            if _log:
                with open(_log, "a") as f:
                    f.write(f"{secs:.2f} {fun_name} {_current[0]}\n")

    jax.monitoring.register_event_duration_secs_listener(_on_duration)

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        import time

        _compile_s[0], t0 = 0.0, time.perf_counter()
        _current[0] = item.nodeid
        yield
        with open(os.environ["NNOD_COMPILE_REPORT"], "a") as f:
            f.write(f"{_compile_s[0]:.2f} {time.perf_counter() - t0:.2f} {item.nodeid}\n")

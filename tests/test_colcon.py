"""colcon build of the ROS workspace (issue #12): `colcon build` over ros_ws/ into a temporary
directory; the install space holds what a full ROS 2 Jazzy install uses: the ament index
marker and package.xml of every package, every console script under lib/<pkg>/ (where
`ros2 run <pkg> <exe>` looks), and the package data (configs, the real tracks with their
licences, the shipped checkpoints). The installed code then runs from the install space alone
(not from the source tree): a console script, the shipped tracks, the ament index lookup."""
import importlib.metadata
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
PKGS = ("nnod_msgs_py", "race_sim", "nnod_planner")
PY = f"python{sys.version_info.major}.{sys.version_info.minor}"


@pytest.fixture(scope="module")
def install(tmp_path_factory):
    colcon = BIN / "colcon"
    assert colcon.exists(), "colcon is not installed in the venv (requirements/requirements.in)"
    base = tmp_path_factory.mktemp("colcon")
    env = dict(os.environ, PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}")
    out = subprocess.run([str(colcon), "--log-base", str(base / "log"), "build", "--base-paths",
                          str(ROOT / "ros_ws"), "--build-base", str(base / "build"),
                          "--install-base", str(base / "install"), "--event-handlers", "console_direct-"],
                         cwd=base, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, (out.stdout + out.stderr)[-4000:]
    for pkg in PKGS:
        assert f"Finished <<< {pkg}" in out.stdout, out.stdout
    return base / "install"


def _site(install, pkg):
    return install / pkg / "lib" / PY / "site-packages"


def test_install_space_has_every_entry_point_and_resource(install):
    for pkg in PKGS:
        prefix = install / pkg
        assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / pkg).is_file(), pkg
        assert (prefix / "share" / pkg / "package.xml").is_file(), pkg
        scripts = {ep.name for ep in importlib.metadata.distribution(pkg).entry_points
                   if ep.group == "console_scripts"}
        assert scripts, pkg
        for name in scripts:
            exe = prefix / "lib" / pkg / name
            assert exe.is_file() and os.access(exe, os.X_OK), f"{pkg}: lib/{pkg}/{name} missing"
        assert (_site(install, pkg) / pkg / "__init__.py").is_file(), pkg
    rs = _site(install, "race_sim") / "race_sim"
    assert (rs / "config" / "sim.yaml").is_file()
    for rel in ("tracks/README.md", "tracks/thunderhill/LICENSE", "tracks/thunderhill/thunderhill_track.csv",
                "tracks/tumftm/LICENSE", "tracks/tumftm/Monza.csv", "tracks/tumftm/Spa_raceline.csv"):
        assert (rs / rel).is_file(), rel
    npl = _site(install, "nnod_planner") / "nnod_planner"
    assert (npl / "config" / "planner.yaml").is_file()
    for m in ("neural_nod", "mlp_ig", "e2e_bc", "noisy/neural_nod"):
        assert (npl / "models" / m / "model.json").is_file() and (npl / "models" / m / "model.msgpack").is_file(), m


def test_installed_code_runs_from_the_install_space(install, tmp_path):
    sites = os.pathsep.join(str(_site(install, p)) for p in PKGS)
    env = dict(os.environ, PYTHONPATH=sites,
               AMENT_PREFIX_PATH=os.pathsep.join([*(str(install / p) for p in PKGS), sys.prefix]))
    env.pop("NNOD_TRACKS_DIR", None)
    probe = ("import race_sim, nnod_planner, nnod_msgs_py; from race_sim.track import tracks_dir, load_track; "
             "from ament_index_python.packages import get_package_share_directory as share; "
             "print(race_sim.__file__); print(nnod_planner.__file__); print(tracks_dir()); "
             "print(float(load_track('thunderhill').length)); print(share('race_sim'))")
    out = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    rs_file, np_file, tdir, length, share = out.stdout.strip().splitlines()[-5:]
    assert Path(rs_file).is_relative_to(install) and Path(np_file).is_relative_to(install)
    assert Path(tdir) == _site(install, "race_sim") / "race_sim" / "tracks"
    assert 2600 < float(length) < 2750  # Thunderhill
    assert Path(share) == install / "race_sim" / "share" / "race_sim"
    for pkg, exe in (("race_sim", "nnod-sim"), ("nnod_planner", "nnod-race"), ("nnod_msgs_py", "nnod-bag")):
        r = subprocess.run([str(install / pkg / "lib" / pkg / exe), "--help"], cwd=tmp_path, env=env,
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0 and "usage" in r.stdout.lower(), (exe, r.stdout + r.stderr)

"""The real tracks ship with race_sim: found from any cwd with nothing beside the clone, from a
non-editable build of the package, and still overridable by NNOD_TRACKS_DIR or a CSV path."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "src" / "race_sim"
NAMES = ["thunderhill", "Catalunya", "Monza", "Silverstone", "Spa", "Spielberg"]

# Run in a fresh interpreter from an empty cwd: which folder the tracks came from, and one load.
PROBE = ("import race_sim, race_sim.track as t; from pathlib import Path; "
         "print(Path(race_sim.__file__).resolve().parent); print(t.tracks_dir()); "
         "print(','.join(t.known_tracks())); print(float(t.load_track('monza').length))")


def _probe(cwd, **env_extra):
    env = {k: v for k, v in os.environ.items() if k != "NNOD_TRACKS_DIR"}
    env.update(env_extra)
    out = subprocess.run([sys.executable, "-c", PROBE], cwd=cwd, env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    pkg_dir, tdir, names, length = out.stdout.strip().splitlines()[-4:]
    return Path(pkg_dir), Path(tdir), names.split(","), float(length)


def test_tracks_are_package_data_of_race_sim(tmp_path):
    pkg_dir, tdir, names, length = _probe(tmp_path)
    assert tdir == pkg_dir / "tracks", f"tracks read from {tdir}, not from the race_sim package"
    assert names == ["default", *NAMES]
    assert 5700 < length < 5900                       # Monza, ~5.8 km
    # every source keeps its licence, and the README names sources and licences
    for sub in ("thunderhill", "tumftm"):
        assert (tdir / sub / "LICENSE").is_file()
    readme = (tdir / "README.md").read_text()
    for word in ("SafeRoboticsLab/KLGame", "BSD 3-Clause", "TUMFTM/racetrack-database",
                 "LGPL-3.0"):
        assert word in readme


def test_non_editable_build_has_the_tracks(tmp_path):
    """setup.py's package_data carries the tracks into a built (non-editable) package."""
    src = tmp_path / "src"
    shutil.copytree(PKG, src, ignore=shutil.ignore_patterns("*.egg-info", "__pycache__", "build"))
    lib = tmp_path / "lib"
    out = subprocess.run([sys.executable, "setup.py", "-q", "build_py", "--build-lib", str(lib)],
                         cwd=src, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    for rel in ("README.md", "thunderhill/LICENSE", "thunderhill/thunderhill_track.csv",
                "tumftm/LICENSE", "tumftm/Monza.csv", "tumftm/Monza_raceline.csv"):
        assert (lib / "race_sim" / "tracks" / rel).is_file(), rel
    run_dir = tmp_path / "elsewhere"
    run_dir.mkdir()
    pkg_dir, tdir, names, _ = _probe(run_dir, PYTHONPATH=str(lib))
    assert pkg_dir == lib / "race_sim" and tdir == lib / "race_sim" / "tracks"
    assert names == ["default", *NAMES]


def test_env_override_and_plain_path_still_work(tmp_path, packaged_tracks):
    alt = tmp_path / "alt"
    (alt / "tumftm").mkdir(parents=True)
    shutil.copy(packaged_tracks / "tumftm" / "Monza.csv", alt / "tumftm" / "Monza.csv")
    _, tdir, names, _ = _probe(tmp_path, NNOD_TRACKS_DIR=str(alt))
    assert tdir == alt and names == ["default", "Monza"]       # the override replaces the set
    from race_sim.track import load_track
    assert float(load_track(alt / "tumftm" / "Monza.csv").length) > 5000


def test_tests_read_nothing_outside_the_repository(packaged_tracks):
    assert ROOT in packaged_tracks.resolve().parents


@pytest.mark.parametrize("path", ["tests", "src", "Makefile", "benchmarks"])
def test_no_sibling_folder_is_referenced(path):
    """No code, test or build file reads the workplace's sibling folder of tracks (a user's clone
    has none). Its name is assembled here so that this file does not contain it."""
    sib = "".join(("sh", "ared"))
    p = ROOT / path
    files = [p] if p.is_file() else [f for f in p.rglob("*") if f.suffix in (".py", "") and f.is_file()]
    for f in files:
        if f.name == Path(__file__).name:
            continue
        text = f.read_text(errors="replace")
        assert f"{sib}/tracks" not in text and f'"{sib}" / "tracks"' not in text, f

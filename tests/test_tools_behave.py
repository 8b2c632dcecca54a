"""Tools that behave (issue #12): outputs go where the user says or under a run folder, never
over committed files; long runs write partial results as they go and resume from them.

* nnod-endurance, run from a folder that has docs/results/ (as the repository does), leaves
  docs/results/ alone by default and writes its PNG under runs/; a stalled lap says where
  and how it stalled, not just progress_m.
* nnod-eval --no-progress prints a line per batch and writes partial results after each; a run
  killed mid-way resumes from them, and the resumed result equals an uninterrupted run.
"""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

BIN = Path(sys.executable).parent


def test_endurance_default_output_and_stall_report(tmp_path):
    shipped = tmp_path / "docs" / "results" / "endurance_default_game.png"
    shipped.parent.mkdir(parents=True)
    shipped.write_bytes(b"committed figure")
    out = subprocess.run([str(BIN / "nnod-endurance"), "--track", "default", "--method", "game", "--horizon", "5",
                          "--start-speed", "0.5", "--ego-speed", "0", "--stall-time", "0.3", "--max-time", "3",
                          "--json", "summary.json"],
                         cwd=tmp_path / "docs", capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert shipped.read_bytes() == b"committed figure"
    s = json.loads((tmp_path / "docs" / "summary.json").read_text())
    assert Path(s["figure"]).resolve().parent == (tmp_path / "docs")     # beside --json
    assert (tmp_path / "docs" / "endurance_default_game.png").is_file()
    assert s["stalled"] and s["ended"] == "stalled"
    assert len(s["crash_events"]) == s["crashes"] and all(e["kind"] in ("collision", "off_track") for e in s["crash_events"])
    st = s["stall"]
    assert st["speed_mps"] < 1.0 and st["at_s"] >= 0.3 and {"progress_m", "lateral_offset_m", "collided",
                                                            "off_track", "gap_to_rival_m"} <= set(st)
    assert "stalled: ego below 1 m/s" in out.stderr
    # No --json, no --out-dir: a new run folder under the cwd, still nothing in docs/results.
    out = subprocess.run([str(BIN / "nnod-endurance"), "--track", "default", "--method", "game", "--horizon", "5",
                          "--start-speed", "0.5", "--ego-speed", "0", "--stall-time", "0.3", "--max-time", "3"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert shipped.read_bytes() == b"committed figure"
    (png,) = (tmp_path / "runs").glob("endurance_default_game_*/endurance_default_game.png")
    assert [p for p in (tmp_path / "docs" / "results").iterdir()] == [shipped]


EVAL = ["--setting", "id", "--methods", "game", "--trials", "24", "--batch", "2", "--duration", "2",
        "--horizon", "5", "--seed", "3", "--no-progress"]


def _eval(tmp_path, json_name, timeout=900):
    return subprocess.run([str(BIN / "nnod-eval"), *EVAL, "--json", json_name], cwd=tmp_path,
                          capture_output=True, text=True, timeout=timeout)


def test_eval_partial_results_and_resume(tmp_path):
    # Reference: one uninterrupted run.
    ref = _eval(tmp_path, "ref.json")
    assert ref.returncode == 0, ref.stderr[-3000:]
    assert ref.stdout.count("game: batch ") == 12, ref.stdout       # --no-progress: a line per batch
    assert not (tmp_path / "ref.json.partial").exists()
    # A run killed after some batches leaves partial results ...
    partial = tmp_path / "cut.json.partial"
    p = subprocess.Popen([str(BIN / "nnod-eval"), *EVAL, "--json", "cut.json"], cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 600
        n = 0
        while time.monotonic() < deadline and p.poll() is None:
            if partial.exists():
                try:
                    n = len(json.loads(partial.read_text())["methods"]["game"])
                except (ValueError, KeyError):
                    n = 0
                if n >= 2:
                    break
            time.sleep(0.005)
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=10)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert 2 <= n < 12, f"the run was not cut mid-way ({n} batches)"
    assert not (tmp_path / "cut.json").exists()
    done = len(json.loads(partial.read_text())["methods"]["game"])
    # ... and the same command resumes from them.
    res = _eval(tmp_path, "cut.json")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "resuming: game" in res.stdout, res.stdout
    assert res.stdout.count("game: batch ") == 12 - done, res.stdout
    assert not partial.exists()
    a = json.loads((tmp_path / "ref.json").read_text())["methods"]["game"]
    b = json.loads((tmp_path / "cut.json").read_text())["methods"]["game"]
    assert b["timing"]["resumed_trials"] == 2 * done
    assert b["trials"] == a["trials"] and b["metrics"] == a["metrics"]
    # Partial results of another configuration are not silently mixed in.
    partial.write_text(json.dumps({"config": {"trials": 5}, "methods": {}}))
    other = _eval(tmp_path, "cut.json")
    assert other.returncode == 2 and "another configuration" in other.stderr, other.stderr

"""The demo guides (issue #12): at the end of an nnod-race with --record and --rerun (what
`make demo` runs) the launcher prints the bag and .rrd paths, how to replay the bag, and the
one command that opens the rerun view (`rerun <path>.rrd`); both files exist and hold data.
A short lockstep race of real processes over real DDS."""
import subprocess

from rosutil import ros_env, script


def test_race_prints_where_to_look_next(tmp_path):
    (tmp_path / "bags").mkdir()
    out = subprocess.run([script("nnod-race"), "--ego", "game", "--rival", "game", "--duration", "2",
                          "--seed", "0", "--lockstep", "--record", "bags/demo.mcap", "--rerun", "bags/demo.rrd",
                          "--timeout", "500"],
                         cwd=tmp_path, env=ros_env(), capture_output=True, text=True, timeout=600)
    text = out.stdout + out.stderr
    assert out.returncode == 0, text[-4000:]
    tail = text.split("Next:", 1)[1]
    assert "bags/demo.mcap" in tail and "nnod-replay bags/demo.mcap" in tail, tail
    assert "rerun bags/demo.rrd" in tail, tail
    assert "cut short" not in tail
    assert (tmp_path / "bags" / "demo.mcap").stat().st_size > 1000
    assert (tmp_path / "bags" / "demo.rrd").stat().st_size > 1000

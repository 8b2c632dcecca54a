"""Rerun logging: nnod-bag2rerun on a synthetic bag (BagWriter) read back with rerun's own
reader (rerun.chunk.RrdReader): entity paths, row counts, values, sim_time and the blueprint;
the viz core without ROS; nnod-viz live over DDS, saving a file and serving on loopback."""
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr
from rerun.chunk import RrdReader
from sensor_msgs.msg import JointState

from nnod_msgs_py import viz
from nnod_msgs_py import wrappers as W
from nnod_msgs_py.bag import BagWriter

T0 = 2_000_000_000
DT = 50_000_000
TICKS = 20
CARS = ("ego", "rival")
OPTIONS = ("ego/overtake", "ego/block", "rival/overtake", "rival/block")
NOD = ("d/ego/overtake", "b/ego", "lam")
JS = "sensor_msgs/msg/JointState"
HERE = Path(__file__).resolve().parent


def command(script: str, module: str) -> list[str]:
    exe = Path(sys.executable).parent / script
    return [str(exe)] if exe.exists() else [sys.executable, "-m", module]


def state(k):
    x = [[1.0 * k, 0.1 * k, 0.05 * k, 10.0 + k], [1.0 * k + 6, -2.0, 0.0, 9.0]]
    return W.RaceState(T0 + k * DT, CARS, x, [k, k + 6.0], [0.1, -2.0], [k, k + 6.0], [1 if k == 10 else 0, 0])


def write_bag(path):
    with BagWriter(path) as bag:
        for k in range(TICKS):
            t = T0 + k * DT
            bag.write("/clock", "rosgraph_msgs/msg/Clock", W.clock(t), t)
            bag.write("/race/state", JS, state(k).to_msg(), t)
            bag.write("/ego/odom", "nav_msgs/msg/Odometry", W.odometry(t, "ego", state(k).x[0]), t)
            for agent in CARS:
                plan = W.Plan(CARS, np.stack([np.column_stack([np.arange(6.0) + k, np.full(6, i), np.zeros(6),
                                                               np.full(6, 10.0)]) for i in range(2)]))
                bag.write(f"/{agent}/plan", "std_msgs/msg/Float64MultiArray", plan.to_msg(), t + 1000)
                bag.write(f"/{agent}/control", JS, W.Control(t, 0.1 * k, -0.01).to_msg(), t)
            bag.write("/ego/opinion", JS, W.LabelledVector(t, OPTIONS, [0.1 * k, -0.1 * k, 0.0, 0.5]).to_msg(), t)
            bag.write("/ego/cost_weights", JS, W.LabelledVector(t, OPTIONS, [1.0, 2.0, 3.0, 4.0]).to_msg(), t)
            bag.write("/ego/nod_params", JS, W.LabelledVector(t, NOD, [0.5, 0.2, 1.5]).to_msg(), t)
            bag.write("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray",
                      W.PlannerDiagnostics(t, "ego", 3.0 + k, 10, True, False, 0, "neural_nod").to_msg(), t)
            if k in (5, 10):
                ev = W.RaceEvent(t, "overtake" if k == 5 else "collision", CARS, {"k": k})
                bag.write("/race/events", "std_msgs/msg/String", ev.to_msg(), t)
        # one message that breaks its layout: skipped and counted, not fatal
        bad = JointState(name=["ego/x"], position=[1.0])
        bag.write("/race/state", JS, bad, T0 + TICKS * DT)


def read_rrd(path):
    """{entity path: [chunks]} of the first recording, and the reader."""
    reader = RrdReader(path)
    out = {}
    for chunk in reader.stream():
        out.setdefault(chunk.entity_path, []).append(chunk)
    return out, reader


def rows(chunks):
    return sum(c.num_rows for c in chunks if not c.is_static)


def column(chunks, name):
    """All values of one column over the non-static chunks, in sim_time order."""
    pairs = []
    for c in chunks:
        if c.is_static:
            continue
        batch = c.to_record_batch()
        times = batch.column(batch.schema.get_field_index("sim_time")).cast(pa.int64()).to_pylist()
        vals = batch.column(batch.schema.get_field_index(name)).to_pylist()
        pairs += zip(times, vals)
    return sorted(pairs, key=lambda p: p[0])


@pytest.fixture(scope="module")
def converted(tmp_path_factory):
    d = tmp_path_factory.mktemp("viz")
    bag, out = d / "race.mcap", d / "race.rrd"
    write_bag(bag)
    res = subprocess.run([*command("nnod-bag2rerun", "nnod_msgs_py.bag2rerun"), str(bag), str(out),
                          "--track", "default"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return out, res


def test_bag2rerun_entity_paths(converted):
    out, res = converted
    assert "undecodable" in res.stderr and "/race/state: 1" in res.stderr
    entities, reader = read_rrd(out)
    [recording] = reader.recordings()
    assert recording.application_id == viz.APP_ID
    assert len(reader.blueprints()) == 1
    expected = {"/map", "/map/track/left", "/map/track/right", "/map/track/race_line",
                "/map/cars/ego", "/map/cars/rival", "/speed/ego", "/speed/rival", "/events",
                "/solve_ms/ego", "/opinion/ego/ego/overtake", "/opinion/ego/rival/block",
                "/cost_weights/ego/ego/block", "/nod_params/ego/d/ego/overtake", "/nod_params/ego/lam",
                "/control/ego/accel", "/control/rival/steer"}
    expected |= {f"/map/plans/{a}/{c}" for a in CARS for c in CARS}
    assert expected <= set(entities), sorted(expected - set(entities))
    assert not any(p.startswith("/map/cars/") and p.count("/") > 3 for p in entities)
    for path in ("/map/track/left", "/map/track/race_line"):  # static, no timeline
        assert all(c.is_static for c in entities[path])
    assert all(c.timeline_names == ["sim_time"] for p in expected if p != "/map" and not p.startswith("/map/track")
               for c in entities[p] if not c.is_static), "no wall-clock timelines offline"


def test_bag2rerun_rows_and_values(converted):
    entities, _ = read_rrd(converted[0])
    for path in ("/map/cars/ego", "/speed/rival", "/opinion/ego/ego/block", "/map/plans/rival/ego",
                 "/nod_params/ego/lam", "/control/ego/accel", "/solve_ms/ego"):
        assert rows(entities[path]) == TICKS, path
    assert rows(entities["/events"]) == 2
    speed = column(entities["/speed/ego"], "Scalars:scalars")
    assert [t for t, _ in speed] == [T0 + k * DT for k in range(TICKS)]  # sim_time = header stamps, ns
    assert [v[0] for _, v in speed] == [10.0 + k for k in range(TICKS)]
    opinion = column(entities["/opinion/ego/ego/overtake"], "Scalars:scalars")
    assert np.allclose([v[0] for _, v in opinion], [0.1 * k for k in range(TICKS)])
    plan_times = [t for t, _ in column(entities["/map/plans/ego/rival"], "LineStrips2D:strips")]
    assert plan_times == [T0 + k * DT + 1000 for k in range(TICKS)]  # plans on their log time
    events = [v[0] for _, v in column(entities["/events"], "TextLog:text")]
    assert events[0].startswith("overtake ego,rival") and events[1].startswith("collision")
    strips = column(entities["/map/cars/ego"], "LineStrips2D:strips")
    first = np.array(strips[0][1][0])
    assert first.shape == (5, 2) and np.allclose(first[0], first[-1])  # closed rectangle
    assert np.allclose(first[:4], np.asarray(viz.footprint_xy(state(0).x[0]))[:4])


def test_footprint_matches_vehicle_model():
    from race_sim.vehicle import VehicleParams, footprint
    q = np.array([[1.0, 2.0, 0.3, 5.0], [-4.0, 0.5, -2.5, 0.0]])
    p = VehicleParams()
    assert (viz.CAR_LENGTH, viz.CAR_WIDTH) == (p.length, p.width)
    assert np.allclose(viz.footprint_xy(q)[:, :4], np.asarray(footprint(q, p)))


def test_log_message_dispatch(tmp_path):
    rec = viz.make_recording(wall_timelines=False)
    rec.set_sinks(rr.FileSink(str(tmp_path / "d.rrd")), default_blueprint=viz.default_blueprint(["ego"]))
    v = viz.RaceViz(rec)
    assert not v.log_message("/clock", W.clock(T0), T0)
    assert not v.log_message("/ego/odom", W.odometry(T0, "ego", [0, 0, 0, 1]), T0)
    assert not v.log_message("/not/ours", W.clock(T0), T0)
    assert v.log_message("/race/state", state(0).to_msg(), T0)
    assert not v.log_message("/race/state", JointState(name=["a"], position=[1.0]), T0)
    assert v.errors == {"/race/state": 1} and "/race/state" in v.error_summary()
    rec.disconnect()
    entities, _ = read_rrd(tmp_path / "d.rrd")
    assert {"/map/cars/ego", "/speed/ego"} <= set(entities)


def test_cli_help():
    for script, module in (("nnod-viz", "nnod_msgs_py.viz_node"), ("nnod-bag2rerun", "nnod_msgs_py.bag2rerun")):
        res = subprocess.run([*command(script, module), "--help"], capture_output=True, text=True, timeout=30)
        assert res.returncode == 0 and "usage:" in res.stdout
    res = subprocess.run([*command("nnod-bag2rerun", "nnod_msgs_py.bag2rerun"), "/no/such.mcap", "/tmp/x.rrd"],
                         capture_output=True, text=True, timeout=30)
    assert res.returncode == 1 and "no such bag file" in res.stderr


def _listening(port: int) -> set[str]:
    """Local IPv4 addresses listening on ``port`` (from /proc/net/tcp)."""
    found = set()
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, state_ = line.split()[1], line.split()[3]
        addr, p = local.split(":")
        if int(p, 16) == port and state_ == "0A":
            found.add(".".join(str(int(addr[i:i + 2], 16)) for i in (6, 4, 2, 0)))
    return found


def test_live_viz_saves_and_serves_on_loopback(tmp_path):
    # Linux only (as the project): the bound addresses are read from /proc/net/tcp.
    out = tmp_path / "live.rrd"
    env = dict(os.environ)
    log = open(tmp_path / "viz.log", "w")
    vz = subprocess.Popen([*command("nnod-viz", "nnod_msgs_py.viz_node"), "--save", str(out), "--serve",
                           "--port", "0", "--ros-args", "-p", "use_sim_time:=true"],
                          env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    pub = None
    try:
        pub = subprocess.run([sys.executable, str(HERE / "ros_publisher_helper.py"), "--ticks", "25"],
                             env=env, capture_output=True, text=True, timeout=60)
        assert pub.returncode == 0, pub.stderr
        text = (tmp_path / "viz.log").read_text()
        port = int(re.search(r"rerun\+http://127\.0\.0\.1:(\d+)/proxy", text).group(1))
        assert _listening(port) == {"127.0.0.1"}
        vz.send_signal(signal.SIGTERM)
        assert vz.wait(timeout=15) == 0
    finally:
        if vz.poll() is None:
            os.killpg(vz.pid, signal.SIGKILL)
            vz.wait(timeout=10)
        log.close()
    text = (tmp_path / "viz.log").read_text()
    assert "nnod-viz:" in text.splitlines()[-1], text
    entities, reader = read_rrd(out)
    assert len(reader.blueprints()) == 1
    assert rows(entities["/map/cars/ego"]) == 25 and rows(entities["/control/ego/accel"]) == 25

"""ROS loop benchmark: state published -> control received, across processes, in real time.

Runs `nnod-race` (sim, ego and rival game planners; real-time mode, `--rate-factor` times wall
clock) and, in this process, a listener on /race/state and /<car>/control. The loop latency
of a cycle is the time between receiving the state of stamp k and receiving the control that
answers stamp k (both on this process's monotonic clock, so it includes both DDS hops and the
solve). The planners' own solve time of each answered stamp (`solve_ms` on /diagnostics) splits
it into the solve and the rest (`ros_overhead_ms`: DDS hops, message handling, the executor).
Also each node's CPU share (psutil, CPU seconds / wall seconds) and the planners' deadline
misses. Merges `ros_loop_ms`, `ros_solve_ms`, `ros_overhead_ms`, `deadline_misses`, `cpu_share`
into docs/benchmarks.json.
Usage: python benchmarks/bench_ros.py [--cycles 3000] [--rate-factor 2]
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import re
import subprocess
import sys
import tempfile
import threading
import time

from common import merge_json, write_section

ROOT = pathlib.Path(__file__).resolve().parents[1]
BIN = pathlib.Path(sys.executable).parent


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cycles", type=int, default=3000, help="control cycles (10 Hz of sim time)")
    ap.add_argument("--rate-factor", type=float, default=2.0, help="sim time per wall time")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks.json"))
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)

    import numpy as np
    import psutil
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    from nnod_msgs_py.topics import qos_profile

    rclpy.init()
    node = Node("bench_ros_listener")
    t_state, t_ctrl = {}, {"ego": {}, "rival": {}}
    stamp = lambda m: m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
    q = qos_profile("race_state")
    q.depth = 1000
    node.create_subscription(JointState, "/race/state", lambda m: t_state.setdefault(stamp(m), time.monotonic()), q)
    for car in t_ctrl:
        node.create_subscription(JointState, f"/{car}/control",
                                 lambda m, c=car: t_ctrl[c].setdefault(stamp(m), time.monotonic()), q)
    solve = {car: {} for car in t_ctrl}  # stamp -> solve_ms of that planner

    def on_diag(m):
        for st in m.status:
            kv = {k.key: k.value for k in st.values}
            if st.hardware_id in solve and "solve_ms" in kv:
                solve[st.hardware_id][stamp(m)] = float(kv["solve_ms"])

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, q)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            try:
                ex.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shut down under us
                return

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()

    work = tempfile.mkdtemp(prefix="bench_ros_")
    params = pathlib.Path(work) / "bench.yaml"
    params.write_text(f"/**:\n  ros__parameters:\n    rate_factor: {args.rate_factor}\n")
    duration = args.cycles / 10.0
    cmd = [str(BIN / "nnod-race"), "--ego", "game", "--rival", "game", "--duration", str(duration),
           "--seed", "0", "--params", str(params), "--work-dir", work]
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    cpu = {}

    def sample():
        try:
            for ch in psutil.Process(proc.pid).children(recursive=True):
                try:
                    line = " ".join(ch.cmdline())
                    name = next((n for n in ("sim_node", "ego_planner", "rival_planner") if n in line), None)
                    if name:
                        ct = ch.cpu_times()
                        cpu[name] = (ct.user + ct.system, ch.create_time())
                except psutil.Error:
                    pass
        except psutil.Error:
            pass

    while proc.poll() is None:
        sample()
        time.sleep(2.0)
    out = proc.stdout.read()
    wall = time.monotonic() - t0
    stop.set()
    spinner.join(timeout=2.0)
    node.destroy_node()
    rclpy.shutdown()
    if proc.returncode != 0:
        sys.exit(f"nnod-race failed ({proc.returncode}):\n{out[-3000:]}")
    pairs = [(c, k) for c in t_ctrl for k in t_ctrl[c] if k in t_state and k > 0]
    lat = np.asarray([1e3 * (t_ctrl[c][k] - t_state[k]) for c, k in pairs])
    sv = np.asarray([solve[c].get(k, np.nan) for c, k in pairs])
    seen = np.isfinite(sv)
    stats = lambda v: {"median": round(float(np.median(v)), 3), "p99": round(float(np.percentile(v, 99)), 3)}
    misses = sum(int(m) for m in re.findall(r"(\d+) deadline misses", out))
    now = time.time()
    share = {n: round(c / max(now - start, 1e-9), 3) for n, (c, start) in cpu.items()}
    res = {"ros_loop_ms": {"median": round(float(np.median(lat)), 3), "p99": round(float(np.percentile(lat, 99)), 3),
                           "max": round(float(lat.max()), 3), "cycles": int(lat.size)},
           "ros_solve_ms": {**stats(sv[seen]), "cycles": int(seen.sum())} if seen.any() else None,
           "ros_overhead_ms": stats((lat - sv)[seen]) if seen.any() else None,
           "deadline_misses": misses, "cpu_share": share,
           "ros_bench": {"rate_factor": args.rate_factor, "sim_s": duration, "wall_s": round(wall, 1),
                         "policies": "game vs game, horizon 21"}}
    res["ros_bench"]["date"] = time.strftime("%Y-%m-%d")
    merge_json(res, args.out)
    write_section("ros", ros_section(res))
    print(json.dumps(res, indent=2))


def ros_section(res: dict) -> str:
    r, b = res["ros_loop_ms"], res["ros_bench"]
    share = ", ".join(f"{k} {v}" for k, v in res["cpu_share"].items())
    sv, ov = res.get("ros_solve_ms"), res.get("ros_overhead_ms")
    split = "" if not sv else (f"| of it, the planner's solve (median / p99) | {sv['median']} / {sv['p99']} | |\n"
                               f"| of it, the rest: DDS, messages, executor (median / p99) | {ov['median']} / {ov['p99']} | |\n")
    return (f"## ROS loop (`benchmarks/bench_ros.py`, {b.get('date', '')})\n\n"
            f"`nnod-race` in real time x{b['rate_factor']} ({b['policies']}), {r['cycles']} control cycles: "
            "from receiving the state of a tick to receiving the control that answers it, across "
            "processes over DDS (includes the solve).\n\n"
            "| figure | value | target |\n|---|---|---|\n"
            f"| ros_loop_ms median / p99 / max | {r['median']} / {r['p99']} / {r['max']} | p99 <= 25 |\n"
            + split +
            f"| deadline misses | {res['deadline_misses']} | 0 |\n"
            f"| CPU share (CPU s / wall s) | {share} | |")


if __name__ == "__main__":
    main()

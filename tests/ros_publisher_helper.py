"""Test helper (run as a script): publish /clock, /race/state and /ego/control for N ticks.

    python tests/ros_publisher_helper.py --ticks N [--rate HZ] [--dt S] [--wait-subs K]
                                         [--progress FILE]

Tick k has sim time T0 + k * dt; each tick publishes /clock first, then /race/state (two cars
whose values are a function of k) and /ego/control, all with registry QoS and stamps. Before
the first tick it waits (up to 20 s) until every publisher has K matched subscriptions.
After each tick it writes "k stamp_ns" to the progress file (overwritten, flushed).
Exits 0 after the last tick (plus a short linger so reliable delivery completes).
"""
import argparse
import os
import sys
import time

T0 = 5_000_000_000  # sim time of tick 0 [ns]
CARS = ("ego", "rival")


def state(k: int, stamp_ns: int):
    from nnod_msgs_py.wrappers import RaceState
    x = [[0.5 * k, 0.01 * k, 0.1, 10.0 + 0.01 * k], [0.5 * k + 8.0, -1.0, -0.1, 9.0]]
    return RaceState(stamp_ns, CARS, x, [0.5 * k, 0.5 * k + 8.0], [0.2, -0.3],
                     [0.5 * k, 0.5 * k + 8.0], [0, 1 if k % 7 == 0 else 0])


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--ticks", type=int, required=True)
    p.add_argument("--rate", type=float, default=50.0, help="ticks per wall second")
    p.add_argument("--dt", type=float, default=None, help="sim seconds per tick (default 1/rate)")
    p.add_argument("--wait-subs", type=int, default=1)
    p.add_argument("--progress", default=None)
    a = p.parse_args()
    dt_ns = int(round((a.dt if a.dt is not None else 1.0 / a.rate) * 1e9))

    import rclpy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from nnod_msgs_py.topics import qos_profile, topic_name
    from nnod_msgs_py.wrappers import Control, clock

    rclpy.init()
    node = rclpy.create_node("test_publisher")
    pubs = {"clock": node.create_publisher(Clock, topic_name("clock"), qos_profile("clock")),
            "state": node.create_publisher(JointState, topic_name("race_state"), qos_profile("race_state")),
            "control": node.create_publisher(JointState, topic_name("control", "ego"), qos_profile("control"))}
    deadline = time.monotonic() + 20.0
    while any(p.get_subscription_count() < a.wait_subs for p in pubs.values()):
        if time.monotonic() > deadline:
            print("publisher: no subscribers", file=sys.stderr)
            return 1
        rclpy.spin_once(node, timeout_sec=0.05)
    t_start = time.monotonic()
    for k in range(a.ticks):
        target = t_start + k / a.rate
        while (now := time.monotonic()) < target:
            time.sleep(min(target - now, 0.005))
        stamp = T0 + k * dt_ns
        pubs["clock"].publish(clock(stamp))
        pubs["state"].publish(state(k, stamp).to_msg())
        pubs["control"].publish(Control(stamp, 0.1 * k, -0.001 * k).to_msg())
        if a.progress:
            tmp = a.progress + ".tmp"
            with open(tmp, "w") as f:
                f.write(f"{k} {stamp}\n")
            os.replace(tmp, a.progress)
    time.sleep(0.3)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

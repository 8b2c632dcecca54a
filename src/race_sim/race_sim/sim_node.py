"""nnod-sim: the race simulator as a ROS 2 node, a thin adapter around race_sim's pure-JAX core.

The node owns the sim clock, translates messages and schedules ticks; it knows nothing of
planning, and the race logic is ROS-free: the jitted step and start poses (`race_sim.sim_core`:
`race.drive`, the runner's step, with braking cars on the minimal-risk control), the tick
schedule and control verdicts (`race_sim.lockstep`), events, laps and respawns
(`race_sim.bookkeeping`, `race.respawn_passed`). Every other node runs with use_sim_time.

Publishes
  /clock                 rosgraph_msgs/Clock            every sim tick
  /race/state            sensor_msgs/JointState         every sim tick, all cars at once
  /<car>/odom            nav_msgs/Odometry              every sim tick
  /race/events           std_msgs/String (JSON)         collision, off_track, overtake, lap,
                                                        respawn, stale_control (edges only)
  /diagnostics           diagnostic_msgs/DiagnosticArray  status "nnod_sim": ticks, rejected
                                                        controls (total and per car), stale
                                                        events, real-time factor
Subscribes
  /<car>/control         sensor_msgs/JointState         (accel, steer); stamp = answered state
Service
  /race/reset            std_srvs/Trigger               all cars back to the start poses

Timing. Tick k has stamp k / sim_hz s; control ticks are the stamps on the 10 Hz grid. Each
car's latest valid control is held (zero-order hold) until the next one; a car whose control
is older than `control_timeout` (sim s), or which never sent one, brakes with the
minimal-risk control and is flagged (status bit 4, one stale_control event per episode).
  real time (lockstep false): one tick per 1 / (sim_hz rate_factor) wall s.
  lockstep: at every control tick the sim waits until every active car has sent a control
    stamped with that tick's state stamp, then steps; while waiting it re-sends the state
    every `republish_period` wall s. A car silent for `lockstep_timeout` wall s brakes for
    that tick and stops being waited for, until it answers a tick again. With the same seed
    and deterministic planners a lockstep run is bit-identical.
  Both modes first hold t = 0 until every car has sent its first control (planners compile),
  at most `startup_timeout` wall s.
Malformed controls (wrong names or length, non-finite values, stamps from the future) are
rejected and the previous control is kept. Every control message is accounted for on
/diagnostics, per car (`controls.<car>.<key>`) and in total (`controls.<key>`): received,
accepted, rejected and rejected.<reason> (bad_layout, non_finite, future_stamp, unreadable),
dropped.out_of_order (older than the held one), superseded (accepted, then replaced before
any tick used it), repeated (the same stamp again), and lost: messages DDS never delivered,
from gaps in the publishers' sequence numbers (exact with one publisher per control topic;
a loss is counted when the next message from that publisher arrives).
The subscriptions are deep and drained every loop, so a flood is counted rather than lost.
Each reason is logged the first time it occurs in an episode, later every 100th.

Parameters (defaults in race_sim/config/sim.yaml): track, cars, sim_hz, lockstep,
rate_factor, control_timeout, startup_timeout, lockstep_timeout, republish_period, seed
(>= 0 random start via runner.random_start, < 0 the fixed grid.s_ego/gap/offset/speed),
initial_state (optional, N*4 floats x, y, psi, v per car: overrides seed and grid),
respawn_rival_ahead, respawn_pass, respawn_gap, respawn_speed, duration (sim s, 0 = forever; at the end a
summary is logged, written to summary_file and the node exits 0), diagnostics_period, float32.
"""
from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from nnod_msgs_py.node_params import (declare_params, overrides_from, run_ros_node, split_cli, with_overrides,
                                      yaml_defaults)
from nnod_msgs_py.topics import qos_profile, service_name, topic_name
from nnod_msgs_py.wrappers import CarStatus, Control, MessageError, RaceEvent, RaceState, clock, odometry, stamp_from_ns

from . import bookkeeping as bk
from . import lockstep as ls
from .jax_setup import configure_jax
from .timing import CONTROL_HZ

CONFIG = Path(__file__).resolve().parent / "config" / "sim.yaml"
NODE_NAME = "nnod_sim"
CONTROL_QUEUE = 1000  # depth of the control subscriptions (keep_last): a flood is queued, not lost
DRAIN_MAX = 2000  # callbacks taken per loop iteration at most
CLI_PARAMS = {"track": "track", "duration": "duration", "seed": "seed", "lockstep": "lockstep"}  # option -> parameter


class SimNode:
    """Holds the rclpy node; `run()` is the main loop (spin_once, then the lockstep / real-time
    schedule of race_sim.lockstep); the race itself is race_sim.sim_core and .bookkeeping."""

    def __init__(self):
        self.node = Node(NODE_NAME)
        n = self.node
        p = declare_params(n, yaml_defaults(CONFIG))
        q_init = n.declare_parameter("initial_state", Parameter.Type.DOUBLE_ARRAY).value  # None: seed/grid
        if n.get_parameter("use_sim_time").value:
            n.get_logger().warn("use_sim_time ignored: the sim owns /clock")
            n.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, False)])
        self.p = p
        ls.check_params(p)

        configure_jax(bool(p["float32"]))
        import jax  # after configure_jax: the precision is set before any JAX array is made
        import jax.numpy as jnp

        from . import track as trk
        from .sim_core import make_core, start_poses

        self.jax, self.jnp = jax, jnp
        self.cars = tuple(p["cars"])
        N = len(self.cars)
        self.sim_hz = int(p["sim_hz"])
        self.sub_steps = self.sim_hz // CONTROL_HZ
        self.track = trk.load_track(p["track"])
        self.length = float(self.track.length)
        self.q0 = start_poses(self.track, N, int(p["seed"]),
                              tuple(p[f"grid.{k}"] for k in ("s_ego", "gap", "offset", "speed")), q_init)
        self.core = make_core(self.sim_hz)

        # Compile before the first tick (the persistent cache makes this fast the second time).
        t0 = time.perf_counter()
        st = jax.device_get(self.core.init(self.track, self.q0))
        for _ in range(2):  # numpy states in, as in the loop: one signature
            st = jax.device_get(self.core.step(self.track, st, jnp.zeros((N, 2)), jnp.zeros(N, bool), jnp.zeros(N, bool))[0])
        self.core.respawn(self.track, st, 1e9, 0.0, -1.0)[0].q.block_until_ready()
        n.get_logger().info(f"core compiled in {time.perf_counter() - t0:.2f} s")

        self.k = 0  # tick count; stamp = k * 1e9 // sim_hz
        self.ledger = ls.ControlLedger(N)  # control accounting (module docstring)
        self._setup_ros()
        self._reset_race(initial=True)
        self.ctrl = [None] * N  # latest valid Control per car
        self.active = [True] * N  # lockstep: waited for
        self.stale = [False] * N
        self.n_controls = 0
        self.stale_events = 0
        self.finished = False
        self.wall_start = None

    # -- setup
    def _setup_ros(self):
        n = self.node
        self.pub_clock = n.create_publisher(Clock, topic_name("clock"), qos_profile("clock"))
        self.pub_state = n.create_publisher(JointState, topic_name("race_state"), qos_profile("race_state"))
        self.pub_events = n.create_publisher(String, topic_name("events"), qos_profile("events"))
        self.pub_diag = n.create_publisher(DiagnosticArray, topic_name("diagnostics"), qos_profile("diagnostics"))
        self.pub_odom = [n.create_publisher(Odometry, topic_name("odom", c), qos_profile("odom"))
                         for c in self.cars]
        deep = qos_profile("control")
        deep.depth = max(deep.depth, CONTROL_QUEUE)  # a flood is queued and counted, not overwritten
        self.subs = [n.create_subscription(JointState, topic_name("control", c),
                                           functools.partial(self._on_control, i), deep)
                     for i, c in enumerate(self.cars)]
        self.srv_reset = n.create_service(Trigger, service_name("reset"), self._on_reset)
        self.reset_pending = False

    def _reset_race(self, initial=False):
        N = len(self.cars)
        self.state = self.jax.device_get(self.core.init(self.track, self.q0))
        self.first = self.state
        self.respawned = [not initial] * N
        self.e = np.asarray(self.core.lateral(self.track, self.state.q))
        self.tally = bk.new_tally(N, self.stamp_ns())
        self.ledger.new_episode()

    # -- time
    def stamp_ns(self, k=None) -> int:
        return ls.stamp_ns(self.k if k is None else k, self.sim_hz)

    def on_grid(self, k=None) -> bool:
        return (self.k if k is None else k) % self.sub_steps == 0

    # -- callbacks
    def _on_control(self, i, msg, info):
        car = self.cars[i]
        self.n_controls += 1
        seq = (info or {}).get("publication_sequence_number") if isinstance(info, dict) else None
        self.ledger.received(i, seq)
        try:
            c = Control.from_msg(msg, topic=f"/{car}/control")
            if c.stamp_ns > self.stamp_ns():
                raise ValueError(f"stamp {c.stamp_ns} ns is ahead of sim time {self.stamp_ns()} ns")
            reason = None
        except MessageError as exc:
            reason, err = ("non_finite" if "finite" in str(exc) else "bad_layout"), exc
        except ValueError as exc:
            reason, err = "future_stamp", exc
        except Exception as exc:  # noqa: BLE001 - anything odd: never crash
            reason, err = "unreadable", exc
        if reason is not None:
            r = self.ledger.reject(i, reason)
            if r is not None:
                self.node.get_logger().warn(f"rejected control from {car} ({reason}, #{r} of this kind, "
                                            f"{self.ledger.rejected[i]} in all): {err}")
            return
        held = self.ctrl[i]
        verdict, log = self.ledger.accept(i, None if held is None else held.stamp_ns, c.stamp_ns)
        if verdict == "out_of_order":
            if log:
                self.node.get_logger().warn(f"dropped control from {car} (out_of_order): stamp {c.stamp_ns} ns "
                                            f"is older than the held {held.stamp_ns} ns")
            return  # keep the newer one
        self.ctrl[i] = c
        if c.stamp_ns == self.grid_stamp() and not self.active[i]:
            self.active[i] = True
            self.node.get_logger().info(f"{car} answers again; waiting for it in lockstep")

    def _on_reset(self, request, response):
        self.reset_pending = True
        response.success = True
        response.message = "reset at the next tick"
        return response

    def grid_stamp(self) -> int:
        """Stamp of the current control tick (the last one at or before now)."""
        return self.stamp_ns(ls.grid_tick(self.k, self.sub_steps))

    # -- publishing
    def publish_state(self):
        st = self.state
        ts = self.stamp_ns()
        status = np.zeros(len(self.cars), np.int64)
        status |= np.where(np.asarray(st.collided), int(CarStatus.COLLIDED), 0)
        status |= np.where(np.asarray(st.off_track), int(CarStatus.OFF_TRACK), 0)
        status |= np.where(self.stale, int(CarStatus.STALE_CONTROL), 0)
        status |= np.where(self.respawned, int(CarStatus.RESPAWNED), 0)
        q = np.asarray(st.q, np.float64)
        msg = RaceState(ts, self.cars, q, np.asarray(st.s), self.e, np.asarray(st.progress), status).to_msg()
        self.pub_clock.publish(clock(ts))
        self.pub_state.publish(msg)
        for i, c in enumerate(self.cars):
            self.pub_odom[i].publish(odometry(ts, c, q[i]))
        self.last_publish = time.monotonic()

    def event(self, type_, cars=(), **detail):
        try:
            self.pub_events.publish(RaceEvent(self.stamp_ns(), type_, tuple(cars), detail).to_msg())
        except Exception as exc:  # a bad detail must not stop the race
            self.node.get_logger().error(f"cannot publish {type_} event: {exc}")

    def publish_diagnostics(self):
        wall = time.monotonic() - self.wall_start if self.wall_start else 0.0
        kv = ls.diagnostic_values(self.k, self.stamp_ns() / 1e9, wall, self.cars, self.ledger.rejected,
                                  self.ledger.counts, self.stale_events, self.stale, bool(self.p["lockstep"]))
        ok = not any(self.ledger.rejected) and not any(self.stale)
        st = DiagnosticStatus(level=DiagnosticStatus.OK if ok else DiagnosticStatus.WARN, name=NODE_NAME,
                              message="ok" if ok else "rejected or stale controls", hardware_id="sim",
                              values=[KeyValue(key=k, value=str(v)) for k, v in kv])
        msg = DiagnosticArray(status=[st])
        msg.header.stamp = stamp_from_ns(self.stamp_ns())
        self.pub_diag.publish(msg)

    # -- one tick
    def tick(self):
        N = len(self.cars)
        now = self.stamp_ns()
        u = np.zeros((N, 2))
        brake = np.zeros(N, bool)
        reverse = np.zeros(N, bool)
        timeout_ns = int(round(float(self.p["control_timeout"]) * 1e9))
        for i, c in enumerate(self.ctrl):
            reason = ls.stale_reason(None if c is None else c.stamp_ns, now, self.grid_stamp(),
                                     bool(self.p["lockstep"]), timeout_ns)
            if reason is None:
                u[i] = (c.a, c.delta)
                reverse[i] = c.reverse
                self.ledger.used(i)
            else:
                brake[i] = True
                if not self.stale[i]:
                    self.stale_events += 1
                    self.node.get_logger().warn(f"{self.cars[i]}: stale control ({reason}); braking")
                    self.event("stale_control", [self.cars[i]], reason=reason,
                               last_stamp_ns=None if c is None else c.stamp_ns)
            if self.stale[i] and not brake[i]:
                self.node.get_logger().info(f"{self.cars[i]}: control fresh again")
            self.stale[i] = bool(brake[i])
        prev = self.state
        out = self.core.step(self.track, prev, self.jnp.asarray(u), self.jnp.asarray(brake), self.jnp.asarray(reverse))
        self.state, ev, e, _ = self.jax.device_get(out)  # numpy from here on
        self.k += 1
        self.respawned = [False] * N
        if self.reset_pending:
            self.reset_pending = False
            self._reset_race()
            self.event("respawn", self.cars, reason="reset")
            self.node.get_logger().info("race reset to the start poses")
        else:
            self.e = np.asarray(e)
            self._bookkeep(prev, ev)
        self.publish_state()
        if ls.diagnostics_due(self.k, self.sub_steps, float(self.p["diagnostics_period"])):
            self.publish_diagnostics()

    def _bookkeep(self, prev, ev):
        """Events of the step from prev (race_sim.bookkeeping), then the respawn rule."""
        self.tally, events = bk.after_step(self.tally, self.cars, prev.progress, self.state, ev, self.e,
                                           self.stamp_ns(self.k - 1), self.stamp_ns(), self.length, self.sim_hz)
        if self.p["respawn_rival_ahead"]:
            gap = float(self.p["respawn_gap"])
            target = float(self.state.position[0]) + gap
            state, moved = self.jax.device_get(self.core.respawn(
                self.track, self.state, float(self.p["respawn_pass"]), gap, float(self.p["respawn_speed"])))
            self.tally, more = bk.after_respawn(self.tally, self.cars, moved, target, gap)
            events += more
            for j in np.nonzero(moved)[0]:
                self.respawned[j] = True
            if moved.any():
                self.state = state
                self.e = np.asarray(self.core.lateral(self.track, self.state.q))
        for type_, cars, detail in events:
            self.event(type_, cars, **detail)

    # -- summary
    def summary(self) -> dict:
        wall = time.monotonic() - self.wall_start if self.wall_start else 0.0
        return bk.race_summary(self.jax.device_get(self.core.outcome(self.first, self.state)), self.tally,
                               self.state.progress, self.cars, str(self.p["track"]), int(self.p["seed"]),
                               bool(self.p["lockstep"]), self.k, self.stamp_ns() / 1e9, wall,
                               self.ledger.rejected, self.stale_events)

    def write_summary(self, interrupted=False) -> dict:
        """Print the summary (one SUMMARY line) and write summary_file if set."""
        s = self.summary()
        s["interrupted"] = interrupted
        print("SUMMARY " + json.dumps(s, separators=(",", ":")), flush=True)
        if self.p["summary_file"]:
            Path(self.p["summary_file"]).write_text(json.dumps(s, indent=1) + "\n")
        return s

    def finish(self):
        s = self.write_summary()
        self.event("summary", self.cars, **{k: v for k, v in s.items() if k != "cars"})
        self.publish_diagnostics()
        self.finished = True

    # -- main loop
    def _spin(self, ex, wait):
        """One wait for callbacks, then every control that is waiting (not one per loop)."""
        ex.spin_once(timeout_sec=wait)
        for _ in range(DRAIN_MAX):
            before = self.n_controls
            ex.spin_once(timeout_sec=0.0)
            if self.n_controls == before:
                break

    def _republish_if_due(self, now):
        if now - self.last_publish > float(self.p["republish_period"]):
            self.publish_state()

    def run(self):
        ex = SingleThreadedExecutor(context=self.node.context)
        ex.add_node(self.node)
        p = self.p
        log = self.node.get_logger()
        end_k = ls.end_tick(float(p["duration"]), self.sim_hz)
        lockstep = bool(p["lockstep"])
        rf = float(p["rate_factor"])
        period = 1.0 / (self.sim_hz * rf) if rf > 0 else 0.0
        self.publish_state()
        log.info(f"{'lockstep' if lockstep else 'real time'} race on {p['track']!r} with {list(self.cars)}, "
                 f"waiting up to {p['startup_timeout']} s for the first controls")
        started = False
        wait_start = time.monotonic()  # start of the current wait for controls
        next_wall = None
        while rclpy.ok() and not self.finished:
            self._spin(ex, 0.01 if lockstep or not started else min(0.01, max(0.0, next_wall - time.monotonic())))
            now = time.monotonic()
            fresh = [c is not None and c.stamp_ns == self.grid_stamp() for c in self.ctrl]
            if not started:
                started, missing = ls.startup_gate(fresh, now - wait_start, float(p["startup_timeout"]))
                if not started:
                    self._republish_if_due(now)
                    continue
                if missing:
                    log.warn(f"startup_timeout: no first control from {[self.cars[i] for i in missing]}; they brake")
                    self.active = fresh[:]
                self.wall_start = next_wall = now
                log.info(f"race started after {now - wait_start:.1f} s")
                continue
            if end_k is not None and self.k >= end_k:
                self.finish()
                break
            if lockstep:
                step, dropped = ls.lockstep_gate(self.on_grid(), fresh, self.active, now - wait_start,
                                                 float(p["lockstep_timeout"]))
                if not step:
                    self._republish_if_due(now)
                    continue
                if dropped:
                    for i in dropped:
                        self.active[i] = False
                    log.warn(f"lockstep_timeout: no control from {[self.cars[i] for i in dropped]} "
                             f"for t = {self.grid_stamp() / 1e9:.1f} s; not waiting for them")
                self.tick()
                wait_start = time.monotonic()
            else:
                step, next_wall = ls.pace(now, next_wall, period)
                if step:
                    self.tick()
        # Let the last messages go out (events are transient-local for late readers).
        t_end = time.monotonic() + 0.3
        while rclpy.ok() and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
        ex.remove_node(self.node)

    def interrupted(self):
        """Ctrl-C: the summary so far, if the race had started and not finished."""
        if self.wall_start is not None and not self.finished:
            self.write_summary(interrupted=True)

    def close(self):
        self.node.destroy_node()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="nnod-sim", description=__doc__.split("\n\n")[0],
        epilog="Other arguments go to ROS (e.g. --ros-args --params-file F.yaml -p sim_hz:=20). "
               f"Defaults: {CONFIG}",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--params", help="parameter YAML file (keys /** or /nnod_sim)")
    parser.add_argument("--track", help="track name or CSV path")
    parser.add_argument("--duration", type=float, help="sim seconds, 0 = forever")
    parser.add_argument("--seed", type=int, help="random start seed (< 0: fixed grid)")
    parser.add_argument("--lockstep", action="store_true", default=None, help="lockstep mode")
    return parser


def main(argv: list[str] | None = None) -> int:
    ns, ros = split_cli(build_parser(), argv)
    return run_ros_node("nnod-sim", with_overrides(ros, ns.params, overrides_from(ns, CLI_PARAMS)), CONFIG, SimNode)


if __name__ == "__main__":
    sys.exit(main())

"""nnod-sim: the race simulator as a ROS 2 node, a thin adapter around race_sim's pure-JAX core.

The node owns the sim clock and steps the joint bicycle model (`race.race_step`, one jitted
step) of every car; it knows nothing of planning. Every other node runs with use_sim_time.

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
import math
import sys
import time
from pathlib import Path

from nnod_msgs_py.node_params import (declare_params, overrides_from, ros_args_with_defaults, split_cli, with_overrides,
                                      yaml_defaults)

from .jax_setup import configure_jax
from .timing import CONTROL_HZ

CONTROL_PERIOD_NS = 10**9 // CONTROL_HZ
CONFIG = Path(__file__).resolve().parent / "config" / "sim.yaml"
NODE_NAME = "nnod_sim"
CONTROL_QUEUE = 1000  # depth of the control subscriptions (keep_last): a flood is queued, not lost
LOST_GAP_MAX = 10**6  # a larger jump in publication sequence numbers is another publisher
DRAIN_MAX = 2000  # callbacks taken per loop iteration at most


# ------------------------------------------------------------------ the core, jitted

def make_core(sim_hz: int):
    """Jitted pure functions of the sim (no ROS): step and respawn.

    step(track, state, u [N, 2], brake [N] bool) -> (state', StepEvents, e [N], u_applied [N, 2]):
      cars with brake set use the minimal-risk control; controls are clipped by race_step.
    respawn(track, state, margin, gap, speed) -> (state, respawned [N]): race.respawn_passed.
    """
    import jax
    import jax.numpy as jnp

    from . import track as trk
    from .race import minimal_risk_control, race_step, respawn_passed
    from .vehicle import clip_controls

    dt = 1.0 / sim_hz

    @jax.jit
    def step(track, state, u, brake):
        u_mrc = jax.vmap(minimal_risk_control, in_axes=(None, 0))(track, state.q)
        u = jnp.where(brake[:, None], u_mrc, u.astype(state.q.dtype))
        applied = clip_controls(state.q, u)
        new, ev = race_step(track, state, u, dt)
        _, e = trk.frenet(track, new.q[:, :2])
        return new, ev, e, applied

    return step, jax.jit(respawn_passed)


# ------------------------------------------------------------------ the node

class SimNode:
    """Holds the rclpy node; `run()` is the main loop (spin_once + pacing/lockstep logic)."""

    def __init__(self):
        import numpy as np
        from rclpy.node import Node
        from rclpy.parameter import Parameter

        self.np = np
        self.node = Node(NODE_NAME)
        n = self.node
        p = declare_params(n, yaml_defaults(CONFIG))
        q_init = n.declare_parameter("initial_state", Parameter.Type.DOUBLE_ARRAY).value  # None: seed/grid
        if n.get_parameter("use_sim_time").value:
            n.get_logger().warn("use_sim_time ignored: the sim owns /clock")
            n.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, False)])
        self.p = p
        self._validate(p)

        configure_jax(bool(p["float32"]))
        import jax
        import jax.numpy as jnp

        from . import track as trk
        from .race import init_race, outcome
        from .runner import grid_start, random_start

        self.jax, self.jnp = jax, jnp
        self.cars = tuple(p["cars"])
        N = len(self.cars)
        self.sim_hz = int(p["sim_hz"])
        self.sub_steps = self.sim_hz // CONTROL_HZ
        self.track = trk.load_track(p["track"])
        self.length = float(self.track.length)
        if q_init is not None:
            q0 = np.asarray(q_init, float)
            if q0.size != 4 * N or not np.all(np.isfinite(q0)):
                raise ValueError(f"parameter initial_state: {4 * N} finite values (x, y, psi, v of each "
                                 f"car, row-major [N, 4]) expected, got {list(q0)}")
            q0 = jnp.asarray(q0.reshape(N, 4), jnp.result_type(float))
        elif int(p["seed"]) >= 0:  # jitted: eager JAX compiles every op separately (slow)
            q0 = jax.jit(random_start, static_argnums=2)(jax.random.PRNGKey(int(p["seed"])), self.track, N)
        else:
            q0 = jax.jit(grid_start)(self.track, float(p["grid.s_ego"]), jnp.arange(N) * float(p["grid.gap"]),
                                     jnp.full(N, float(p["grid.offset"])), jnp.full(N, float(p["grid.speed"])))
        self.q0 = q0
        init = jax.jit(init_race)
        self._init_race = lambda: init(self.track, self.q0)
        self._frenet_e = jax.jit(lambda track, q: trk.frenet(track, q[:, :2])[1])
        self._outcome = jax.jit(outcome)
        self._step, self._respawn = make_core(self.sim_hz)

        # Compile before the first tick (the persistent cache makes this fast the second time).
        t0 = time.perf_counter()
        st = jax.device_get(self._init_race())
        for _ in range(2):  # numpy states in, as in the loop: one signature
            st = jax.device_get(self._step(self.track, st, jnp.zeros((N, 2)), jnp.zeros(N, bool))[0])
        self._respawn(self.track, st, 1e9, 0.0, -1.0)[0].q.block_until_ready()
        n.get_logger().info(f"core compiled in {time.perf_counter() - t0:.2f} s")

        self._setup_ros()
        self._reset_race(initial=True)
        self.k = 0  # tick count; stamp = k * 1e9 // sim_hz
        self.ctrl = [None] * N  # latest valid Control per car
        self.active = [True] * N  # lockstep: waited for
        self.stale = [False] * N
        self.rejected = [0] * N
        self.counts = [dict() for _ in range(N)]  # control accounting per car (module docstring)
        self.applied = [True] * N  # the held control was used by a tick
        self.last_seq = [None] * N  # publication sequence number of the last control
        self.logged: set = set()  # (car, reason) logged this episode
        self.n_controls = 0
        self.stale_events = 0
        self.finished = False
        self.wall_start = None

    # -- setup
    @staticmethod
    def _validate(p):
        from nnod_msgs_py.topics import topic_name

        if int(p["sim_hz"]) <= 0 or int(p["sim_hz"]) % CONTROL_HZ:
            raise ValueError(f"sim_hz must be a positive multiple of {CONTROL_HZ}, got {p['sim_hz']}")
        cars = list(p["cars"])
        if not cars or len(set(cars)) != len(cars):
            raise ValueError(f"cars must be unique names, got {cars}")
        for c in cars:
            topic_name("control", c)  # raises ValueError for a bad or reserved name
        for k in ("duration", "control_timeout", "startup_timeout", "lockstep_timeout", "republish_period"):
            if not (float(p[k]) >= 0 and math.isfinite(float(p[k]))):
                raise ValueError(f"{k} must be finite and >= 0, got {p[k]}")

    def _setup_ros(self):
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from std_srvs.srv import Trigger

        from nnod_msgs_py.topics import qos_profile, service_name, topic_name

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
        self.state = self.jax.device_get(self._init_race())
        self.first = self.state
        self.prev_coll = [False] * N
        self.prev_off = [False] * N
        self.respawned = [not initial] * N
        self.laps = [0] * N
        self.last_lap_ns = [None] * N
        self.lap_done_ns = None  # sim ns when the ego's progress first reached one lap
        self.e = self.np.asarray(self._frenet_e(self.track, self.state.q))
        self.t0_ns = getattr(self, "k", 0) * 10**9 // self.sim_hz
        self.logged = set()  # a new episode: every reason is logged again

    # -- time
    def stamp_ns(self, k=None) -> int:
        return (self.k if k is None else k) * 10**9 // self.sim_hz

    def on_grid(self, k=None) -> bool:
        return (self.k if k is None else k) % self.sub_steps == 0

    # -- callbacks
    def _count(self, i, key, n=1):
        self.counts[i][key] = self.counts[i].get(key, 0) + n

    def _on_control(self, i, msg, info):
        from nnod_msgs_py.wrappers import Control, MessageError

        car = self.cars[i]
        self.n_controls += 1
        self._count(i, "received")
        seq = (info or {}).get("publication_sequence_number") if isinstance(info, dict) else None
        if isinstance(seq, int):
            last = self.last_seq[i]
            if last is not None and last < seq <= last + LOST_GAP_MAX:
                self._count(i, "lost", seq - last - 1)
            self.last_seq[i] = seq  # a step back: another publisher or a restart (not counted)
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
            self.rejected[i] += 1
            self._count(i, "rejected")
            self._count(i, f"rejected.{reason}")
            r = self.counts[i][f"rejected.{reason}"]
            if (car, reason) not in self.logged or r % 100 == 0:
                self.logged.add((car, reason))
                self.node.get_logger().warn(f"rejected control from {car} ({reason}, #{r} of this kind, "
                                            f"{self.rejected[i]} in all): {err}")
            return
        held = self.ctrl[i]
        if held is not None and c.stamp_ns < held.stamp_ns:
            self._count(i, "dropped")
            self._count(i, "dropped.out_of_order")
            if (car, "out_of_order") not in self.logged:
                self.logged.add((car, "out_of_order"))
                self.node.get_logger().warn(f"dropped control from {car} (out_of_order): stamp {c.stamp_ns} ns "
                                            f"is older than the held {held.stamp_ns} ns")
            return  # out of order: keep the newer one
        self._count(i, "accepted")
        if held is not None and c.stamp_ns == held.stamp_ns:
            self._count(i, "repeated")
        elif held is not None and not self.applied[i]:
            self._count(i, "superseded")
        self.applied[i] = self.applied[i] and held is not None and c.stamp_ns == held.stamp_ns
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
        return self.stamp_ns(self.k - self.k % self.sub_steps)

    # -- publishing
    def publish_state(self):
        from nnod_msgs_py.wrappers import CarStatus, RaceState, clock, odometry

        np = self.np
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
        from nnod_msgs_py.wrappers import RaceEvent

        try:
            self.pub_events.publish(RaceEvent(self.stamp_ns(), type_, tuple(cars), detail).to_msg())
        except Exception as exc:  # a bad detail must not stop the race
            self.node.get_logger().error(f"cannot publish {type_} event: {exc}")

    def publish_diagnostics(self):
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        from nnod_msgs_py.wrappers import stamp_from_ns

        wall = time.monotonic() - self.wall_start if self.wall_start else 0.0
        sim = (self.stamp_ns() - 0) / 1e9
        kv = [("ticks", self.k), ("sim_time_s", f"{sim:.3f}"), ("rejected_controls", sum(self.rejected))]
        kv += [(f"rejected_controls/{c}", r) for c, r in zip(self.cars, self.rejected)]
        keys = sorted({k for c in self.counts for k in c})
        kv += [(f"controls.{k}", sum(c.get(k, 0) for c in self.counts)) for k in keys]
        kv += [(f"controls.{car}.{k}", c.get(k, 0)) for car, c in zip(self.cars, self.counts) for k in keys]
        kv += [("stale_events", self.stale_events), ("stale_cars", ",".join(c for c, s in zip(self.cars, self.stale) if s)),
               ("real_time_factor", f"{sim / wall:.3f}" if wall > 0 else "nan"),
               ("mode", "lockstep" if self.p["lockstep"] else "real_time")]
        ok = not any(self.rejected) and not any(self.stale)
        st = DiagnosticStatus(level=DiagnosticStatus.OK if ok else DiagnosticStatus.WARN, name=NODE_NAME,
                              message="ok" if ok else "rejected or stale controls", hardware_id="sim",
                              values=[KeyValue(key=k, value=str(v)) for k, v in kv])
        msg = DiagnosticArray(status=[st])
        msg.header.stamp = stamp_from_ns(self.stamp_ns())
        self.pub_diag.publish(msg)

    # -- one tick
    def tick(self):
        np, jnp = self.np, self.jnp
        N = len(self.cars)
        now = self.stamp_ns()
        u = np.zeros((N, 2))
        brake = np.zeros(N, bool)
        timeout_ns = int(round(float(self.p["control_timeout"]) * 1e9))
        lockstep = bool(self.p["lockstep"])
        for i, c in enumerate(self.ctrl):
            reason = None
            if c is None:
                reason = "no control received"
            elif lockstep and c.stamp_ns != self.grid_stamp():
                reason = f"no control for t = {self.grid_stamp() / 1e9:.1f} s within lockstep_timeout"
            elif now - c.stamp_ns > timeout_ns:
                reason = f"latest control is {(now - c.stamp_ns) / 1e9:.2f} s old"
            if reason is None:
                u[i] = (c.a, c.delta)
                self.applied[i] = True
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
        out = self._step(self.track, prev, jnp.asarray(u), jnp.asarray(brake))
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
            self._events(prev, ev)
        self.publish_state()
        if self.on_grid():
            period = max(1, int(round(float(self.p["diagnostics_period"]) * CONTROL_HZ)))
            if (self.k // self.sub_steps) % period == 0:
                self.publish_diagnostics()

    def _events(self, prev, ev):
        from .race import lap_fraction, rising  # here, not at the top: jax is configured first (configure_jax)

        np = self.np
        st = self.state
        names = self.cars
        coll, off = np.asarray(ev.collision), np.asarray(ev.off_track)
        new_coll = [names[i] for i in np.nonzero(rising(coll, self.prev_coll))[0]]
        if new_coll:
            self.event("collision", new_coll)
        for i in np.nonzero(rising(off, self.prev_off))[0]:
            self.event("off_track", [names[i]], s=float(st.s[i]), e=float(self.e[i]))
        self.prev_coll, self.prev_off = coll.tolist(), off.tolist()
        for j in np.nonzero(np.asarray(ev.overtake))[0]:
            self.event("overtake", [names[0], names[j]], overtakes=int(st.overtakes[j]))
        now = self.stamp_ns()
        for i in np.nonzero(np.asarray(ev.lap))[0]:
            self.laps[i] += 1
            lap_t = None if self.last_lap_ns[i] is None else (now - self.last_lap_ns[i]) / 1e9
            self.last_lap_ns[i] = now
            self.event("lap", [names[i]], lap=self.laps[i], time_s=(now - self.t0_ns) / 1e9, lap_time_s=lap_t)
        if self.lap_done_ns is None and float(st.progress[0]) >= self.length:
            frac = lap_fraction(float(prev.progress[0]), float(st.progress[0]), self.length)
            self.lap_done_ns = self.stamp_ns(self.k - 1) + int(round(frac * 1e9 / self.sim_hz))
        if self.p["respawn_rival_ahead"]:
            target = float(st.position[0]) + float(self.p["respawn_gap"])
            state, moved = self.jax.device_get(self._respawn(
                self.track, self.state, float(self.p["respawn_pass"]), float(self.p["respawn_gap"]),
                float(self.p["respawn_speed"])))
            for j in np.nonzero(moved)[0]:
                self.respawned[j] = True
                self.prev_coll[j] = self.prev_off[j] = False
                self.event("respawn", [names[j]], reason="passed", position=target,
                           gap=float(self.p["respawn_gap"]))
            if moved.any():
                self.state = state
                self.e = np.asarray(self._frenet_e(self.track, self.state.q))

    # -- summary
    def summary(self) -> dict:
        o = self.jax.device_get(self._outcome(self.first, self.state))
        wall = time.monotonic() - self.wall_start if self.wall_start else 0.0
        sim_s = self.stamp_ns() / 1e9
        lap = None if self.lap_done_ns is None else (self.lap_done_ns - self.t0_ns) / 1e9
        return dict(
            cars=list(self.cars), track=str(self.p["track"]), seed=int(self.p["seed"]),
            mode="lockstep" if self.p["lockstep"] else "real_time", sim_time_s=sim_s,
            ticks=self.k, wall_s=round(wall, 3), real_time_factor=round(sim_s / wall, 3) if wall > 0 else None,
            safe=bool(o.safe), overtook=bool(o.overtook), leading_distance_m=float(o.leading_distance),
            collided=bool(o.collided), off_track=bool(o.off_track), overtakes=int(o.overtakes),
            lap_time_s=lap, laps=list(self.laps), progress_m=[float(x) for x in self.state.progress],
            rejected_controls=dict(zip(self.cars, self.rejected)), stale_events=self.stale_events,
        )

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
    def run(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        ex = SingleThreadedExecutor(context=self.node.context)
        ex.add_node(self.node)
        p = self.p
        log = self.node.get_logger()
        N = len(self.cars)
        end_k = int(round(float(p["duration"]) * self.sim_hz)) if float(p["duration"]) > 0 else None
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
            wait = 0.01 if lockstep or not started else min(0.01, max(0.0, next_wall - time.monotonic()))
            ex.spin_once(timeout_sec=wait)
            for _ in range(DRAIN_MAX):  # take every control that is waiting, not one per loop
                before = self.n_controls
                ex.spin_once(timeout_sec=0.0)
                if self.n_controls == before:
                    break
            now = time.monotonic()
            fresh = [c is not None and c.stamp_ns == self.grid_stamp() for c in self.ctrl]
            if not started:
                if all(fresh) or now - wait_start > float(p["startup_timeout"]):
                    missing = [c for c, f in zip(self.cars, fresh) if not f]
                    if missing:
                        log.warn(f"startup_timeout: no first control from {missing}; they brake")
                        self.active = fresh[:]
                    started = True
                    self.wall_start = now
                    next_wall = now
                    log.info(f"race started after {now - wait_start:.1f} s")
                elif now - self.last_publish > float(p["republish_period"]):
                    self.publish_state()
                continue
            if end_k is not None and self.k >= end_k:
                self.finish()
                break
            if lockstep:
                if self.on_grid():
                    waiting = [i for i in range(N) if self.active[i] and not fresh[i]]
                    if waiting:
                        if now - wait_start > float(p["lockstep_timeout"]):
                            for i in waiting:
                                self.active[i] = False
                            log.warn(f"lockstep_timeout: no control from {[self.cars[i] for i in waiting]} "
                                     f"for t = {self.grid_stamp() / 1e9:.1f} s; not waiting for them")
                        else:
                            if now - self.last_publish > float(p["republish_period"]):
                                self.publish_state()
                            continue
                self.tick()
                wait_start = time.monotonic()
            else:
                if now >= next_wall:
                    self.tick()
                    next_wall += period
                    if now - next_wall > 1.0:  # far behind: do not try to catch up
                        next_wall = now
        # Let the last messages go out (events are transient-local for late readers).
        t_end = time.monotonic() + 0.3
        while rclpy.ok() and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
        ex.remove_node(self.node)


def main(argv: list[str] | None = None) -> int:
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
    ns, ros = split_cli(parser, argv)
    ros = with_overrides(ros, ns.params, overrides_from(
        ns, {"track": "track", "duration": "duration", "seed": "seed", "lockstep": "lockstep"}))

    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=ros_args_with_defaults(ros, CONFIG))
    node = None
    try:
        node = SimNode()
        node.run()
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        if node is not None and node.wall_start is not None and not node.finished:
            node.write_summary(interrupted=True)
        return 0
    except ValueError as exc:  # bad parameters, unknown track
        print(f"nnod-sim: error: {exc}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())

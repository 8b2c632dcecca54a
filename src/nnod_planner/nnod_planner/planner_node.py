"""nnod-planner: one agent's planner as a ROS 2 node, a thin adapter around `PlannerCore`.

`PlannerCore` (no ROS) is the per-cycle pure function the node calls: policy step of one car
from the joint physical state, with its memory (warm start, opinions) carried explicitly, so
it can be jitted, vmapped and fuzzed. The node only translates messages.

Subscribes
  /race/state             sensor_msgs/JointState   acts on stamps on the 10 Hz grid only; a
                                                   repeated stamp gets the same control again;
                                                   the newest queued state is solved (a backlog
                                                   is skipped); sim time going back > 1 s = a
                                                   new race (memory reset)
Publishes (stamp = the answered state's stamp)
  /<agent>/control        sensor_msgs/JointState   (accel, steer), always finite and within limits
  /<agent>/opinion        sensor_msgs/JointState   opinions z of every player (game policies)
  /<agent>/cost_weights   sensor_msgs/JointState   weights theta of those opinions (RacingGame.weights:
                                                   neural_nod's bounded map; z itself otherwise)
  /<agent>/nod_params     sensor_msgs/JointState   NOD parameters (neural_nod)
  /<agent>/plan           std_msgs/Float64MultiArray  planned joint trajectory [N, T+1, 4]
  /diagnostics            diagnostic_msgs/DiagnosticArray  nnod_planner/<agent>: solve_ms,
                                                   iterations, converged, fallback_used,
                                                   deadline_misses, policy
  /race/events            std_msgs/String          planner_fallback (first cycle of a streak)

Policies: game (fixed weights theta = costs.default_weights(N, block_weight) or `weights`),
neural_nod, mlp_ig and e2e_bc (trained networks from `checkpoint`, a folder written by
nnod-train; "" = the shipped nnod_planner/models/<policy>; run-time behaviour in
nnod_planner.learning.learned_policy; neural_nod with checkpoint "prior" runs opinion mode "nod" with
the NOD parameters `nod.*` held constant, opinions starting at theta), replay (pure pursuit of
car `replay_car`'s recorded /race/state in `bag`, by sim time; brakes outside the recording),
idle (the minimal-risk control: brake to a stop holding the lane). Car 0 is the ego; every
planner solves the joint game from its own perspective and applies its own row U[0, car].

Safety: a state that fails the plausibility gate (non-finite values, |psi| beyond PSI_MAX, a
speed outside the vehicle limits by more than V_TOL, a car more than OFF_MAP m from the track
surface: `policies.state_gate`) or that breaks the layout (duplicated or missing names, a
wrong set of cars), a non-finite solution, an unconverged plan that leaves the track by more
than `diverge_margin` m, or (real time only) a cycle longer than `deadline_ms` gives the
minimal-risk control in the same cycle (reported in diagnostics and as an event). After a
fallback, and when the sim flags a respawn, the warm start and opinions are reset, so the
next valid state is solved as by a fresh planner. Every state is counted on /diagnostics
(received, answered, repeated, skipped.sub_step, rejected.<reason>, dropped.<reason>:
unreadable, out_of_order, backlog, new_race), and each reason is logged at least once per
episode.

Parameters (defaults in nnod_planner/config/planner.yaml): agent, cars, policy, track, horizon,
plan_dt, contact_guard, max_iter, tol, stall_stop, block_weight, weights, checkpoint, nod.{d,b,alpha,gamma,beta,delta,lam,method,
break_indecision}, bag, replay_car, replay_lookahead, lockstep, deadline_ms, diverge_margin,
float32, and cost.<field> for every costs.CostParams field (cost.v_scale and cost.alat_dev: a scalar or one
value per car). The solve is compiled (warm-up)
before subscribing; JAX's persistent cache ($JAX_COMPILATION_CACHE_DIR, default
<repo>/.cache/jax or ~/.cache/nnod/jax) makes the next start fast.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from nnod_msgs_py.node_params import (declare_params, overrides_from, ros_args_with_defaults, split_cli, with_overrides,
                                      yaml_defaults)
from race_sim.jax_setup import configure_jax
from race_sim.timing import CONTROL_HZ

from .costs import CostParams
from .planner_core import LEARNED, POLICIES, PlannerConfigError, PlannerCore, check_policy, load_recording
from .planner_step import OFF_MAP, PSI_MAX, REASONS, V_TOL

CONFIG = Path(__file__).resolve().parent / "config" / "planner.yaml"
CONTROL_PERIOD_NS = 10**9 // CONTROL_HZ  # the control grid (race_sim.timing)
RESTART_NS = 10**9  # a state this much older than the last one: the sim restarted

# Reasons that reject the input state itself (counted as rejected.<reason> on /diagnostics).
STALL_TEXT = {"stall_recovery": "creeping forward", "reverse_recovery": "backing up in reverse gear",
              "no_way_forward": "no way forward or back at low speed, braking"}
REJECTED = tuple(REASONS.index(r) for r in ("non_finite_state", "implausible_heading",
                                             "implausible_speed", "off_map", "malformed_state"))


def _gate_text(reason: int, q) -> str:
    """What the plausibility gate saw, for the log."""
    what = {"non_finite_state": "a non-finite value",
            "implausible_heading": f"|psi| > {PSI_MAX:g} rad",
            "implausible_speed": f"v outside [v_min - {V_TOL:g}, v_max + {V_TOL:g}] m/s",
            "off_map": f"a car more than {OFF_MAP:g} m off the track"}[REASONS[reason]]
    return f"{what} in {np.array2string(np.asarray(q), precision=3, max_line_width=200)}"


def parse_state(msg, cars):
    """(stamp_ns, q [N, 4], status [N], error or None) for `cars` from a /race/state message.

    A state the planner must not act on comes back with q all NaN (the core then answers with
    the minimal-risk control and clears its warm start) and an error naming why: a duplicated
    or missing name, a car the planner does not model or a missing one (wrong car count), or
    values that cannot be read. The one lenient case: every name present exactly once but not
    in the canonical car-major order (values are taken by name). stamp_ns is None when even
    the stamp is unreadable."""
    from nnod_msgs_py.wrappers import STATE_FIELDS, RaceState, ns_from_stamp

    N = len(cars)
    bad = np.full((N, 4), np.nan)
    status = np.zeros(N, np.int64)
    try:
        stamp = ns_from_stamp(msg.header.stamp)
        names, pos = list(msg.name), [float(v) for v in msg.position]
    except Exception as exc:  # noqa: BLE001 - anything unreadable
        return None, bad, status, exc
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        return stamp, bad, status, ValueError(f"duplicated names {dup[:4]}")
    if len(names) != len(pos):
        return stamp, bad, status, ValueError(f"{len(names)} names but {len(pos)} positions")
    seen = tuple(dict.fromkeys(n.split("/", 1)[0] for n in names))
    if set(seen) != set(cars):
        return stamp, bad, status, ValueError(
            f"wrong cars: expected {list(cars)}, got {list(seen)} ({len(seen)} cars, not {N})")
    try:
        st = RaceState.from_msg(msg)
        idx = [st.cars.index(c) for c in cars]
        return st.stamp_ns, np.asarray(st.x)[idx], np.asarray(st.status)[idx], None
    except (ValueError, KeyError) as exc:
        err = exc
    vals = dict(zip(names, pos))
    missing = [f"{c}/{f}" for c in cars for f in STATE_FIELDS if f"{c}/{f}" not in vals]
    if missing or len(names) != N * len(STATE_FIELDS):
        return stamp, bad, status, ValueError(f"missing names {missing[:4]}" if missing else
                                              f"unexpected names ({err})")
    q = np.array([[vals[f"{c}/{f}"] for f in STATE_FIELDS[:4]] for c in cars])
    for i, c in enumerate(cars):
        s = vals[f"{c}/status"]
        status[i] = int(s) if np.isfinite(s) and 0 <= s <= 15 else 0
    return stamp, q, status, None


# ------------------------------------------------------------------ the node

class PlannerNode:
    def __init__(self, node_name: str):
        import rclpy  # noqa: F401
        from rclpy.node import Node
        from rclpy.parameter import Parameter

        self.node = n = Node(node_name)
        defaults = yaml_defaults(CONFIG)
        defaults.update({f"cost.{f}": float(v) for f, v in CostParams()._asdict().items()})
        p = declare_params(n, defaults, flexible=("nod.d", "nod.b", "nod.alpha", "nod.gamma", "nod.beta",
                                                  "nod.delta", "nod.lam", "cost.v_scale", "cost.alat_dev"))
        weights = n.declare_parameter("weights", Parameter.Type.DOUBLE_ARRAY).value  # None: defaults
        get = lambda k: n.get_parameter(k).value
        self.p = p
        check_policy(p["policy"], p["checkpoint"])
        if p["policy"] in LEARNED:
            n.get_logger().info(f"{p['agent']}: {p['policy']} checkpoint "
                                f"{p['checkpoint'] or '(shipped default)'}")
        if not get("use_sim_time"):
            n.get_logger().warn("use_sim_time is false: the planner's clock is not the sim's")
        cache = configure_jax(bool(p["float32"]))

        from race_sim import track as trk

        self.agent = p["agent"]
        self.cars = tuple(p["cars"])
        log = n.get_logger()
        track = trk.load_track(p["track"])
        replay = None
        if p["policy"] == "replay":
            if not p["bag"]:
                raise PlannerConfigError("policy replay needs param bag (an MCAP file with /race/state)")
            replay = load_recording(p["bag"], p["replay_car"] or self.agent)
        cost = CostParams(**{f: np.asarray(p[f"cost.{f}"], float) for f in CostParams._fields})
        for f in ("v_scale", "alat_dev"):
            if getattr(cost, f).size not in (1, len(self.cars)):
                raise PlannerConfigError(f"cost.{f}: a scalar or one value per car ({len(self.cars)}), "
                                         f"got {getattr(cost, f).tolist()}")
        nod = {k: p[f"nod.{k}"] for k in ("d", "b", "alpha", "gamma", "beta", "delta", "lam")}
        self.core = PlannerCore(
            track, self.cars, self.agent, p["policy"], horizon=p["horizon"], plan_dt=p["plan_dt"],
            contact_guard=p["contact_guard"], max_iter=p["max_iter"],
            tol=p["tol"], stall_stop=p["stall_stop"], block_weight=p["block_weight"], weights=weights, cost=cost,
            nod_params=nod, nod_method=p["nod.method"], break_indecision=p["nod.break_indecision"],
            replay=replay, replay_lookahead=p["replay_lookahead"], diverge_margin=p["diverge_margin"],
            checkpoint=p["checkpoint"])
        self.deadline_ms = 0.0 if p["lockstep"] else float(p["deadline_ms"])
        self._setup_publishers()
        log.info(f"{self.agent}: policy {p['policy']}, {len(self.cars)} cars, horizon {p['horizon']}, "
                 f"{np.dtype(self.core.dtype).name}; compiling (cache {cache}) ...")
        self.warmup_s = self.core.warm_up()
        log.info(f"{self.agent}: compiled in {self.warmup_s:.2f} s; subscribing to /race/state")
        self.last_stamp = -1
        self.cached = None  # control message of the last answered stamp
        self.deadline_misses = 0
        self.fallbacks = 0
        self.cycles = 0
        self.prev_reason = 0
        self.first_solve_ms = None
        self.pending = None  # (stamp, q, status, parse error, receive time) of the newest grid state
        self.received = 0
        # Every /race/state is accounted for on /diagnostics: answered, repeated (the cached
        # control again), skipped (sub-steps), dropped.<reason> or rejected.<reason>; each
        # reason is logged the first time it occurs in an episode (then at most every 5 s).
        self.counts: dict[str, int] = {}
        self._logged: set[str] = set()
        self._setup_subscription()

    def _setup_publishers(self):
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray, String

        from nnod_msgs_py.topics import qos_profile, topic_name

        n, a = self.node, self.agent
        js = lambda key: n.create_publisher(JointState, topic_name(key, a), qos_profile(key))
        self.pub_control = js("control")
        self.pub_opinion = js("opinion")
        self.pub_weights = js("cost_weights")
        self.pub_nod = js("nod_params")
        self.pub_plan = n.create_publisher(Float64MultiArray, topic_name("plan", a), qos_profile("plan"))
        self.pub_diag = n.create_publisher(DiagnosticArray, topic_name("diagnostics"), qos_profile("diagnostics"))
        self.pub_events = n.create_publisher(String, topic_name("events"), qos_profile("events"))

    def _setup_subscription(self):
        from sensor_msgs.msg import JointState

        from nnod_msgs_py.topics import qos_profile, topic_name

        self.sub = self.node.create_subscription(JointState, topic_name("race_state"), self._on_state,
                                                 qos_profile("race_state"))

    def count(self, key: str, reason: str | None = None, text: str | None = None) -> None:
        """Count one input under `key` (and `key.reason`); log `text` the first time this
        reason occurs in the episode, later at most every 5 s."""
        self.counts[key] = self.counts.get(key, 0) + 1
        if reason is None:
            return
        k = f"{key}.{reason}"
        self.counts[k] = self.counts.get(k, 0) + 1
        if text is None:
            return
        log = self.node.get_logger()
        if k not in self._logged:
            self._logged.add(k)
            log.warn(f"{self.agent}: {key} /race/state ({reason}): {text}")
        else:
            log.warn(f"{self.agent}: {key} /race/state ({reason}): {text}", throttle_duration_sec=5.0)

    def _on_state(self, msg):
        """Sort a state: sub-steps are skipped, a re-sent state gets the cached control again,
        a new grid state becomes `pending` (the newest wins; `spin` solves it)."""
        self.received += 1
        self.counts["received"] = self.counts.get("received", 0) + 1
        try:
            stamp, q, status, err = parse_state(msg, self.cars)
            if stamp is None:
                self.count("dropped", "unreadable", f"ignored: {err}")
                return
            if stamp % CONTROL_PERIOD_NS:
                self.count("skipped", "sub_step")  # a sim sub-step: planners act at 10 Hz
                return
            if stamp == self.last_stamp:  # the sim re-sent the state it waits on
                self.count("repeated")
                if self.cached is not None:
                    self.pub_control.publish(self.cached)
                return
            if stamp < self.last_stamp:
                if self.last_stamp - stamp < RESTART_NS:
                    self.count("dropped", "out_of_order", f"state at {stamp / 1e9:.1f} s is older than "
                                                          f"{self.last_stamp / 1e9:.1f} s; ignored")
                    return
                self.node.get_logger().warn(f"sim time went back to {stamp / 1e9:.1f} s: a new race")
                self.core.reset()
                self.last_stamp = -1
                if self.pending is not None:
                    self.count("dropped", "new_race")
                self.pending = None
                self._logged.clear()  # a new episode: every reason is logged again
            if self.pending is not None:
                if self.pending[0] == stamp:
                    self.count("repeated")
                elif self.pending[0] > stamp:
                    self.count("dropped", "out_of_order", f"state at {stamp / 1e9:.1f} s arrived after "
                                                          f"{self.pending[0] / 1e9:.1f} s; ignored")
                    return
                if self.pending[0] < stamp:
                    self.count("dropped", "backlog", f"state at {self.pending[0] / 1e9:.1f} s skipped: "
                                                     f"a newer one arrived before it was solved")
            self.pending = (stamp, q, status, err, time.perf_counter())
        except Exception as exc:  # noqa: BLE001 - never die on one message
            self.count("dropped", "error", f"bad state message: {exc!r}")

    def spin(self, ex) -> None:
        """Main loop: take every queued callback, then solve the newest pending state (in real
        time a planner that fell behind skips the states it can no longer answer in time)."""
        import rclpy

        while rclpy.ok():
            ex.spin_once(timeout_sec=0.1)
            for _ in range(100):  # drain what arrived meanwhile
                before = self.received
                ex.spin_once(timeout_sec=0.0)
                if self.received == before:
                    break
            if self.pending is not None:
                pending, self.pending = self.pending, None
                try:
                    self._cycle(*pending)
                except Exception as exc:  # noqa: BLE001 - never die on one state
                    self.node.get_logger().error(f"{self.agent}: cycle failed: {exc!r}")

    def _cycle(self, stamp, q, status, err, t_recv):
        from nnod_msgs_py.wrappers import CarStatus, Control, LabelledVector, Plan, PlannerDiagnostics, RaceEvent

        log = self.node.get_logger()
        if stamp <= self.last_stamp:
            self.count("dropped", "out_of_order")
            return
        if np.any(status.astype(np.int64) & int(CarStatus.RESPAWNED)):
            self.core.reset()
        t0 = time.perf_counter()
        u, info = self.core.step(q, stamp / 1e9)  # err: q is all NaN, the core rejects it
        solve_ms = (time.perf_counter() - t0) * 1e3
        reason = int(info["reason"])
        fallback = bool(info["fallback"])
        if err is not None:
            reason = REASONS.index("malformed_state")
        if reason in REJECTED:
            self.count("rejected", REASONS[reason],
                       f"at {stamp / 1e9:.1f} s: {err if err is not None else _gate_text(reason, q)}; "
                       f"minimal-risk control, warm start cleared")
        else:
            self.count("answered")
        reverse = bool(info.get("reverse") is not None and info["reverse"])
        if REASONS[reason] in STALL_TEXT:  # stall.py: counted, never silent
            self.count("stalls", REASONS[reason], f"at {stamp / 1e9:.1f} s, v = {float(q[self.core.car, 3]):.2f} m/s: "
                       + STALL_TEXT[REASONS[reason]])
        if REASONS[reason] == "contact_guard":  # planner_step.planned_contact: counted, logged
            self.count("guards", "contact_guard", f"at {stamp / 1e9:.1f} s: the plan runs into the car ahead; "
                       "acceleration capped")
        if self.deadline_ms > 0 and (time.perf_counter() - t_recv) * 1e3 > self.deadline_ms:
            self.deadline_misses += 1
            u = self.core.minimal_risk(q[self.core.car])
            fallback, reason, reverse = True, REASONS.index("deadline"), False
        ctrl = Control(stamp, float(u[0]), float(u[1]), reverse).to_msg()
        self.pub_control.publish(ctrl)
        self.cached, self.last_stamp = ctrl, stamp
        self.cycles += 1
        if self.first_solve_ms is None:
            self.first_solve_ms = solve_ms
            log.info(f"{self.agent}: first solve {solve_ms:.1f} ms")
        if fallback:
            self.fallbacks += 1
            self.counts["fallbacks"] = self.fallbacks
            if reason != self.prev_reason:
                log.warn(f"{self.agent}: minimal-risk fallback at {stamp / 1e9:.1f} s ({REASONS[reason]})")
                self.pub_events.publish(RaceEvent(stamp, "planner_fallback", (self.agent,),
                                                  {"reason": REASONS[reason], "solve_ms": round(solve_ms, 3)}).to_msg())
        self.prev_reason = reason if fallback else 0
        if self.p["policy"] in ("game", "neural_nod", "mlp_ig"):
            z_all = np.asarray(info["z"], np.float64)
            z = z_all[self.core.mask]
            if np.all(np.isfinite(z)):
                self.pub_opinion.publish(LabelledVector(stamp, self.core.labels, z).to_msg())
                w = self.core.cost_weights(z_all)[self.core.mask]
                self.pub_weights.publish(LabelledVector(stamp, self.core.labels, w).to_msg())
            nv = self.core.nod_vector(info.get("nod"))
            if nv is not None:
                self.pub_nod.publish(LabelledVector(stamp, *nv).to_msg())
            plan = np.asarray(info["plan"], np.float64)
            if np.all(np.isfinite(plan)):
                self.pub_plan.publish(Plan(self.cars, plan).to_msg())
        self.pub_diag.publish(PlannerDiagnostics(
            stamp, self.agent, max(solve_ms, 0.0), int(info["iterations"]), bool(info["converged"]),
            fallback, self.deadline_misses, self.p["policy"], dict(self.counts)).to_msg())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="nnod-planner", description=__doc__.split("\n\n")[0],
        epilog="Other arguments go to ROS (e.g. --ros-args --params-file F.yaml -p horizon:=15). "
               f"Defaults: {CONFIG}")
    parser.add_argument("--agent", help="this planner's car name (also names the node <agent>_planner)")
    parser.add_argument("--policy", choices=POLICIES)
    parser.add_argument("--params", help="parameter YAML file (keys /** or /<agent>_planner)")
    parser.add_argument("--track")
    parser.add_argument("--lockstep", action="store_true", default=None)
    ns, ros = split_cli(parser, argv)
    ros = with_overrides(ros, ns.params, overrides_from(
        ns, {"agent": "agent", "policy": "policy", "track": "track", "lockstep": "lockstep"}))
    name = f"{ns.agent}_planner" if ns.agent else "nnod_planner"

    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    rclpy.init(args=ros_args_with_defaults(ros, CONFIG))
    node = None
    try:
        node = PlannerNode(name)
        ex = SingleThreadedExecutor()
        ex.add_node(node.node)
        node.spin(ex)
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except ValueError as exc:  # PlannerConfigError, bad track, bad names
        print(f"nnod-planner: error: {exc}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            n = node
            print(f"[{n.node.get_name()}] {n.agent}: {n.cycles} cycles, {n.fallbacks} fallbacks, "
                  f"{n.deadline_misses} deadline misses", file=sys.stderr)
            n.node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    sys.exit(main())

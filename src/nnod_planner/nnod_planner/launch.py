"""nnod-race: start a whole race (sim, ego planner, rival planners, optional recorder and viewer)
as child processes from one set of arguments, print the result, and shut everything down.

No `launch` package here (not on PyPI): children are plain processes, each in its own process
group, all with the same ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST. One
generated params YAML (`/**` keys, plus the user's --params file merged in) goes to every
child; per-child settings (agent, policy, block weight) are -p overrides on its command line.

Children: nnod-sim (node nnod_sim), nnod-planner for the ego (ego_planner) and for every rival
(rival_planner, or rival1_planner ... with --rivals K), and, if their console scripts exist,
nnod-record --output PATH (--record) and nnod-viz --save PATH (--rerun); missing ones are
skipped with a warning. The launcher itself subscribes to /race/state and /race/events.

At the end it prints where the recording went (--record, --rerun) and the commands that replay
the bag and open the rerun view.

End: when the sim exits 0 after --duration, the others get SIGINT, then SIGTERM, then SIGKILL
(after timeouts); the summary (safe, overtook, end leading distance, lap time) comes from the
sim's summary file, else from the states the launcher saw. If a child dies first, the launcher
says which and publishes a node_died event; then, with `--on-node-death brake` (the default)
and a planner that died, the race goes on while the sim brakes that planner's car (its
minimal-risk stop on stale control), and ends once the car has stopped (or after
--stop-timeout wall s); with `--on-node-death stop`, or when any other child (sim, recorder,
viewer) dies, it stops the rest at once. Ctrl-C stops everything the same way.

Exit codes: 0 the race ran to its end; 3 a planner died and its car made a safe minimal-risk
stop (no collision, not off track): the race ended early; 1 anything else that ended it (a
child died under `stop`, the sim or another child died, the stop was unsafe or did not happen,
--timeout); 130 Ctrl-C. The summary says which (`ended`, `dead_nodes`, `stopped`).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from .planner_core import POLICIES


class Child:
    """One child process in its own process group."""

    def __init__(self, name: str, cmd: list[str], env: dict, log_dir: Path | None):
        self.name, self.cmd = name, cmd
        self.log = None
        out = None
        if log_dir is not None:
            self.log = open(log_dir / f"{name}.log", "wb")
            out = self.log
        self.proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT if out else None,
                                     stdin=subprocess.DEVNULL, start_new_session=True)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def poll(self):
        return self.proc.poll()

    def signal(self, sig) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                pass

    def close(self) -> None:
        if self.log:
            self.log.close()


def stop_all(children: list[Child], sigint_s: float = 8.0, sigterm_s: float = 4.0, say=print) -> None:
    """SIGINT every running child, then SIGTERM, then SIGKILL, waiting between; also reaps the
    process groups (grandchildren) with a final SIGKILL."""
    for sig, wait in ((signal.SIGINT, sigint_s), (signal.SIGTERM, sigterm_s), (signal.SIGKILL, 5.0)):
        alive = [c for c in children if c.poll() is None]
        if not alive:
            break
        if sig != signal.SIGINT:
            say(f"nnod-race: {', '.join(c.name for c in alive)} still running: {signal.Signals(sig).name}")
        for c in alive:
            c.signal(sig)
        end = time.monotonic() + wait
        while time.monotonic() < end and any(c.poll() is None for c in alive):
            time.sleep(0.05)
    for c in children:
        try:
            os.killpg(c.pid, signal.SIGKILL)  # leftovers in the group, if any
        except (ProcessLookupError, PermissionError):
            pass
        try:
            c.proc.wait(timeout=1.0)
        except subprocess.TimeoutExpired:
            pass
        c.close()


def _script(name: str) -> str | None:
    """A console script next to this interpreter, else on PATH."""
    local = Path(sys.executable).parent / name
    return str(local) if local.exists() else shutil.which(name)


def _merge(base: dict, extra: dict) -> dict:
    out = dict(base)
    for k, v in extra.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog="nnod-race", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--ego", default="game", choices=POLICIES, help="ego policy (default game)")
    p.add_argument("--rival", default="game", choices=POLICIES, help="rival policy (default game)")
    p.add_argument("--rivals", type=int, default=1, help="number of rivals K (N = K + 1 player game)")
    p.add_argument("--rival-block-weight", type=float, default=None, help="rivals' block weight theta_bl")
    p.add_argument("--track", default=None, help="track (default: the sim's, 'default')")
    p.add_argument("--duration", type=float, default=20.0, help="sim seconds (0 = until Ctrl-C)")
    p.add_argument("--seed", type=int, default=None, help="random start seed (< 0: fixed grid)")
    p.add_argument("--lockstep", action="store_true", help="deterministic lockstep instead of real time")
    p.add_argument("--horizon", type=int, default=None, help="game horizon (steps)")
    p.add_argument("--record", metavar="PATH.mcap", help="record with nnod-record (if installed)")
    p.add_argument("--rerun", metavar="PATH.rrd", help="log for rerun with nnod-viz (if installed)")
    p.add_argument("--params", metavar="FILE.yaml", help="extra parameters for every child (/** or node keys)")
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: inherited)")
    p.add_argument("--work-dir", default=None, help="where the params YAML, summary and logs go")
    p.add_argument("--log-dir", default=None, help="write each child's output to <log-dir>/<name>.log")
    p.add_argument("--startup-timeout", type=float, default=None, help="wall s the sim waits for planners")
    p.add_argument("--no-stagger", action="store_true",
                   help="start the rival planners together with the ego's (default: once it has compiled)")
    p.add_argument("--timeout", type=float, default=0.0, help="wall s after which the race is aborted (0 = none)")
    p.add_argument("--on-node-death", choices=("brake", "stop"), default="brake",
                   help="a planner that dies: brake = its car makes the minimal-risk stop and the race "
                        "ends once it has stopped (default); stop = end the race at once (exit 1)")
    p.add_argument("--stop-timeout", type=float, default=60.0,
                   help="wall s to wait for a dead planner's car to stop (brake mode)")
    a = p.parse_args(argv)
    if a.rivals < 1:
        p.error("--rivals must be >= 1")
    return a


def race_plan(a) -> tuple[list[str], dict, dict[str, list[str]]]:
    """(cars, params YAML document, {child name: extra ROS args}) for the arguments."""
    rivals = ["rival"] if a.rivals == 1 else [f"rival{k}" for k in range(1, a.rivals + 1)]
    cars = ["ego"] + rivals
    common = {"cars": cars, "lockstep": bool(a.lockstep)}
    if a.track is not None:
        common["track"] = a.track
    if a.horizon is not None:
        common["horizon"] = a.horizon
    user: dict = {}
    if a.params:
        with open(a.params) as f:
            user = yaml.safe_load(f) or {}
    doc = _merge({"/**": {"ros__parameters": {}}}, user)
    doc["/**"]["ros__parameters"] = _merge(doc["/**"].get("ros__parameters") or {}, common)
    sim = {"duration": float(a.duration)}
    if a.seed is not None:
        sim["seed"] = a.seed
    if a.startup_timeout is not None:
        sim["startup_timeout"] = a.startup_timeout
    doc["/nnod_sim"] = _merge(doc.get("/nnod_sim") or {}, {"ros__parameters": sim})
    per = {"nnod_sim": []}
    per["ego_planner"] = ["-p", "agent:=ego", "-p", f"policy:={a.ego}"]
    for r in rivals:
        args = ["-p", f"agent:={r}", "-p", f"policy:={a.rival}"]
        if a.rival_block_weight is not None:
            args += ["-p", f"block_weight:={a.rival_block_weight}"]
        per[f"{r}_planner"] = args
    return cars, doc, per


class Monitor:
    """The launcher's own node: watches /race/state and /race/events."""

    def __init__(self, cars):
        from rclpy.node import Node
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String

        from nnod_msgs_py.topics import qos_profile, topic_name

        self.node = Node("nnod_race")
        self.cars = cars
        self.first = self.last = None
        self.events: list = []
        self.node.create_subscription(JointState, topic_name("race_state"), self._on_state, qos_profile("race_state"))
        self.node.create_subscription(String, topic_name("events"), self._on_event, qos_profile("events"))
        from diagnostic_msgs.msg import DiagnosticArray

        self.planner_counts: dict = {}  # agent -> the newest counts on /diagnostics
        self.node.create_subscription(DiagnosticArray, topic_name("diagnostics"), self._on_diag,
                                      qos_profile("diagnostics"))
        self.pub_events = self.node.create_publisher(String, topic_name("events"), qos_profile("events"))

    def _on_state(self, msg):
        from nnod_msgs_py.wrappers import RaceState

        try:
            st = RaceState.from_msg(msg)
        except ValueError:
            return
        if self.first is None:
            self.first = st
        self.last = st

    def _on_event(self, msg):
        from nnod_msgs_py.wrappers import RaceEvent

        try:
            self.events.append(RaceEvent.from_msg(msg))
        except ValueError:
            pass

    def _on_diag(self, msg):
        from nnod_msgs_py.wrappers import PlannerDiagnostics

        try:
            d = PlannerDiagnostics.from_msg(msg)
        except ValueError:
            return
        self.planner_counts[d.agent] = dict(d.counts)

    def car_state(self, car: str):
        """(stamp_ns, v, status) of `car` in the newest state, or None."""
        st = self.last
        if st is None or car not in st.cars:
            return None
        i = st.cars.index(car)
        return st.stamp_ns, float(st.x[i, 3]), int(st.status[i])

    def node_died(self, name: str, rc) -> None:
        from nnod_msgs_py.wrappers import RaceEvent

        stamp = self.last.stamp_ns if self.last is not None else 0
        try:
            self.pub_events.publish(RaceEvent(stamp, "node_died", (), {"node": name, "returncode": rc}).to_msg())
        except ValueError:
            pass

    def summary_from_states(self) -> dict | None:
        """Outcome (race_sim.race.outcome) from the first and last states seen (positions
        s_init + progress with s_init = s - progress of the first state)."""
        from nnod_msgs_py.wrappers import CarStatus
        from race_sim.race import RaceState, outcome

        if self.first is None or self.last is None or len(self.last.cars) < 2:
            return None
        f, l = self.first, self.last
        s_init = f.s - f.progress

        def state(m):
            st = np.asarray(m.status, int)
            return RaceState(m.x, m.progress, m.s, s_init, (st & int(CarStatus.COLLIDED)) > 0,
                             (st & int(CarStatus.OFF_TRACK)) > 0, np.zeros(len(m.cars), int), 0)

        o = outcome(state(f), state(l))
        return dict(safe=bool(o.safe), overtook=bool(o.overtook), leading_distance_m=float(o.leading_distance),
                    lap_time_s=None, sim_time_s=l.stamp_ns / 1e9, source="launcher /race/state")


def _braked_outcome(braking: dict, dead: set) -> tuple[int, dict]:
    """(exit code, summary fields) of a race that ended while dead planners' cars braked:
    3 if every such car stopped safely, else 1."""
    ok = all(b["stopped_s"] is not None and b["safe"] for b in braking.values())
    return (3 if ok else 1), {"ended": "planner_died", "dead_nodes": sorted(dead),
                              "stopped": {car: {k: v for k, v in b.items() if k != "since"}
                                          for car, b in braking.items()}}


def print_summary(s: dict | None, a, wall: float, monitor: Monitor | None) -> None:
    print("=" * 64)
    if s is None:
        print("nnod-race: no result (the race produced no state)")
        return
    counts = {}
    for e in (monitor.events if monitor else []):
        counts[e.type] = counts.get(e.type, 0) + 1
    lap = s.get("lap_time_s")
    print(f"nnod-race result: ego {a.ego} vs {a.rivals} x {a.rival}, "
          f"{'lockstep' if a.lockstep else 'real time'}, sim {s.get('sim_time_s', 0):.1f} s, wall {wall:.1f} s")
    print(f"  safe: {s['safe']}   overtook: {s['overtook']}   "
          f"end leading distance: {s['leading_distance_m']:+.2f} m   "
          f"lap time: {'%.2f s' % lap if lap is not None else 'n/a (no full lap)'}")
    if counts:
        print("  events: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    planners = {}
    for agent, c in sorted((monitor.planner_counts if monitor else {}).items()):
        planners[agent] = {k: int(c.get(k, 0)) for k in ("fallbacks", "stalls", "rejected")}
        how = ", ".join(f"{k.split('.', 1)[1]} {v}" for k, v in sorted(c.items()) if k.startswith("stalls."))
        print(f"  planner {agent}: fallbacks {planners[agent]['fallbacks']}, stalls {planners[agent]['stalls']}"
              + (f" ({how})" if how else "") + f", rejected states {planners[agent]['rejected']}")
    if s.get("ended") == "planner_died":
        for car, st in s.get("stopped", {}).items():
            print(f"  ended early: {car}'s planner died at sim {st['died_s']:.1f} s; "
                  + (f"{car} braked to a stop at sim {st['stopped_s']:.1f} s, "
                     f"{'safely' if st['safe'] else 'NOT safely (collided or off track)'}"
                     if st.get("stopped_s") is not None else f"{car} did not stop in time"))
    print("RESULT " + json.dumps(dict(s, wall_s=round(wall, 3), events=counts, planners=planners),
                                 separators=(",", ":")))
    sys.stdout.flush()


def print_next_steps(a, children: list[Child]) -> None:
    """Where the recording went and the commands that open it (the bag, the .rrd)."""
    lines = []
    names = {c.name: c for c in children}
    if a.record and "nnod-record" in names:
        bag = Path(a.record)
        if bag.is_file():
            from nnod_msgs_py.bag import BagError, BagReader

            try:
                reader = BagReader(bag)
                n = sum(k for _, k in reader.topics().values())
                complete = reader.truncated is False
            except (BagError, OSError):
                n, complete = 0, False
            lines.append(f"  bag:    {bag} ({n} messages{'' if complete else ', cut short'})")
            if not complete:
                lines.append(f"          repair it first: nnod-bag repair {bag}")
            lines.append(f"          replay it: nnod-replay {bag}   (then e.g. nnod-viz, or any ROS 2 tool)")
            if not a.rerun:
                lines.append(f"          view it: nnod-bag2rerun {bag} {bag.with_suffix('.rrd')} && "
                             f"rerun {bag.with_suffix('.rrd')}")
        else:
            lines.append(f"  bag:    {bag} was not written (see the recorder's log)")
    if a.rerun and "nnod-viz" in names:
        rrd = Path(a.rerun)
        if rrd.is_file():
            lines.append(f"  rerun:  {rrd}")
            lines.append(f"          open it: rerun {rrd}   (the viewer from rerun-sdk, in {Path(sys.executable).parent})")
        else:
            lines.append(f"  rerun:  {rrd} was not written (see the viewer's log)")
    if lines:
        print("Next:\n" + "\n".join(lines), flush=True)


def main(argv=None) -> int:
    a = parse_args(argv)
    cars, doc, per = race_plan(a)
    work = Path(a.work_dir) if a.work_dir else Path(tempfile.mkdtemp(prefix="nnod-race-"))
    work.mkdir(parents=True, exist_ok=True)
    log_dir = Path(a.log_dir) if a.log_dir else None
    if log_dir:
        log_dir.mkdir(parents=True, exist_ok=True)
    summary_file = work / "summary.json"
    summary_file.unlink(missing_ok=True)
    doc["/nnod_sim"]["ros__parameters"]["summary_file"] = str(summary_file)
    params = work / "params.yaml"
    params.write_text(yaml.safe_dump(doc, sort_keys=False))

    env = os.environ.copy()
    if a.domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(a.domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    if "JAX_COMPILATION_CACHE_DIR" not in env:
        from race_sim.jax_setup import cache_dir
        env["JAX_COMPILATION_CACHE_DIR"] = str(cache_dir())
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE") if k in env})

    py = sys.executable
    base = ["--ros-args", "--params-file", str(params)]
    cmds = {"ego_planner": [py, "-m", "nnod_planner.planner_node", *base, "-r", "__node:=ego_planner", *per["ego_planner"]]}
    for name, extra in per.items():
        if name not in ("nnod_sim", "ego_planner"):
            cmds[name] = [py, "-m", "nnod_planner.planner_node", *base, "-r", f"__node:={name}", *extra]
    cmds["nnod_sim"] = [py, "-m", "race_sim.sim_node", *base]
    sim_time = ["--ros-args", "-p", "use_sim_time:=true"]
    for flag, script, opt in ((a.record, "nnod-record", "--output"), (a.rerun, "nnod-viz", "--save")):
        if not flag:
            continue
        exe = _script(script)
        if exe is None:
            print(f"nnod-race: warning: {script} is not installed; {opt} {flag} skipped", file=sys.stderr)
            continue
        extra = ["--track", a.track] if script == "nnod-viz" and a.track else []
        if script == "nnod-record":  # name every topic so the recorder subscribes before the race starts
            from nnod_msgs_py.topics import TOPICS, topic_name
            names = [topic_name(k, c) if spec.per_agent else topic_name(k) for k, spec in TOPICS.items()
                     for c in (cars if spec.per_agent else [None])]
            extra = ["--overwrite", "--topics", *names]
        cmds[script] = [exe, opt, flag, *extra, *sim_time]

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    monitor = Monitor(cars)
    ex = SingleThreadedExecutor()
    ex.add_node(monitor.node)
    children: list[Child] = []
    rc = 0
    handled: set[str] = set()  # dead children already reported
    braking: dict[str, dict] = {}  # car of a dead planner -> {died_s, stopped_s, safe, since}
    outcome: dict = {}
    t0 = time.monotonic()
    interrupted = False

    def on_term(signum, frame):
        raise KeyboardInterrupt

    # Explicit handlers: a launcher started in the background inherits SIGINT ignored, and
    # ignored signals would be inherited by the children too (handled ones reset to default).
    old_term = signal.signal(signal.SIGTERM, on_term)
    old_int = signal.signal(signal.SIGINT, on_term)
    try:
        print(f"nnod-race: domain {env.get('ROS_DOMAIN_ID', '0')}, cars {cars}, params {params}", flush=True)
        rivals = [n for n in cmds if n.endswith("_planner") and n != "ego_planner"]
        # Same policy: the rivals' solve is the ego's compiled program (car and weights are
        # traced), so starting them once the ego planner has compiled lets them load it from
        # the persistent cache instead of compiling it in parallel on the same cores.
        stagger = a.rival == a.ego and a.ego in ("game", "neural_nod") and not a.no_stagger
        pending = rivals if stagger else []

        def start(name):
            children.append(Child(name, cmds[name], env, log_dir))
            print(f"nnod-race: started {name} (pid {children[-1].pid})", flush=True)

        for name in [n for n in cmds if n not in pending and n != "nnod_sim"] + ["nnod_sim"]:
            start(name)
        sim = next(c for c in children if c.name == "nnod_sim")
        ego = next(c for c in children if c.name == "ego_planner")
        while True:
            ex.spin_once(timeout_sec=0.1)
            if pending and (ego.poll() is not None or time.monotonic() - t0 > 300 or any(
                    i.node_name == "ego_planner" for i in monitor.node.get_subscriptions_info_by_topic("/race/state"))):
                for name in pending:
                    start(name)
                pending = []
            if sim.poll() is not None:
                if sim.poll() != 0:
                    print(f"nnod-race: child nnod_sim died (exit code {sim.poll()})", flush=True)
                    monitor.node_died("nnod_sim", sim.poll())
                    rc = 1
                elif braking:  # the race reached its end while a dead planner's car was braking
                    rc, outcome = _braked_outcome(braking, handled)
                break
            dead = [c for c in children if c is not sim and c.poll() is not None and c.name not in handled]
            end_now = False
            for c in dead:
                handled.add(c.name)
                monitor.node_died(c.name, c.poll())
                car = c.name[:-len("_planner")] if c.name.endswith("_planner") else None
                if car in cars and a.on_node_death == "brake":
                    now = monitor.car_state(car)
                    braking[car] = {"died_s": (now[0] if now else 0) / 1e9, "stopped_s": None,
                                    "safe": None, "since": time.monotonic()}
                    print(f"nnod-race: child {c.name} died (exit code {c.poll()}); {car} makes its "
                          f"minimal-risk stop, the race ends when it has stopped (--on-node-death brake)",
                          flush=True)
                else:
                    print(f"nnod-race: child {c.name} died (exit code {c.poll()}); ending the race", flush=True)
                    end_now = True
            if end_now:
                rc = 1
                break
            if braking:
                from nnod_msgs_py.wrappers import CarStatus

                for car, b in braking.items():
                    st = monitor.car_state(car)
                    if b["stopped_s"] is None and st is not None and st[0] / 1e9 > b["died_s"] and st[1] < 0.05:
                        b["stopped_s"] = st[0] / 1e9
                        b["safe"] = not st[2] & (int(CarStatus.COLLIDED) | int(CarStatus.OFF_TRACK))
                        print(f"nnod-race: {car} stopped at sim {b['stopped_s']:.1f} s "
                              f"({'safe' if b['safe'] else 'collided or off track'})", flush=True)
                late = [car for car, b in braking.items() if b["stopped_s"] is None
                        and time.monotonic() - b["since"] > a.stop_timeout]
                if late or all(b["stopped_s"] is not None for b in braking.values()):
                    if late:
                        print(f"nnod-race: {', '.join(late)} did not stop within --stop-timeout "
                              f"{a.stop_timeout} s; ending the race", flush=True)
                    else:
                        print("nnod-race: every car of a dead planner has stopped; ending the race", flush=True)
                    rc, outcome = _braked_outcome(braking, handled)
                    break
            if a.timeout and time.monotonic() - t0 > a.timeout:
                print(f"nnod-race: --timeout {a.timeout} s reached; ending the race", flush=True)
                rc = 1
                break
        end = time.monotonic() + 0.3  # the sim's last messages
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
    except KeyboardInterrupt:
        interrupted = True
        print("nnod-race: interrupted; stopping the children", flush=True)
        rc = 130
    finally:
        stop_all(children)
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)
        wall = time.monotonic() - t0
        summary = None
        if summary_file.is_file():
            try:
                summary = json.loads(summary_file.read_text())
                summary["source"] = "sim summary"
            except ValueError:
                summary = None
        if summary is None:
            summary = monitor.summary_from_states()
        if summary is not None:
            if handled and not outcome:
                outcome = {"ended": "node_died", "dead_nodes": sorted(handled)}
            summary.update(outcome)
        if not interrupted or summary is not None:
            print_summary(summary, a, wall, monitor)
        print_next_steps(a, children)
        for c in children:
            if c.poll() not in (0, None, -signal.SIGINT) and c.name != "nnod_sim" and rc == 0:
                print(f"nnod-race: note: {c.name} exited with {c.poll()} on shutdown", flush=True)
        monitor.node.destroy_node()
        rclpy.shutdown()
    return rc


if __name__ == "__main__":
    sys.exit(main())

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

Here: the arguments, the race plan (params YAML, per-child overrides) and the supervision loop;
the children are `launch_children`, the launcher's node `launch_monitor`, the printed result
`launch_summary`.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import tempfile
import time
from pathlib import Path

import yaml

from .defaults import SCENARIO_STALL_STOP
from .launch_children import Child, find_script, stop_all
from .launch_monitor import Monitor
from .launch_summary import braked_outcome, print_next_steps, print_summary
from .planner_core import POLICIES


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


def track_length(name: str | None) -> float | None:
    """Lap length (m) of track `name` (None: the sim's default track); None if it does not load."""
    from race_sim.track import load_track

    try:
        return float(load_track(name or "default").length)
    except (OSError, ValueError):
        return None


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
        args = ["-p", f"agent:={r}", "-p", f"policy:={a.rival}", "-p", "contact_guard:=0.0",  # as nnod-eval's rival
                "-p", f"stall_stop:={SCENARIO_STALL_STOP}"]
        if a.rival_block_weight is not None:
            args += ["-p", f"block_weight:={a.rival_block_weight}"]
        per[f"{r}_planner"] = args
    return cars, doc, per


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
        exe = find_script(script)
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
                    rc, outcome = braked_outcome(braking, handled)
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
                    rc, outcome = braked_outcome(braking, handled)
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
            summary = monitor.summary_from_states(track_length(a.track))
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

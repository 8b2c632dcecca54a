"""Helpers for the ROS integration tests: start node processes in their own process groups and
always kill them, and an in-process listener/publisher on its own rclpy context.

Isolation: every child gets the test run's ROS_DOMAIN_ID (tests/conftest.py sets one per run)
and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; so does the listener (same process env).
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def ros_env(**extra) -> dict:
    """Environment for child nodes (domain and discovery of this test run, JAX cache)."""
    env = os.environ.copy()
    env.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env.setdefault("JAX_COMPILATION_CACHE_DIR", str(ROOT / ".cache" / "jax"))
    env["PYTHONUNBUFFERED"] = "1"
    env.update({k: str(v) for k, v in extra.items()})
    return env


def script(name: str) -> str:
    """Path of a console script of this venv (installed with pip -e)."""
    path = BIN / name
    assert path.exists(), f"{name} is not installed in {BIN}; run pip install -e for its package"
    return str(path)


class NodeProcess:
    """A child process in its own process group, output to a log file; a context manager that
    always stops it (SIGINT, SIGTERM, SIGKILL)."""

    def __init__(self, name: str, cmd: list[str], log_dir: Path, env: dict | None = None):
        self.name, self.cmd = name, cmd
        self.log_path = Path(log_dir) / f"{name}.log"
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(cmd, env=env or ros_env(), stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)

    def __enter__(self) -> "NodeProcess":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None

    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def kill(self, sig=signal.SIGKILL) -> None:
        if self.alive:
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                pass

    def wait(self, timeout: float) -> int:
        return self.proc.wait(timeout=timeout)

    def stop(self, grace: float = 5.0) -> int | None:
        for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 3.0), (signal.SIGKILL, 5.0)):
            if not self.alive:
                break
            self.kill(sig)
            try:
                self.proc.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                pass
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        self._log.close()
        return self.proc.poll()


def run(cmd: list[str], timeout: float, log_dir: Path, name: str, env: dict | None = None) -> tuple[int, str]:
    """Run a command to completion (killed with its group on timeout): (returncode, output)."""
    with NodeProcess(name, cmd, log_dir, env) as p:
        try:
            rc = p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.stop()
            raise AssertionError(f"{name} did not finish in {timeout} s:\n{p.output()[-4000:]}")
        return rc, p.output()


def stamp_ns(msg) -> int:
    """The header stamp of a message, in integer nanoseconds."""
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def kill_launcher_child(race: NodeProcess, child: str, timeout: float, tail: int) -> tuple[dict, int]:
    """SIGKILL the child `child` of a running nnod-race and wait for the launcher to exit.
    Returns ({child name: pid} from the launcher's "started NAME (pid N)" lines, which must
    include the sim and both planners; the launcher's exit code). Fails with the last `tail`
    characters of its output if it is still running after `timeout` s."""
    pids = {n: int(p) for n, p in re.findall(r"started (\S+) \(pid (\d+)\)", race.output())}
    assert {"nnod_sim", "ego_planner", "rival_planner"} <= set(pids)
    os.kill(pids[child], signal.SIGKILL)
    try:
        return pids, race.wait(timeout)
    except subprocess.TimeoutExpired:
        raise AssertionError(race.output()[-tail:])


def assert_exited(pids: dict) -> None:
    """Every process of {name: pid} has exited."""
    for name, pid in pids.items():
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        raise AssertionError(f"{name} (pid {pid}) is still running")


class Listener:
    """An rclpy node in this process (own context, spun in a thread) that stores messages.

    topics: {topic: (msg type, QoS profile)}; messages land in `msgs[topic]` as (receive
    monotonic time, msg). `publisher(topic, type)` for sending test messages."""

    def __init__(self, topics: dict, name: str = "test_listener"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node(name, context=self.ctx)
        self.msgs: dict[str, list] = defaultdict(list)
        self._lock = threading.Lock()
        for topic, (typ, qos) in topics.items():
            self.node.create_subscription(typ, topic, lambda m, t=topic: self._store(t, m), qos)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while self.ctx.ok():
            try:
                self.ex.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - context shut down under us
                break

    def _store(self, topic, msg):
        with self._lock:
            self.msgs[topic].append((time.monotonic(), msg))

    def get(self, topic) -> list:
        with self._lock:
            return [m for _, m in self.msgs[topic]]

    def sim_diagnostics(self) -> dict:
        """{key: value} of the newest "nnod_sim" status on /diagnostics ({} before one)."""
        for m in reversed(self.get("/diagnostics")):
            for s in m.status:
                if s.name == "nnod_sim":
                    return {k.key: k.value for k in s.values}
        return {}

    def publisher(self, topic, typ, qos=10):
        return self.node.create_publisher(typ, topic, qos)

    def wait_for(self, pred, timeout: float, what: str, poll: float = 0.05, alive=()):
        """Wait until pred() is truthy (returns its value); fail with `what` on timeout or
        when a process in `alive` exits."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            v = pred()
            if v:
                return v
            for p in alive:
                assert p.alive, f"{p.name} exited ({p.proc.poll()}) while waiting for {what}:\n{p.output()[-3000:]}"
            time.sleep(poll)
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def close(self):
        try:
            self.ex.shutdown(timeout_sec=1.0)
        except Exception:  # noqa: BLE001
            pass
        if self.ctx.ok():
            self.ctx.shutdown()
        self._thread.join(timeout=2.0)
        self.node.destroy_node()

    def __enter__(self) -> "Listener":
        return self

    def __exit__(self, *exc):
        self.close()

"""nnod-race's children: plain processes, each in its own process group, and how they stop
(SIGINT, then SIGTERM, then SIGKILL, waiting between).
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path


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


def find_script(name: str) -> str | None:
    """A console script next to this interpreter, else on PATH."""
    local = Path(sys.executable).parent / name
    return str(local) if local.exists() else shutil.which(name)

"""The simulator's tick schedule and control bookkeeping, pure Python (no JAX, no ROS).

Tick k of a sim at sim_hz has stamp k * 1e9 // sim_hz ns; control ticks are those on the 10 Hz
grid (every sim_hz / CONTROL_HZ sim ticks). The sim node asks these functions when to step:
  startup   hold t = 0 until every car has sent its first control, or startup_timeout passed
            (`startup_gate`);
  lockstep  at a control tick, wait until every active car has sent a control stamped with
            that tick, or lockstep_timeout passed (then stop waiting for the silent ones:
            `lockstep_gate`);
  real time one tick per period wall s, never catching up more than 1 s (`pace`);
which control each car drives with (`stale_reason`: none, or why it brakes), and what a
control message that passed the checks is to the accounting (`control_verdict`, `lost_between`),
`ControlLedger` keeps that accounting, and `diagnostic_values` is what the sim reports of it on
/diagnostics. `check_params` checks the
sim's parameters (race_sim/config/sim.yaml) first.
"""
from __future__ import annotations

import math
from typing import Sequence

from nnod_msgs_py.topics import topic_name

from .timing import CONTROL_HZ

LOST_GAP_MAX = 10**6  # a larger jump in publication sequence numbers is another publisher
CATCH_UP_S = 1.0  # real time: further behind than this, the schedule restarts from now


def check_params(p: dict) -> None:
    """Raise ValueError for sim parameters (flattened sim.yaml) the schedule cannot run with:
    sim_hz not a positive multiple of CONTROL_HZ, car names not unique or not valid topic
    tokens, a negative or non-finite duration or timeout."""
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


def stamp_ns(k: int, sim_hz: int) -> int:
    """Stamp (ns) of sim tick k."""
    return k * 10**9 // sim_hz


def grid_tick(k: int, sub_steps: int) -> int:
    """The last control tick at or before sim tick k (sub_steps sim ticks per control tick)."""
    return k - k % sub_steps


def end_tick(duration_s: float, sim_hz: int) -> int | None:
    """The tick at which a race of duration_s sim s ends (None: 0 = forever)."""
    return int(round(duration_s * sim_hz)) if duration_s > 0 else None


def diagnostics_due(k: int, sub_steps: int, period_s: float) -> bool:
    """Whether tick k publishes diagnostics: on every control tick whose index is a multiple
    of period_s (s, at least one control period)."""
    period = max(1, int(round(period_s * CONTROL_HZ)))
    return k % sub_steps == 0 and (k // sub_steps) % period == 0


def startup_gate(fresh: Sequence[bool], waited_s: float, timeout_s: float) -> tuple[bool, list[int]]:
    """(started, missing): the race starts once every car has a control for t = 0 (fresh) or
    after timeout_s wall s of waiting; missing are the cars without one (they are not waited
    for in lockstep and brake)."""
    if all(fresh) or waited_s > timeout_s:
        return True, [i for i, f in enumerate(fresh) if not f]
    return False, []


def lockstep_gate(on_grid: bool, fresh: Sequence[bool], active: Sequence[bool], waited_s: float,
                  timeout_s: float) -> tuple[bool, list[int]]:
    """(step, dropped): off the control grid a lockstep sim steps at once; on it, when every
    active car has sent a control for this tick (fresh), or after timeout_s wall s of waiting,
    when the still silent active cars are dropped (not waited for until they answer again)."""
    if not on_grid:
        return True, []
    waiting = [i for i in range(len(fresh)) if active[i] and not fresh[i]]
    if not waiting:
        return True, []
    if waited_s > timeout_s:
        return True, waiting
    return False, []


def pace(now: float, next_wall: float, period: float) -> tuple[bool, float]:
    """Real time: (step, next_wall) at wall time now (s) for a tick due at next_wall, one
    every period wall s; a schedule more than CATCH_UP_S behind restarts from now."""
    if now < next_wall:
        return False, next_wall
    next_wall += period
    if now - next_wall > CATCH_UP_S:
        next_wall = now
    return True, next_wall


def stale_reason(control_stamp_ns: int | None, now_ns: int, grid_ns: int, lockstep: bool,
                 timeout_ns: int) -> str | None:
    """Why a car whose latest valid control has stamp control_stamp_ns (None: none yet)
    brakes at sim time now_ns (control tick grid_ns), or None if it drives with that control:
    in lockstep it must be for this control tick; always it must be at most timeout_ns old."""
    if control_stamp_ns is None:
        return "no control received"
    if lockstep and control_stamp_ns != grid_ns:
        return f"no control for t = {grid_ns / 1e9:.1f} s within lockstep_timeout"
    if now_ns - control_stamp_ns > timeout_ns:
        return f"latest control is {(now_ns - control_stamp_ns) / 1e9:.2f} s old"
    return None


def lost_between(last_seq: int | None, seq: int) -> int | None:
    """Messages lost between publication sequence numbers last_seq and seq of one publisher
    (0 when seq follows last_seq); None when there is nothing to count: the first message, a
    step back or a jump beyond LOST_GAP_MAX (another publisher or a restart)."""
    if last_seq is not None and last_seq < seq <= last_seq + LOST_GAP_MAX:
        return seq - last_seq - 1
    return None


def control_verdict(held_stamp_ns: int | None, held_applied: bool, stamp_ns: int) -> str:
    """What a valid control stamped stamp_ns is, given the held one (its stamp, None if none,
    and whether a tick used it): "out_of_order" (older than the held one: dropped, the held one
    stays), "repeated" (the same stamp again), "superseded" (replaces a held control no tick
    used) or "new"; all but out_of_order are accepted and become the held control."""
    if held_stamp_ns is None:
        return "new"
    if stamp_ns < held_stamp_ns:
        return "out_of_order"
    if stamp_ns == held_stamp_ns:
        return "repeated"
    return "new" if held_applied else "superseded"


class ControlLedger:
    """The control accounting of every car, fed every control message (what each count means:
    nnod-sim's docstring): counts per car ({key: n}), rejections per car, whether the held
    control was used by a tick, the publishers' last sequence numbers, and which reasons were
    logged this episode (each is logged the first time, a rejection also every 100th)."""

    def __init__(self, n_cars: int):
        self.counts = [dict() for _ in range(n_cars)]
        self.rejected = [0] * n_cars
        self.applied = [True] * n_cars
        self.last_seq: list = [None] * n_cars
        self.logged: set = set()  # (car index, reason) logged this episode

    def count(self, i: int, key: str, n: int = 1) -> None:
        self.counts[i][key] = self.counts[i].get(key, 0) + n

    def new_episode(self) -> None:
        """A reset: every reason is logged again."""
        self.logged = set()

    def received(self, i: int, seq) -> None:
        """A message arrived from car i's publisher with sequence number seq (None: unknown):
        counted, and the messages lost since the last one."""
        self.count(i, "received")
        if isinstance(seq, int):
            lost = lost_between(self.last_seq[i], seq)
            if lost is not None:
                self.count(i, "lost", lost)
            self.last_seq[i] = seq  # a step back: another publisher or a restart (not counted)

    def reject(self, i: int, reason: str) -> int | None:
        """Count a rejected control (reason: bad_layout, non_finite, future_stamp, unreadable);
        returns how many of this kind car i sent when it is to be logged, else None."""
        self.rejected[i] += 1
        self.count(i, "rejected")
        self.count(i, f"rejected.{reason}")
        r = self.counts[i][f"rejected.{reason}"]
        if (i, reason) not in self.logged or r % 100 == 0:
            self.logged.add((i, reason))
            return r
        return None

    def accept(self, i: int, held_stamp_ns: int | None, stamp_ns: int) -> tuple[str, bool]:
        """A valid control of car i stamped stamp_ns, the held one stamped held_stamp_ns:
        (`control_verdict`, whether to log it); all but out_of_order replace the held one."""
        verdict = control_verdict(held_stamp_ns, self.applied[i], stamp_ns)
        if verdict == "out_of_order":
            self.count(i, "dropped")
            self.count(i, "dropped.out_of_order")
            log = (i, "out_of_order") not in self.logged
            self.logged.add((i, "out_of_order"))
            return verdict, log
        self.count(i, "accepted")
        if verdict != "new":
            self.count(i, verdict)
        self.applied[i] = self.applied[i] and verdict == "repeated"
        return verdict, False

    def used(self, i: int) -> None:
        """A tick drove car i with its held control."""
        self.applied[i] = True


def diagnostic_values(ticks: int, sim_s: float, wall_s: float, cars: Sequence[str], rejected: Sequence[int],
                      counts: Sequence[dict], stale_events: int, stale: Sequence[bool],
                      lockstep: bool) -> list[tuple[str, object]]:
    """The key-values of the sim's /diagnostics status after `ticks` ticks (sim_s sim s,
    wall_s wall s since the start; 0: not started): ticks, sim time, rejected controls in all
    and per car, the control accounting (counts per car: {key: n}) in total
    (``controls.<key>``) and per car (``controls.<car>.<key>``), stale events, the cars
    braking on stale controls, the real-time factor and the mode."""
    kv = [("ticks", ticks), ("sim_time_s", f"{sim_s:.3f}"), ("rejected_controls", sum(rejected))]
    kv += [(f"rejected_controls/{c}", r) for c, r in zip(cars, rejected)]
    keys = sorted({k for c in counts for k in c})
    kv += [(f"controls.{k}", sum(c.get(k, 0) for c in counts)) for k in keys]
    kv += [(f"controls.{car}.{k}", c.get(k, 0)) for car, c in zip(cars, counts) for k in keys]
    kv += [("stale_events", stale_events), ("stale_cars", ",".join(c for c, s in zip(cars, stale) if s)),
           ("real_time_factor", f"{sim_s / wall_s:.3f}" if wall_s > 0 else "nan"),
           ("mode", "lockstep" if lockstep else "real_time")]
    return kv

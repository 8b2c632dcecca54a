"""The simulator's tick schedule and control bookkeeping, pure Python (no JAX, no ROS).

Tick k of a sim at sim_hz has stamp k * 1e9 // sim_hz ns; control ticks are those on the 10 Hz
grid (every sim_hz / CONTROL_HZ sim ticks). The sim node asks these functions when to step:
  startup   hold t = 0 until every car has sent its first control, or startup_timeout passed
            (`startup_gate`);
  lockstep  at a control tick, wait until every active car has sent a control stamped with
            that tick, or lockstep_timeout passed (then stop waiting for the silent ones:
            `lockstep_gate`);
  real time one tick per period wall s, never catching up more than 1 s (`pace`);
and which control each car drives with (`stale_reason`: none, or why it brakes), and what a
control message that passed the checks is to the accounting (`control_verdict`, `lost_between`).
"""
from __future__ import annotations

from typing import Sequence

from .timing import CONTROL_HZ

LOST_GAP_MAX = 10**6  # a larger jump in publication sequence numbers is another publisher
CATCH_UP_S = 1.0  # real time: further behind than this, the schedule restarts from now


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

"""Race bookkeeping on the host (numpy, no JAX, no ROS): what a race step means as events.

One source for the sim node, the endurance lap and any headless tool that reports a race as
events: the rising edges of collision and off-track flags, overtakes, lap counts and times, the
ego's first-lap time interpolated within the tick that completes it, and the respawn events of
`race.respawn_passed`. An event is a tuple (type, cars, detail): the type of
nnod_msgs_py.wrappers.EVENT_TYPES, the car names it concerns, and a JSON-able dict.

`Tally` is the bookkeeping of one episode (from a start or a reset); `after_step` and
`after_respawn` return the next tally and the events, in the order the sim publishes them.
"""
from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np


def lap_fraction(progress_before, progress_after, length):
    """Where in a tick a car's progress reached `length` (m, one lap): the fraction in (0, 1]
    of the tick (linear interpolation), for a lap time (k + fraction) dt of tick k. Works on
    floats and arrays alike."""
    return (length - progress_before) / np.maximum(progress_after - progress_before, 1e-9)


def rising(now, before):
    """Rising edges of a flag (bool arrays or lists): set now, not set before."""
    return np.asarray(now, bool) & ~np.asarray(before, bool)


class Tally(NamedTuple):
    """One episode's bookkeeping, per car where a tuple."""

    collision: tuple  # bool: in overlap after the last step (for edges)
    off_track: tuple  # bool: completely off after the last step (for edges)
    laps: tuple  # int: start/finish crossings
    last_lap_ns: tuple  # int | None: stamp of the last crossing
    t0_ns: int  # stamp of the episode's start
    lap_done_ns: int | None = None  # when the ego's progress first reached one lap length


def new_tally(n_cars: int, t0_ns: int) -> Tally:
    """The bookkeeping of an episode starting at stamp t0_ns (ns) with n_cars cars."""
    return Tally((False,) * n_cars, (False,) * n_cars, (0,) * n_cars, (None,) * n_cars, int(t0_ns))


def after_step(tally: Tally, names: Sequence[str], progress_before: Sequence[float], state, events, e,
               tick_start_ns: int, now_ns: int, length: float, sim_hz: int) -> tuple[Tally, list]:
    """Events of one race step and the tally after it.

    state: the race.RaceState after the step (numpy), events: its race.StepEvents, e [N] the
    cars' lateral offsets (m), progress_before [N] (m) the progress before the step; the step
    ran from stamp tick_start_ns to now_ns, 1 / sim_hz s. Events, in this order: one collision listing every
    car that just collided; off_track per car (s, e); overtake per passed rival (the ego and
    it; overtakes so far); lap per crossing car (lap count, time since the episode start,
    time since its previous crossing or None)."""
    out = []
    coll, off = np.asarray(events.collision), np.asarray(events.off_track)
    new_coll = [names[i] for i in np.nonzero(rising(coll, tally.collision))[0]]
    if new_coll:
        out.append(("collision", new_coll, {}))
    for i in np.nonzero(rising(off, tally.off_track))[0]:
        out.append(("off_track", [names[i]], dict(s=float(state.s[i]), e=float(e[i]))))
    for j in np.nonzero(np.asarray(events.overtake))[0]:
        out.append(("overtake", [names[0], names[j]], dict(overtakes=int(state.overtakes[j]))))
    laps, last = list(tally.laps), list(tally.last_lap_ns)
    for i in np.nonzero(np.asarray(events.lap))[0]:
        laps[i] += 1
        lap_t = None if last[i] is None else (now_ns - last[i]) / 1e9
        last[i] = now_ns
        out.append(("lap", [names[i]], dict(lap=laps[i], time_s=(now_ns - tally.t0_ns) / 1e9, lap_time_s=lap_t)))
    done = tally.lap_done_ns
    if done is None and float(state.progress[0]) >= length:
        frac = lap_fraction(float(progress_before[0]), float(state.progress[0]), length)
        done = tick_start_ns + int(round(frac * 1e9 / sim_hz))
    return Tally(tuple(coll.tolist()), tuple(off.tolist()), tuple(laps), tuple(last), tally.t0_ns, done), out


def after_respawn(tally: Tally, names: Sequence[str], moved, position: float, gap: float) -> tuple[Tally, list]:
    """Events of `race.respawn_passed` (moved [N] bool: which cars it relocated, to track
    position `position` m, `gap` m ahead of the ego) and the tally after it: a relocated car's
    collision and off-track edges start afresh."""
    coll, off = list(tally.collision), list(tally.off_track)
    out = []
    for j in np.nonzero(np.asarray(moved))[0]:
        coll[j] = off[j] = False
        out.append(("respawn", [names[j]], dict(reason="passed", position=position, gap=gap)))
    return tally._replace(collision=tuple(coll), off_track=tuple(off)), out


def lap_time_s(tally: Tally) -> float | None:
    """The ego's first lap time (s since the episode start), None before it has driven one."""
    return None if tally.lap_done_ns is None else (tally.lap_done_ns - tally.t0_ns) / 1e9


def race_summary(outcome, tally: Tally, progress, cars: Sequence[str], track: str, seed: int, lockstep: bool,
                 ticks: int, sim_s: float, wall_s: float, rejected: Sequence[int], stale_events: int) -> dict:
    """The sim's end-of-race summary (JSON-able): the race (cars, track, seed, mode, sim and
    wall time, ticks, real-time factor), the paper's outcomes (`outcome`: a race.RaceOutcome,
    numpy), the ego's lap time, laps and progress (m) per car, rejected controls per car and
    stale-control events."""
    o = outcome
    return dict(
        cars=list(cars), track=track, seed=seed, mode="lockstep" if lockstep else "real_time", sim_time_s=sim_s,
        ticks=ticks, wall_s=round(wall_s, 3), real_time_factor=round(sim_s / wall_s, 3) if wall_s > 0 else None,
        safe=bool(o.safe), overtook=bool(o.overtook), leading_distance_m=float(o.leading_distance),
        collided=bool(o.collided), off_track=bool(o.off_track), overtakes=int(o.overtakes),
        lap_time_s=lap_time_s(tally), laps=list(tally.laps), progress_m=[float(x) for x in progress],
        rejected_controls=dict(zip(cars, rejected)), stale_events=stale_events,
    )

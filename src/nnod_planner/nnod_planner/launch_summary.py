"""What nnod-race prints at the end: the result (the summary line and `RESULT {json}`), the
outcome of a race that ended while dead planners' cars braked, and where the recording went.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from .launch_children import Child
from .launch_monitor import Monitor


def braked_outcome(braking: dict, dead: set) -> tuple[int, dict]:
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

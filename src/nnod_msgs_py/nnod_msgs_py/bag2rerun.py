"""nnod-bag2rerun: convert a race bag to a rerun recording, offline (no ROS graph).

    nnod-bag2rerun BAG OUT.rrd [--track SPEC]

Reads the bag with ``BagReader`` (a truncated bag up to its last complete chunk), logs every
registry topic it can draw with ``viz.RaceViz`` (plans on their bag log time, everything else
on its header stamp; timeline ``sim_time``) and the track of ``--track`` (a
``race_sim.track.load_track`` spec), and writes OUT.rrd with ``viz.default_blueprint()``.
Deterministic: no wall-clock timelines, recording id derived from the bag's file name.
Exit 0, or 1 with a message for a missing, corrupt or empty bag (no messages), a file that
is not an MCAP bag (e.g. the magic followed by garbage), or an unknown track; nothing is
written then.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

from .bag import BagError, BagReader, reported_truncation
from .topics import find_topic


def convert(bag: Path | str, out: Path | str, track: str | None = None) -> dict[str, int]:
    """Write ``out`` (.rrd) from ``bag``; returns {topic: messages logged}. Raises BagError."""
    import rerun as rr  # rerun (and viz, which imports it) only to convert: --help and errors stay fast

    from .viz import RaceViz, default_blueprint, log_track_spec, make_recording

    reader = BagReader(bag)
    topics = reader.topics()
    if not any(n for _, n in topics.values()):
        raise BagError(f"{bag}: holds no messages")
    agents = sorted({found[2] for t in topics if (found := find_topic(t)) and found[0] == "opinion"})
    rec = make_recording(recording_id=f"bag:{Path(bag).name}", wall_timelines=False)
    rec.set_sinks(rr.FileSink(str(out)), default_blueprint=default_blueprint(agents))
    viz = RaceViz(rec)
    logged: dict[str, int] = {}
    try:
        if track is not None:
            log_track_spec(viz, track)
        for m in reader.messages():
            if viz.log_message(m.topic, m.msg, m.log_time_ns):
                logged[m.topic] = logged.get(m.topic, 0) + 1
    finally:
        rec.flush()
        rec.disconnect()
    if viz.errors:
        print(viz.error_summary(), file=sys.stderr)
    return logged


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="nnod-bag2rerun",
                                description="Convert a race bag (MCAP) to a rerun .rrd recording.")
    p.add_argument("bag", metavar="BAG", help="MCAP bag (e.g. from nnod-record)")
    p.add_argument("out", metavar="OUT.rrd", help="rerun recording to write (overwritten)")
    p.add_argument("--track", metavar="SPEC", help="track to draw: default, thunderhill, a TUMFTM name or a CSV")
    return p


def run(a: argparse.Namespace) -> int:
    """Convert a.bag to a.out and print what was logged; 1 with a message on a bad bag or track."""
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    try:
        with reported_truncation("nnod-bag2rerun: warning: "):
            logged = convert(a.bag, a.out, a.track)
    except (BagError, ValueError) as exc:  # TrackError is a ValueError
        print(f"nnod-bag2rerun: error: {exc}", file=sys.stderr)
        return 1
    per = ", ".join(f"{t} {n}" for t, n in sorted(logged.items())) or "nothing drawable"
    print(f"nnod-bag2rerun: {sum(logged.values())} messages to {a.out} ({per})")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())

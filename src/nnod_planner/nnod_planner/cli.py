"""Small helpers shared by the headless command-line tools (nnod-headless-race, nnod-eval,
nnod-endurance): the track or a clear error, and the one-line summary plus optional JSON."""
from __future__ import annotations

import json
import sys


def load_track_or_none(prog: str, name: str):
    """race_sim.track.load_track(name), or None after printing `prog: <error>` to stderr."""
    from race_sim.track import TrackError, load_track

    try:
        return load_track(name)
    except TrackError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return None


def emit_summary(out: dict, json_path: str | None = None) -> None:
    """Print `key=value ...` on one line; also write `out` as JSON to json_path if given."""
    print(" ".join(f"{k}={v}" for k, v in out.items()))
    if json_path:
        with open(json_path, "w") as f:
            json.dump(out, f, indent=2)

"""Race tracks: loading by name or file, and (re-exported) the Track and its Frenet map.

`load_track` builds a Track (race_sim.track_build) from the built-in default track, a seeded
random circuit, a named real track shipped with race_sim or a CSV file; the Track type and its
pure-JAX queries (frenet, lookup, to_xy, ...) live in race_sim.track_geometry and are
re-exported here, so `from race_sim import track as trk` gives the whole track API.
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from .reference import speed_profile  # noqa: F401 - re-exported (part of the track API)
from .track_build import MIN_POINTS, TrackError, assemble, default_arrays, from_points, random_arrays
from .track_geometry import (Track, TrackPoint, edges, frenet, frenet_pose, host_jit, lookup, to_xy,  # noqa: F401 - re-exported
                             wrap_angle, wrap_ds)

__all__ = [
    "Track", "TrackPoint", "TrackError", "load_track", "known_tracks", "tracks_dir",
    "frenet", "frenet_pose", "lookup", "to_xy", "wrap_ds", "wrap_angle", "edges",
    "speed_profile",
]

# ----------------------------------------------------------------------------------------
# Files and names.
# ----------------------------------------------------------------------------------------

_TH_COLS = ("refline/x", "refline/y", "refline/v", "inner_edge/x", "inner_edge/y",
            "outer_edge/x", "outer_edge/y")
_TUM_COLS = ("x_m", "y_m", "w_tr_right_m", "w_tr_left_m")
_RACE_COLS = ("x_m", "y_m")


PACKAGED_TRACKS = Path(__file__).resolve().parent / "tracks"


def tracks_dir() -> Path | None:
    """The folder of real tracks: $NNOD_TRACKS_DIR when set (it replaces the shipped ones),
    else the tracks shipped as race_sim package data (`race_sim/tracks/`: Thunderhill and
    five TUMFTM circuits, licences and sources in its README). None when neither exists."""
    env = os.environ.get("NNOD_TRACKS_DIR")
    if env:
        return Path(env)
    return PACKAGED_TRACKS if PACKAGED_TRACKS.is_dir() else None


def _named_files() -> dict[str, Path]:
    """{name: CSV path} of the named real tracks in `tracks_dir()`: "thunderhill" and every
    TUMFTM circuit (tumftm/NAME.csv, its NAME_raceline.csv is read alongside)."""
    root = tracks_dir()
    out: dict[str, Path] = {}
    if root is None:
        return out
    th = root / "thunderhill" / "thunderhill_track.csv"
    if th.is_file():
        out["thunderhill"] = th
    for p in sorted((root / "tumftm").glob("*.csv")):
        if not p.stem.endswith("_raceline"):
            out[p.stem] = p
    return out


def known_tracks() -> list[str]:
    """Names `load_track` accepts (besides CSV paths)."""
    return ["default", *_named_files()]


def _read_csv(path: Path, header_cols: tuple[str, ...] | None = None):
    """(header columns, [(line number, fields)]) of a CSV; the header may start with '#'."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise TrackError(f"{path}: no such track file") from None
    except OSError as exc:
        raise TrackError(f"{path}: cannot read: {exc}") from exc
    header, rows = None, []
    for no, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        if header is None:
            header = (no, [c.strip() for c in line.strip().lstrip("#").split(",")])
            continue
        rows.append((no, line.split(",")))
    if header is None:
        raise TrackError(f"{path}: empty file")
    return header, rows


def _columns(path, header, rows, names, positive=()):
    """float64 [N, len(names)] of the named columns, validated line by line."""
    no_h, cols = header
    where = [cols.index(n) for n in names]
    out = np.empty((len(rows), len(names)))
    for r, (no, fields) in enumerate(rows):
        if len(fields) != len(cols):
            raise TrackError(f"{path}, line {no}: expected {len(cols)} columns, got {len(fields)}")
        for c, (name, w) in enumerate(zip(names, where)):
            cell = fields[w].strip()
            try:
                v = float(cell)
            except ValueError:
                raise TrackError(f"{path}, line {no}: column {name!r}: not a number: {cell!r}") \
                    from None
            if not math.isfinite(v):
                raise TrackError(f"{path}, line {no}: column {name!r}: not finite: {cell!r}")
            if name in positive and v <= 0.0:
                raise TrackError(f"{path}, line {no}: column {name!r}: width must be > 0, got {v}")
            out[r, c] = v
    if len(rows) < MIN_POINTS:
        raise TrackError(f"{path}: too few points ({len(rows)}, need >= {MIN_POINTS})")
    return out


def _load_csv(path: Path, *, ds, grid_cell, smoothing) -> Track:
    header, rows = _read_csv(path)
    no_h, cols = header
    kw = dict(ds=ds, grid_cell=grid_cell, smoothing=smoothing, src=str(path))
    if all(c in cols for c in _TH_COLS):
        a = _columns(path, header, rows, _TH_COLS)
        inner, outer = a[:, 3:5], a[:, 5:7]
        # Driven counter-clockwise: inner edge on the left.
        return from_points(0.5 * (inner + outer), inner, outer, a[:, 0:2], **kw)
    if tuple(cols) == _TUM_COLS:
        a = _columns(path, header, rows, _TUM_COLS, positive=("w_tr_right_m", "w_tr_left_m"))
        p = a[:, :2]
        t = np.roll(p, -1, axis=0) - np.roll(p, 1, axis=0)
        n = np.stack([-t[:, 1], t[:, 0]], axis=1)
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        left, right = p + a[:, 3:4] * n, p - a[:, 2:3] * n
        race = None
        race_path = path.with_name(path.stem + "_raceline.csv")
        if race_path.is_file():
            rh, rr = _read_csv(race_path)
            if tuple(rh[1]) != _RACE_COLS:
                raise TrackError(f"{race_path}, line {rh[0]}: unknown racing-line header "
                                 f"{','.join(rh[1])!r}, expected '# x_m,y_m'")
            race = _columns(race_path, rh, rr, _RACE_COLS)
        return from_points(p, left, right, race, **kw)
    raise TrackError(
        f"{path}, line {no_h}: unknown header {','.join(cols)!r}; expected a Thunderhill CSV "
        f"(s,kappa,dt,refline/x,...) or TUMFTM '# x_m,y_m,w_tr_right_m,w_tr_left_m'")


def load_track(spec: str | os.PathLike = "default", *, ds: float = 1.0, grid_cell: float = 2.0,
               smoothing: float = 5.0) -> Track:
    """Load a track and resample it every ~ds metres (ds is adjusted so M * ds = length).

    spec: "default" (the built-in circuit, `race_sim.default_track`), "random:SEED" (a
    seeded random circuit, `race_sim.circuits`), "thunderhill", a
    TUMFTM name ("Monza", "Spa", ...; case-insensitive) from `tracks_dir()`, or a CSV path.
    CSV formats (detected from the header line):
      * Thunderhill (s,kappa,dt,refline/x,...): centre = midpoint of inner/outer edge, inner
        edge on the left (driven counter-clockwise), given racing line = refline (its
        surveyed speeds refline/v are a real car's and are not used).
      * TUMFTM `# x_m,y_m,w_tr_right_m,w_tr_left_m`, with NAME_raceline.csv (`# x_m,y_m`)
        beside it as the given racing line if present.
    Centre and given racing lines are fitted with periodic cubic splines (penalised
    regression with a ~smoothing-metre smoothing length; the widths are re-measured from the
    edges to the fitted centre line). The racing line e_race is the minimum-curvature line
    within RACE_MARGIN of the edges, kept near the given line if there is one, and v_ref is
    its feasible speed profile for the car (`race_sim.reference`), kappa_race its curvature;
    lane_in / lane_out how far the passing lanes may leave the racing line towards their edge
    midpoints and stay drivable (`reference.lane_fraction`). grid_cell (m) sets the
    lookup grid used by `frenet`.
    Raises TrackError (a ValueError) naming the file (and line) on any problem.
    """
    if ds <= 0 or grid_cell <= 0:
        raise ValueError("ds and grid_cell must be positive")
    if isinstance(spec, str) and spec.lower() == "default":
        arrays = default_arrays(float(ds))
        return assemble(*arrays, grid_cell=grid_cell)
    if isinstance(spec, str) and spec.lower().startswith("random:"):
        try:
            seed = int(spec.split(":", 1)[1])
        except ValueError:
            raise TrackError(f"{spec!r}: expected random:SEED with an integer seed") from None
        return assemble(*random_arrays(seed, float(ds)), grid_cell=grid_cell)
    s = os.fspath(spec)
    looks_like_path = (not isinstance(spec, str) or s.lower().endswith(".csv")
                       or os.sep in s or "/" in s)
    if not looks_like_path:
        named = {k.lower(): v for k, v in _named_files().items()}
        if s.lower() not in named:
            where = tracks_dir()
            hint = "" if where else " (real-track folder not found; set NNOD_TRACKS_DIR)"
            raise TrackError(f"{s!r}: unknown track name; known: "
                             f"{', '.join(known_tracks())}{hint}")
        path = named[s.lower()]
    else:
        path = Path(s)
    return _load_csv(path, ds=ds, grid_cell=grid_cell, smoothing=smoothing)

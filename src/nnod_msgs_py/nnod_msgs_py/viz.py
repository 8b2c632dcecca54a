"""Rerun logging of a race: the core shared by ``nnod-viz`` (live) and ``nnod-bag2rerun``
(offline). No rclpy: it takes the decoded wrappers (``wrappers.RaceState``, ``Plan``,
``LabelledVector``, ``Control``, ``RaceEvent``, ``PlannerDiagnostics``) and track edges
(``race_sim.track.edges``), or a topic name and its message (``RaceViz.log_message``).

Timeline ``sim_time`` (a duration, ns exact): header stamps where the message has one, else
the log / receive time (plans). Entity layout (units as in ``topics.TOPICS``):

    map                                   Transform3D scale (1, -1, 1), static: the 2D view is
                                          y-down, this puts the map frame's y axis up
    map/track/left, map/track/right       LineStrips2D, static (edges)
    map/track/race_line                   LineStrips2D, static
    map/cars/<car>                        LineStrips2D: the closed footprint rectangle, labelled;
                                          red when collided, orange when off track
    map/plans/<agent>/<car>               LineStrips2D: every car's planned (x, y) in <agent>'s plan
    speed/<car>                           Scalars v [m/s]
    opinion/<agent>/<car>/<option>        Scalars z
    cost_weights/<agent>/<car>/<option>   Scalars theta
    nod_params/<agent>/<label parts>      Scalars (labels split at '/', e.g. d/ego/overtake)
    control/<agent>/accel, .../steer      Scalars a [m/s^2], delta [rad]
    solve_ms/<agent>                      Scalars [ms]
    events                                TextLog "<type> <cars> <detail>", level by type

Every time series gets a static ``SeriesLines`` (its name; speeds in the car's colour) on
first use.
``default_blueprint()``: the race view on the left; speed, a tab per series group and the
event log on the right; the time panel on ``sim_time``.
"""
from __future__ import annotations

import json
import os
from typing import Any, Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from .topics import find_topic
from .wrappers import (CarStatus, Control, LabelledVector, MessageError, Plan, PlannerDiagnostics,
                       RaceEvent, RaceState)

APP_ID = "nnod_race"
TIMELINE = "sim_time"
CAR_LENGTH = 5.0  # m, = race_sim.vehicle.VehicleParams().length
CAR_WIDTH = 2.0   # m, = race_sim.vehicle.VehicleParams().width
PALETTE = ((31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189), (255, 127, 14),
           (23, 190, 207), (227, 119, 194), (188, 189, 34))
COLLIDED_RGB = (255, 0, 0)
OFF_TRACK_RGB = (255, 165, 0)
EVENT_LEVELS = {"collision": "ERROR", "node_died": "ERROR", "off_track": "WARN", "respawn": "WARN",
                "stale_control": "WARN", "planner_fallback": "WARN", "overtake": "INFO", "lap": "INFO"}
_VECTOR_KEYS = ("opinion", "cost_weights", "nod_params")


def footprint_xy(x4: np.ndarray, length: float = CAR_LENGTH, width: float = CAR_WIDTH) -> np.ndarray:
    """Corners of the car rectangles, counter-clockwise from front-left, closed (first corner
    repeated): x4 [..., 4] = (x, y, psi, v) -> [..., 5, 2]. Same corners as
    ``race_sim.vehicle.footprint`` (numpy, so the viewer needs no JAX)."""
    x4 = np.asarray(x4, dtype=np.float64)
    hl, hw = 0.5 * length, 0.5 * width
    local = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw], [hl, hw]])
    c, s = np.cos(x4[..., 2]), np.sin(x4[..., 2])
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # [..., 2, 2]
    return x4[..., None, :2] + np.einsum("...ij,kj->...ki", rot, local)


def make_recording(recording_id: str | None = None, wall_timelines: bool = True) -> rr.RecordingStream:
    """A recording stream of application ``APP_ID`` (not the global one). wall_timelines=False
    drops the automatic ``log_time`` / ``log_tick`` timelines (offline conversion)."""
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
    if not wall_timelines:
        rec.set_log_time_enabled(False)
        rec.set_log_tick_enabled(False)
    return rec


def default_blueprint(agents: Sequence[str] = ()) -> rrb.Blueprint:
    """The race view (track, cars, plans) beside speed, the series groups (one opinion tab per
    agent if ``agents`` is given) and the event log; time panel on ``sim_time``."""
    opinion_tabs = ([rrb.TimeSeriesView(name=f"opinion {a}", origin=f"/opinion/{a}") for a in agents]
                    or [rrb.TimeSeriesView(name="opinions", origin="/opinion")])
    tabs = rrb.Tabs(
        *opinion_tabs,
        rrb.TimeSeriesView(name="cost weights", origin="/cost_weights"),
        rrb.TimeSeriesView(name="NOD parameters", origin="/nod_params"),
        rrb.TimeSeriesView(name="control", origin="/control"),
        rrb.TimeSeriesView(name="solve time [ms]", origin="/solve_ms"),
        name="series")
    right = rrb.Vertical(rrb.TimeSeriesView(name="speed [m/s]", origin="/speed"), tabs,
                         rrb.TextLogView(name="events", origin="/events"), row_shares=[1, 2, 1])
    race = rrb.Spatial2DView(name="race", origin="/", contents=["/map/**"])
    return rrb.Blueprint(rrb.Horizontal(race, right, column_shares=[3, 2]),
                         rrb.TimePanel(timeline=TIMELINE), collapse_panels=False)


class RaceViz:
    """Logs the race to ``rec`` (see the module docstring for the layout).

    car_length, car_width: footprint size [m]. ``errors`` counts the messages of each topic
    that ``log_message`` could not decode; ``last_error`` keeps the latest reason.
    """

    def __init__(self, rec: rr.RecordingStream, car_length: float = CAR_LENGTH,
                 car_width: float = CAR_WIDTH) -> None:
        self.rec = rec
        self.car_length = car_length
        self.car_width = car_width
        self._colors: dict[str, tuple[int, int, int]] = {}
        self._series: set[str] = set()
        self.errors: dict[str, int] = {}
        self.last_error: dict[str, str] = {}
        rec.log("map", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)

    # ------------------------------------------------------------------ helpers
    def color(self, car: str) -> tuple[int, int, int]:
        """A stable colour per car, in order of first appearance."""
        if car not in self._colors:
            self._colors[car] = PALETTE[len(self._colors) % len(PALETTE)]
        return self._colors[car]

    def _time(self, stamp_ns: int) -> None:
        self.rec.set_time(TIMELINE, duration=np.timedelta64(int(stamp_ns), "ns"))

    def _scalar(self, parts: Sequence[str], value: float, car: str | None = None) -> None:
        path = "/".join(rr.escape_entity_path_part(p) for p in parts)
        if path not in self._series:
            self._series.add(path)
            style = {"colors": [self.color(car)]} if car is not None else {}
            self.rec.log(path, rr.SeriesLines(names=["/".join(parts[1:]) or parts[0]], **style), static=True)
        self.rec.log(path, rr.Scalars(float(value)))

    # ------------------------------------------------------------------ wrappers
    def log_track(self, left: np.ndarray, right: np.ndarray, race: np.ndarray) -> None:
        """Track edges and racing line ([M, 2] each, m), static, drawn as closed loops."""
        def loop(xy):
            xy = np.asarray(xy, dtype=np.float64)
            return np.vstack([xy, xy[:1]])
        self.rec.log("map/track/left", rr.LineStrips2D([loop(left)], colors=[(200, 200, 200)],
                                                       radii=0.15, draw_order=0.0), static=True)
        self.rec.log("map/track/right", rr.LineStrips2D([loop(right)], colors=[(200, 200, 200)],
                                                        radii=0.15, draw_order=0.0), static=True)
        self.rec.log("map/track/race_line", rr.LineStrips2D([loop(race)], colors=[(120, 120, 120)],
                                                            radii=0.08, draw_order=0.5), static=True)

    def log_state(self, state: RaceState) -> None:
        """Footprint and speed of every car at ``state.stamp_ns``."""
        self._time(state.stamp_ns)
        corners = footprint_xy(state.x, self.car_length, self.car_width)
        for i, car in enumerate(state.cars):
            flags = CarStatus(int(state.status[i]))
            rgb = (COLLIDED_RGB if flags & CarStatus.COLLIDED else
                   OFF_TRACK_RGB if flags & CarStatus.OFF_TRACK else self.color(car))
            self.rec.log(["map", "cars", car], rr.LineStrips2D(
                [corners[i]], colors=[rgb], labels=[car], radii=0.12, draw_order=3.0))
            self._scalar(["speed", car], state.x[i, 3], car)

    def log_plan(self, agent: str, plan: Plan, stamp_ns: int) -> None:
        """Every car's planned path in ``agent``'s plan, at ``stamp_ns`` (log time)."""
        self._time(stamp_ns)
        for i, car in enumerate(plan.cars):
            self.rec.log(["map", "plans", agent, car], rr.LineStrips2D(
                [plan.states[i, :, :2]], colors=[self.color(car)],
                radii=0.1 if car == agent else 0.05, draw_order=2.0))

    def log_vector(self, key: str, agent: str, vec: LabelledVector) -> None:
        """``key`` in (opinion, cost_weights, nod_params): one series per label, under
        ``<key>/<agent>/<label split at '/'>`` (the viewer picks distinct colours)."""
        if key not in _VECTOR_KEYS:
            raise ValueError(f"key must be one of {_VECTOR_KEYS}, got {key!r}")
        self._time(vec.stamp_ns)
        for label, value in zip(vec.labels, vec.values):
            self._scalar([key, agent, *label.split("/")], value)

    def log_control(self, agent: str, control: Control) -> None:
        """Acceleration [m/s^2] and steering [rad] of ``agent``."""
        self._time(control.stamp_ns)
        self._scalar(["control", agent, "accel"], control.a)
        self._scalar(["control", agent, "steer"], control.delta)

    def log_event(self, event: RaceEvent) -> None:
        """One TextLog line: "<type> <cars> <detail JSON>"."""
        self._time(event.stamp_ns)
        cars = ",".join(event.cars)
        detail = json.dumps(event.detail, separators=(",", ":")) if event.detail else ""
        text = " ".join(p for p in (event.type, cars, detail) if p)
        self.rec.log("events", rr.TextLog(text, level=EVENT_LEVELS.get(event.type, "INFO")))

    def log_diagnostics(self, diag: PlannerDiagnostics) -> None:
        """Solve time [ms] of one planner."""
        self._time(diag.stamp_ns)
        self._scalar(["solve_ms", diag.agent], diag.solve_ms)

    # ------------------------------------------------------------------ messages
    def log_message(self, topic: str, msg: Any, log_time_ns: int) -> bool:
        """Decode ``msg`` (an rclpy message) by the registry entry of ``topic`` and log it.
        Returns False for topics that are not drawn (/clock, odometry, unknown) and for
        messages that break their layout (counted in ``errors``)."""
        found = find_topic(topic)
        if found is None:
            return False
        key, _, agent = found
        try:
            if key == "race_state":
                self.log_state(RaceState.from_msg(msg, topic))
            elif key == "plan":
                self.log_plan(agent, Plan.from_msg(msg, topic), log_time_ns)
            elif key in _VECTOR_KEYS:
                self.log_vector(key, agent, LabelledVector.from_msg(msg, topic))
            elif key == "control":
                self.log_control(agent, Control.from_msg(msg, topic))
            elif key == "events":
                self.log_event(RaceEvent.from_msg(msg, topic))
            elif key == "diagnostics":
                prefix = PlannerDiagnostics.PREFIX
                agents = [s.name[len(prefix):] for s in msg.status if s.name.startswith(prefix)]
                for a in agents:
                    self.log_diagnostics(PlannerDiagnostics.from_msg(msg, agent=a, topic=topic))
                return bool(agents)
            else:
                return False
        except MessageError as exc:
            self.errors[topic] = self.errors.get(topic, 0) + 1
            self.last_error[topic] = str(exc)
            return False
        return True

    def error_summary(self) -> str:
        """"" if every message decoded, else one line per topic with the count and last reason."""
        return "\n".join(f"{t}: {n} undecodable messages (last: {self.last_error[t]})"
                         for t, n in sorted(self.errors.items()))


def log_track_spec(viz: RaceViz, spec: str) -> None:
    """Load the track ``spec`` (``race_sim.track.load_track``) and log its edges. Imports
    race_sim (and JAX, forced onto the CPU unless JAX_PLATFORMS is set) only when called."""
    os.environ.setdefault("JAX_PLATFORMS", "cpu")  # before JAX is first imported, hence lazy:
    from race_sim.track import edges, load_track
    viz.log_track(*edges(load_track(spec)))

"""Typed, validated views of the stack's messages (layouts: see ``topics.TOPICS``).

Each wrapper validates sizes and finiteness when built and in ``from_msg``, and raises
``MessageError`` naming the field and the topic. ``to_msg()`` builds the rclpy message;
``from_msg(msg, topic=None)`` parses one (``topic`` only sharpens error messages).
Times are integer nanoseconds of sim time; arrays are float64 and read-only.
"""
from __future__ import annotations

import enum
import json
import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from .msg_fields import (MessageError, _array, _check_type, _joint_state, _joint_values, _names, _stamp, _where,
                         ns_from_stamp, stamp_from_ns)
from .planner_msgs import PLAN_FIELDS, LabelledVector, Plan, PlannerDiagnostics  # noqa: F401 - re-exported
from .topics import TOPICS

__all__ = ["MessageError", "CarStatus", "STATE_FIELDS", "CONTROL_NAMES", "REVERSE_NAME", "PLAN_FIELDS", "EVENT_TYPES",
           "stamp_from_ns", "ns_from_stamp", "RaceState", "clock", "odometry", "odometry_state", "Control",
           "LabelledVector", "Plan", "RaceEvent", "PlannerDiagnostics"]


class CarStatus(enum.IntFlag):
    """Bit flags of the ``status`` field of ``/race/state``."""

    OK = 0
    COLLIDED = 1
    OFF_TRACK = 2
    STALE_CONTROL = 4
    RESPAWNED = 8


STATE_FIELDS = ("x", "y", "psi", "v", "s", "e", "progress", "status")
"""Per-car fields of ``/race/state``, in message order."""
CONTROL_NAMES = ("accel", "steer")
REVERSE_NAME = "reverse"
"""Optional third joint of ``/<agent>/control``: position 1.0 requests reverse gear."""
EVENT_TYPES = ("collision", "off_track", "overtake", "lap", "respawn", "stale_control",
               "planner_fallback", "node_died", "summary")


# --------------------------------------------------------------------------------- wrappers

@dataclass(frozen=True, eq=False)
class RaceState:
    """``/race/state``: all cars at one tick. x [N, 4] = (x, y, psi, v) in m, m, rad, m/s;
    s, e, progress [N] in m; status [N] int bit flags (``CarStatus``)."""

    stamp_ns: int
    cars: tuple[str, ...]
    x: np.ndarray
    s: np.ndarray
    e: np.ndarray
    progress: np.ndarray
    status: np.ndarray

    KEY = "race_state"

    def __post_init__(self) -> None:
        self._validate(TOPICS[self.KEY].name_template)

    def _validate(self, where: str) -> None:
        set_ = object.__setattr__
        set_(self, "stamp_ns", _stamp(where, self.stamp_ns))
        cars = _names(where, "cars", self.cars, token=True)
        if not cars:
            raise MessageError(where, "cars", "at least one car is required")
        n = len(cars)
        set_(self, "cars", cars)
        set_(self, "x", _array(where, "x", self.x, (n, 4)))
        for name in ("s", "e", "progress"):
            set_(self, name, _array(where, name, getattr(self, name), (n,)))
        status = _array(where, "status", self.status, (n,))
        if np.any(status != np.round(status)) or np.any(status < 0) or np.any(status > 15):
            raise MessageError(where, "status",
                               f"must be integer bit flags in [0, 15], got {status.tolist()}")
        status = status.astype(np.int64)
        status.setflags(write=False)
        set_(self, "status", status)

    def to_msg(self) -> JointState:
        names = [f"{car}/{f}" for car in self.cars for f in STATE_FIELDS]
        values = np.column_stack([self.x, self.s, self.e, self.progress, self.status])
        return _joint_state(self.stamp_ns, names, values, frame_id="map")

    @classmethod
    def from_msg(cls, msg: JointState, topic: str | None = None) -> "RaceState":
        where = _where(cls.KEY, topic)
        _check_type(where, msg, JointState)
        stamp_ns, names, pos = _joint_values(where, msg)
        if not names or len(names) % len(STATE_FIELDS):
            raise MessageError(where, "name", f"expected {len(STATE_FIELDS)} names per car, got {len(names)}")
        cars = tuple(dict.fromkeys(n.split("/", 1)[0] for n in names))
        expected = [f"{car}/{f}" for car in cars for f in STATE_FIELDS]
        if list(names) != expected:
            raise MessageError(where, "name", f"expected <car>/<field> for field in {STATE_FIELDS}, "
                                              f"car-major; got {list(names)}")
        v = pos.reshape(len(cars), len(STATE_FIELDS))
        obj = cls.__new__(cls)
        for name, value in (("stamp_ns", stamp_ns), ("cars", cars), ("x", v[:, :4]), ("s", v[:, 4]),
                            ("e", v[:, 5]), ("progress", v[:, 6]), ("status", v[:, 7])):
            object.__setattr__(obj, name, value)
        obj._validate(where)
        return obj


def clock(stamp_ns: int) -> Clock:
    """``/clock`` message for sim time ``stamp_ns``."""
    return Clock(clock=stamp_from_ns(_stamp(TOPICS["clock"].name_template, stamp_ns)))


def odometry(stamp_ns: int, car: str, x4: Sequence[float]) -> Odometry:
    """``/<car>/odom`` from x4 = (x, y, psi, v) [m, m, rad, m/s]: frame map, child
    ``<car>/base_link``, yaw quaternion, twist.linear.x = v (body frame)."""
    where = f"/{car}/odom" if isinstance(car, str) else TOPICS["odom"].name_template
    _names(where, "car", (car,), token=True)
    x, y, psi, v = _array(where, "x4", x4, (4,))
    msg = Odometry()
    msg.header.stamp = stamp_from_ns(_stamp(where, stamp_ns))
    msg.header.frame_id = "map"
    msg.child_frame_id = f"{car}/base_link"
    msg.pose.pose.position.x = float(x)
    msg.pose.pose.position.y = float(y)
    msg.pose.pose.orientation.z = math.sin(psi / 2.0)
    msg.pose.pose.orientation.w = math.cos(psi / 2.0)
    msg.twist.twist.linear.x = float(v)
    return msg


def odometry_state(msg: Odometry, topic: str | None = None) -> tuple[int, str, np.ndarray]:
    """Inverse of ``odometry``: (stamp_ns, car, x4 = (x, y, psi, v)); psi in (-pi, pi]."""
    where = _where("odom", topic)
    _check_type(where, msg, Odometry)
    car, sep, rest = msg.child_frame_id.partition("/")
    if not sep or rest != "base_link":
        raise MessageError(where, "child_frame_id", f"expected <car>/base_link, got {msg.child_frame_id!r}")
    _names(where, "child_frame_id", (car,), token=True)
    q = msg.pose.pose.orientation
    psi = 2.0 * math.atan2(q.z, q.w)
    psi = math.atan2(math.sin(psi), math.cos(psi))
    p = msg.pose.pose.position
    x4 = _array(where, "pose/twist", (p.x, p.y, psi, msg.twist.twist.linear.x), (4,))
    return _stamp(where, ns_from_stamp(msg.header.stamp)), car, x4


@dataclass(frozen=True)
class Control:
    """``/<agent>/control``: acceleration a [m/s^2] and steering angle delta [rad];
    stamp_ns = the stamp of the state it answers; reverse = reverse gear requested (a negative
    a then drives the car backwards, race_sim.vehicle.step). A forward control has the joints
    CONTROL_NAMES; a reverse one adds REVERSE_NAME with position 1.0."""

    stamp_ns: int
    a: float
    delta: float
    reverse: bool = False

    KEY = "control"

    def __post_init__(self) -> None:
        self._validate(TOPICS[self.KEY].name_template)

    def _validate(self, where: str) -> None:
        object.__setattr__(self, "stamp_ns", _stamp(where, self.stamp_ns))
        for name in ("a", "delta"):
            object.__setattr__(self, name, float(_array(where, name, getattr(self, name), ())))
        if not isinstance(self.reverse, (bool, np.bool_)):
            raise MessageError(where, "reverse", f"expected a bool, got {self.reverse!r}")
        object.__setattr__(self, "reverse", bool(self.reverse))

    def to_msg(self) -> JointState:
        if self.reverse:
            return _joint_state(self.stamp_ns, CONTROL_NAMES + (REVERSE_NAME,), [self.a, self.delta, 1.0])
        return _joint_state(self.stamp_ns, CONTROL_NAMES, [self.a, self.delta])

    @classmethod
    def from_msg(cls, msg: JointState, topic: str | None = None) -> "Control":
        where = _where(cls.KEY, topic)
        _check_type(where, msg, JointState)
        stamp_ns, names, pos = _joint_values(where, msg)
        if names not in (CONTROL_NAMES, CONTROL_NAMES + (REVERSE_NAME,)):
            raise MessageError(where, "name", f"expected {list(CONTROL_NAMES)} (and optionally "
                                              f"{REVERSE_NAME!r}), got {list(names)}")
        reverse = False
        if len(names) == 3:
            if pos[2] not in (0.0, 1.0):
                raise MessageError(where, "position", f"{REVERSE_NAME} must be 0.0 or 1.0, got {pos[2]!r}")
            reverse = bool(pos[2] == 1.0)
        obj = cls.__new__(cls)
        for name, value in (("stamp_ns", stamp_ns), ("a", pos[0]), ("delta", pos[1]), ("reverse", reverse)):
            object.__setattr__(obj, name, value)
        obj._validate(where)
        return obj


@dataclass(frozen=True)
class RaceEvent:
    """``/race/events``: a JSON object {stamp_ns, type, cars, detail}; ``type`` in
    ``EVENT_TYPES``; ``detail`` is JSON-serialisable with finite numbers."""

    stamp_ns: int
    type: str
    cars: tuple[str, ...] = ()
    detail: dict = field(default_factory=dict)

    KEY = "events"

    def __post_init__(self) -> None:
        self._validate(TOPICS[self.KEY].name_template)

    def _validate(self, where: str) -> None:
        object.__setattr__(self, "stamp_ns", _stamp(where, self.stamp_ns))
        if self.type not in EVENT_TYPES:
            raise MessageError(where, "type", f"must be one of {EVENT_TYPES}, got {self.type!r}")
        object.__setattr__(self, "cars", _names(where, "cars", self.cars, token=True))
        if not isinstance(self.detail, dict):
            raise MessageError(where, "detail", f"must be a dict, got {type(self.detail).__name__}")
        try:  # normalise (tuples -> lists) and reject NaN/inf and non-JSON values
            detail = json.loads(json.dumps(self.detail, allow_nan=False))
        except (TypeError, ValueError) as exc:
            raise MessageError(where, "detail", f"not JSON-serialisable with finite numbers: {exc}") from None
        object.__setattr__(self, "detail", detail)

    def to_msg(self) -> String:
        obj = {"stamp_ns": self.stamp_ns, "type": self.type, "cars": list(self.cars), "detail": self.detail}
        return String(data=json.dumps(obj, allow_nan=False, separators=(",", ":")))

    @classmethod
    def from_msg(cls, msg: String, topic: str | None = None) -> "RaceEvent":
        where = _where(cls.KEY, topic)
        _check_type(where, msg, String)
        try:
            obj = json.loads(msg.data, parse_constant=lambda c: float("nan"))
        except ValueError as exc:
            raise MessageError(where, "data", f"not valid JSON: {exc}") from None
        if not isinstance(obj, dict) or set(obj) != {"stamp_ns", "type", "cars", "detail"}:
            keys = sorted(obj) if isinstance(obj, dict) else type(obj).__name__
            raise MessageError(where, "data", f"expected keys [cars, detail, stamp_ns, type], got {keys}")
        if not isinstance(obj["cars"], list):
            raise MessageError(where, "cars", f"must be a list, got {type(obj['cars']).__name__}")
        out = cls.__new__(cls)
        for name in ("stamp_ns", "type", "cars", "detail"):
            object.__setattr__(out, name, obj[name])
        out._validate(where)
        return out

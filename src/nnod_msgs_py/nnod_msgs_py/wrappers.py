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
import re
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

from .topics import AGENT_RE, TOPICS


_COUNT_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")


class MessageError(ValueError):
    """A message or wrapper value that breaks its topic's layout."""

    def __init__(self, topic: str, field_name: str, problem: str):
        super().__init__(f"{topic}: field {field_name!r}: {problem}")
        self.topic = topic
        self.field = field_name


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
PLAN_FIELDS = 4  # (x, y, psi, v)
EVENT_TYPES = ("collision", "off_track", "overtake", "lap", "respawn", "stale_control",
               "planner_fallback", "node_died", "summary")
_MAX_STAMP_NS = (2**31) * 10**9  # builtin_interfaces/Time.sec is int32
_LV_WHERE = "/{agent}/opinion|cost_weights|nod_params"


# ---------------------------------------------------------------------------------- helpers

def stamp_from_ns(stamp_ns: int) -> Time:
    """builtin_interfaces/Time from integer nanoseconds (>= 0)."""
    return Time(sec=int(stamp_ns // 10**9), nanosec=int(stamp_ns % 10**9))


def ns_from_stamp(stamp: Time) -> int:
    """Integer nanoseconds from builtin_interfaces/Time."""
    return int(stamp.sec) * 10**9 + int(stamp.nanosec)


def _where(key: str, topic: str | None) -> str:
    return topic or TOPICS[key].name_template


def _stamp(where: str, stamp_ns: Any) -> int:
    if isinstance(stamp_ns, (bool, np.bool_)) or not isinstance(stamp_ns, (int, np.integer)):
        raise MessageError(where, "stamp_ns", f"must be an int [ns], got {type(stamp_ns).__name__}")
    if not 0 <= int(stamp_ns) < _MAX_STAMP_NS:
        raise MessageError(where, "stamp_ns", f"must be in [0, 2^31 s), got {stamp_ns}")
    return int(stamp_ns)


def _array(where: str, name: str, value: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    """float64 read-only copy of ``value`` with the given shape (None = any size), finite."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise MessageError(where, name, f"not numeric: {exc}") from None
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        want = "[" + ", ".join("*" if s is None else str(s) for s in shape) + "]"
        raise MessageError(where, name, f"expected shape {want}, got {list(arr.shape)}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0].tolist()
        raise MessageError(where, name, f"non-finite value{f' at index {bad}' if bad else ''}")
    arr.setflags(write=False)
    return arr


def _names(where: str, name: str, value: Any, token: bool) -> tuple[str, ...]:
    """Tuple of unique non-empty strings (ROS name tokens if ``token``)."""
    if isinstance(value, str):
        raise MessageError(where, name, "expected a sequence of strings, got one string")
    out = tuple(value)
    for item in out:
        if not isinstance(item, str) or not item:
            raise MessageError(where, name, f"entries must be non-empty strings, got {item!r}")
        if token and not AGENT_RE.fullmatch(item):
            raise MessageError(where, name, f"{item!r} is not a valid name ({AGENT_RE.pattern})")
    if len(set(out)) != len(out):
        raise MessageError(where, name, f"duplicate entries in {list(out)}")
    return out


def _check_type(where: str, msg: Any, cls: type) -> None:
    if not isinstance(msg, cls):
        raise MessageError(where, "<message>", f"expected {cls.__name__}, got {type(msg).__name__}")


def _joint_state(stamp_ns: int, names: Sequence[str], values: np.ndarray, frame_id: str = "") -> JointState:
    msg = JointState()
    msg.header.stamp = stamp_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    msg.name = list(names)
    msg.position = np.asarray(values, dtype=np.float64).ravel()
    return msg


def _joint_values(where: str, msg: JointState) -> tuple[int, tuple[str, ...], np.ndarray]:
    """(stamp_ns, names, position) of a JointState whose velocity/effort are unused."""
    names = tuple(msg.name)
    if len(msg.position) != len(names):
        raise MessageError(where, "position", f"{len(msg.position)} values for {len(names)} names")
    return ns_from_stamp(msg.header.stamp), names, np.asarray(msg.position, dtype=np.float64)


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
    stamp_ns = the stamp of the state it answers."""

    stamp_ns: int
    a: float
    delta: float

    KEY = "control"

    def __post_init__(self) -> None:
        self._validate(TOPICS[self.KEY].name_template)

    def _validate(self, where: str) -> None:
        object.__setattr__(self, "stamp_ns", _stamp(where, self.stamp_ns))
        for name in ("a", "delta"):
            object.__setattr__(self, name, float(_array(where, name, getattr(self, name), ())))

    def to_msg(self) -> JointState:
        return _joint_state(self.stamp_ns, CONTROL_NAMES, [self.a, self.delta])

    @classmethod
    def from_msg(cls, msg: JointState, topic: str | None = None) -> "Control":
        where = _where(cls.KEY, topic)
        _check_type(where, msg, JointState)
        stamp_ns, names, pos = _joint_values(where, msg)
        if names != CONTROL_NAMES:
            raise MessageError(where, "name", f"expected {list(CONTROL_NAMES)}, got {list(names)}")
        obj = cls.__new__(cls)
        for name, value in (("stamp_ns", stamp_ns), ("a", pos[0]), ("delta", pos[1])):
            object.__setattr__(obj, name, value)
        obj._validate(where)
        return obj


@dataclass(frozen=True, eq=False)
class LabelledVector:
    """Labelled float vector on a JointState (name = labels, position = values): used for
    ``/<agent>/opinion`` (labels <car>/<option>), ``/<agent>/cost_weights`` (same labels) and
    ``/<agent>/nod_params`` (labels like d/ego/overtake, gamma/ego/rival/overtake, lam)."""

    stamp_ns: int
    labels: tuple[str, ...]
    values: np.ndarray

    KEY = "opinion"

    def __post_init__(self) -> None:
        self._validate(_LV_WHERE)

    def _validate(self, where: str) -> None:
        object.__setattr__(self, "stamp_ns", _stamp(where, self.stamp_ns))
        labels = _names(where, "labels", self.labels, token=False)
        object.__setattr__(self, "labels", labels)
        object.__setattr__(self, "values", _array(where, "values", self.values, (len(labels),)))

    def as_dict(self) -> dict[str, float]:
        """{label: value}."""
        return dict(zip(self.labels, self.values.tolist()))

    def to_msg(self) -> JointState:
        return _joint_state(self.stamp_ns, self.labels, self.values)

    @classmethod
    def from_msg(cls, msg: JointState, topic: str | None = None) -> "LabelledVector":
        where = topic or _LV_WHERE
        _check_type(where, msg, JointState)
        stamp_ns, names, pos = _joint_values(where, msg)
        obj = cls.__new__(cls)
        for name, value in (("stamp_ns", stamp_ns), ("labels", names), ("values", pos)):
            object.__setattr__(obj, name, value)
        obj._validate(where)
        return obj


@dataclass(frozen=True, eq=False)
class Plan:
    """``/<agent>/plan``: planned joint trajectory, states [N, T+1, 4] of (x, y, psi, v)
    [m, m, rad, m/s] for ``cars`` (N). No stamp: the bag's log time carries it."""

    cars: tuple[str, ...]
    states: np.ndarray

    KEY = "plan"

    def __post_init__(self) -> None:
        self._validate(TOPICS[self.KEY].name_template)

    def _validate(self, where: str) -> None:
        cars = _names(where, "cars", self.cars, token=True)
        if not cars:
            raise MessageError(where, "cars", "at least one car is required")
        object.__setattr__(self, "cars", cars)
        states = _array(where, "states", self.states, (len(cars), None, PLAN_FIELDS))
        if states.shape[1] < 1:
            raise MessageError(where, "states", "needs at least one step")
        object.__setattr__(self, "states", states)

    def to_msg(self) -> Float64MultiArray:
        n, t1, f = self.states.shape
        msg = Float64MultiArray()
        msg.layout.dim = [
            MultiArrayDimension(label="car:" + ",".join(self.cars), size=n, stride=n * t1 * f),
            MultiArrayDimension(label="step", size=t1, stride=t1 * f),
            MultiArrayDimension(label="field", size=f, stride=f),
        ]
        msg.layout.data_offset = 0
        msg.data = self.states.ravel()
        return msg

    @classmethod
    def from_msg(cls, msg: Float64MultiArray, topic: str | None = None) -> "Plan":
        where = _where(cls.KEY, topic)
        _check_type(where, msg, Float64MultiArray)
        dims = list(msg.layout.dim)
        labels = [d.label for d in dims]
        if len(dims) != 3 or not labels[0].startswith("car:") or labels[1:] != ["step", "field"]:
            raise MessageError(where, "layout.dim",
                               f"expected labels (car:<cars>, step, field), got {labels}")
        if msg.layout.data_offset != 0:
            raise MessageError(where, "layout.data_offset", f"expected 0, got {msg.layout.data_offset}")
        sizes = [int(d.size) for d in dims]
        strides = [sizes[0] * sizes[1] * sizes[2], sizes[1] * sizes[2], sizes[2]]
        if [int(d.stride) for d in dims] != strides:
            raise MessageError(where, "layout.dim", f"strides {[d.stride for d in dims]} are not "
                                                    f"row-major for sizes {sizes}")
        cars = tuple(labels[0][len("car:"):].split(","))
        if len(cars) != sizes[0]:
            raise MessageError(where, "layout.dim[0]", f"{len(cars)} car names for size {sizes[0]}")
        if len(msg.data) != strides[0]:
            raise MessageError(where, "data",
                               f"expected {strides[0]} values for sizes {sizes}, got {len(msg.data)}")
        obj = cls.__new__(cls)
        object.__setattr__(obj, "cars", cars)
        object.__setattr__(obj, "states", np.asarray(msg.data, dtype=np.float64).reshape(sizes))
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


@dataclass(frozen=True)
class PlannerDiagnostics:
    """One planner's health on ``/diagnostics``: a DiagnosticStatus ``nnod_planner/<agent>``
    (level OK, WARN if it fell back or did not converge) with key-values solve_ms [ms],
    iterations, converged, fallback_used, deadline_misses (count), policy, and ``counts``:
    running totals of the inputs it rejected or dropped, one key-value each (``rejected``,
    ``dropped``, ``rejected.<reason>``, ``dropped.<reason>``; keys are dotted tokens)."""

    stamp_ns: int
    agent: str
    solve_ms: float
    iterations: int
    converged: bool
    fallback_used: bool
    deadline_misses: int
    policy: str
    counts: dict = field(default_factory=dict)

    KEY = "diagnostics"
    PREFIX = "nnod_planner/"

    def __post_init__(self) -> None:
        self._validate(TOPICS[self.KEY].name_template)

    def _validate(self, where: str) -> None:
        set_ = object.__setattr__
        set_(self, "stamp_ns", _stamp(where, self.stamp_ns))
        _names(where, "agent", (self.agent,), token=True)
        solve_ms = float(_array(where, "solve_ms", self.solve_ms, ()))
        if solve_ms < 0:
            raise MessageError(where, "solve_ms", f"must be >= 0, got {solve_ms}")
        set_(self, "solve_ms", solve_ms)
        for name in ("iterations", "deadline_misses"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise MessageError(where, name, f"must be an int >= 0, got {value!r}")
            set_(self, name, int(value))
        for name in ("converged", "fallback_used"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise MessageError(where, name, f"must be a bool, got {getattr(self, name)!r}")
            set_(self, name, bool(getattr(self, name)))
        if not isinstance(self.policy, str) or not self.policy:
            raise MessageError(where, "policy", f"must be a non-empty string, got {self.policy!r}")
        counts = {}
        for key, value in dict(self.counts).items():
            if not isinstance(key, str) or not _COUNT_KEY.fullmatch(key):
                raise MessageError(where, "counts", f"keys are dotted tokens, got {key!r}")
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise MessageError(where, f"counts[{key}]", f"must be an int >= 0, got {value!r}")
            counts[key] = int(value)
        set_(self, "counts", counts)

    def to_msg(self) -> DiagnosticArray:
        ok = self.converged and not self.fallback_used
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK if ok else DiagnosticStatus.WARN,
            name=self.PREFIX + self.agent,
            message="ok" if ok else ("fallback used" if self.fallback_used else "not converged"),
            hardware_id=self.agent,
            values=[KeyValue(key="solve_ms", value=repr(self.solve_ms)),
                    KeyValue(key="iterations", value=str(self.iterations)),
                    KeyValue(key="converged", value=str(self.converged).lower()),
                    KeyValue(key="fallback_used", value=str(self.fallback_used).lower()),
                    KeyValue(key="deadline_misses", value=str(self.deadline_misses)),
                    KeyValue(key="policy", value=self.policy)]
            + [KeyValue(key=k, value=str(v)) for k, v in sorted(self.counts.items())],
        )
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = stamp_from_ns(self.stamp_ns)
        return msg

    @classmethod
    def from_msg(cls, msg: DiagnosticArray, agent: str | None = None,
                 topic: str | None = None) -> "PlannerDiagnostics":
        """Parse the status of ``agent`` (or the only nnod_planner status in ``msg``)."""
        where = _where(cls.KEY, topic)
        _check_type(where, msg, DiagnosticArray)
        mine = [s for s in msg.status if s.name.startswith(cls.PREFIX)
                and (agent is None or s.name == cls.PREFIX + agent)]
        if len(mine) != 1:
            raise MessageError(where, "status", f"expected one status {cls.PREFIX}{agent or '<agent>'}, "
                                                f"found {[s.name for s in mine]}")
        st = mine[0]
        kv = {k.key: k.value for k in st.values}
        need = ("solve_ms", "iterations", "converged", "fallback_used", "deadline_misses", "policy")
        missing = [k for k in need if k not in kv]
        if missing:
            raise MessageError(where, "status.values", f"missing keys {missing}")

        def parse(key: str, conv):
            try:
                return conv(kv[key])
            except ValueError:
                raise MessageError(where, f"status.values[{key}]", f"cannot parse {kv[key]!r}") from None

        def boolean(text: str) -> bool:
            if text not in ("true", "false"):
                raise ValueError(text)
            return text == "true"

        out = cls.__new__(cls)
        for name, value in (("stamp_ns", ns_from_stamp(msg.header.stamp)),
                            ("agent", st.name[len(cls.PREFIX):]),
                            ("solve_ms", parse("solve_ms", float)),
                            ("iterations", parse("iterations", int)),
                            ("converged", parse("converged", boolean)),
                            ("fallback_used", parse("fallback_used", boolean)),
                            ("deadline_misses", parse("deadline_misses", int)),
                            ("policy", kv["policy"]),
                            ("counts", {k: parse(k, int) for k in kv if k not in need})):
            object.__setattr__(out, name, value)
        out._validate(where)
        return out

"""Field checks and conversions shared by the message wrappers (``wrappers``, ``planner_msgs``):
``MessageError``, stamps as integer nanoseconds, validated arrays and name lists, JointState
building and reading.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState

from .topics import AGENT_RE, TOPICS

_MAX_STAMP_NS = (2**31) * 10**9  # builtin_interfaces/Time.sec is int32


class MessageError(ValueError):
    """A message or wrapper value that breaks its topic's layout."""

    def __init__(self, topic: str, field_name: str, problem: str):
        super().__init__(f"{topic}: field {field_name!r}: {problem}")
        self.topic = topic
        self.field = field_name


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

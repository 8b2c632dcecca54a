"""Typed, validated views of the planners' messages (layouts: see ``topics.TOPICS``; the
conventions are those of ``wrappers``): labelled vectors (``/<agent>/opinion``,
``/<agent>/cost_weights``, ``/<agent>/nod_params``), plans (``/<agent>/plan``) and a planner's
health on ``/diagnostics``.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from .msg_fields import (MessageError, _array, _check_type, _joint_state, _joint_values, _names, _stamp, _where,
                         ns_from_stamp, stamp_from_ns)
from .topics import TOPICS

PLAN_FIELDS = 4  # (x, y, psi, v)
_LV_WHERE = "/{agent}/opinion|cost_weights|nod_params"
_COUNT_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")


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

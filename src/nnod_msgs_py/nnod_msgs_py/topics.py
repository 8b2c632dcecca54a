"""The one place that defines every topic and service of the racing stack.

Names, ROS types, QoS, units and layouts live here; nodes, the recorder and the README table
(``markdown_table()``) all read from this registry. Per-agent names are templates with an
``{agent}`` placeholder (the car name for ``/<car>/odom``). Header stamps are sim time.

Importing this module needs no ROS installation; ``qos_profile`` imports rclpy lazily.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping

AGENT_RE = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
"""Valid agent / car names: one ROS name token (they appear in topic and joint names)."""
RESERVED_AGENTS = frozenset({"race"})
"""Names that would collide with the ``/race/...`` namespace."""

_HISTORY = ("keep_last", "keep_all")
_RELIABILITY = ("reliable", "best_effort")
_DURABILITY = ("volatile", "transient_local")


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile in plain values (rosbag2's spelling): depth [messages], reliability,
    durability, history. Deadline, lifespan and liveliness are left at the ROS defaults."""

    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"
    history: str = "keep_last"

    def __post_init__(self) -> None:
        if self.history not in _HISTORY:
            raise ValueError(f"history must be one of {_HISTORY}, got {self.history!r}")
        if self.reliability not in _RELIABILITY:
            raise ValueError(f"reliability must be one of {_RELIABILITY}, got {self.reliability!r}")
        if self.durability not in _DURABILITY:
            raise ValueError(f"durability must be one of {_DURABILITY}, got {self.durability!r}")
        if not isinstance(self.depth, int) or self.depth < (1 if self.history == "keep_last" else 0):
            raise ValueError(f"depth must be a positive int for keep_last, got {self.depth!r}")

    def describe(self) -> str:
        """Short human form, e.g. ``reliable, volatile, keep_last 10``."""
        hist = f"keep_last {self.depth}" if self.history == "keep_last" else "keep_all"
        return f"{self.reliability}, {self.durability}, {hist}"


DEFAULT_QOS = QosSpec()
EVENTS_QOS = QosSpec(depth=100, durability="transient_local")


@dataclass(frozen=True)
class TopicSpec:
    """One topic: name template (``{agent}`` placeholder where per agent), ROS type
    (``pkg/msg/Type``), QoS, units and a description of the layout."""

    name_template: str
    ros_type: str
    qos: QosSpec
    units: str
    description: str

    @property
    def per_agent(self) -> bool:
        """True if the name needs an agent (or car) name."""
        return "{agent}" in self.name_template

    def name(self, agent: str | None = None) -> str:
        """The concrete topic name; ``agent`` is required exactly when ``per_agent``."""
        if self.per_agent:
            if agent is None:
                raise ValueError(f"topic {self.name_template} needs an agent name")
            _check_agent(agent)
            return self.name_template.format(agent=agent)
        if agent is not None:
            raise ValueError(f"topic {self.name_template} is global; got agent={agent!r}")
        return self.name_template


@dataclass(frozen=True)
class ServiceSpec:
    """One service: name, ROS type (``pkg/srv/Type``) and what it does."""

    name: str
    ros_type: str
    description: str


def _check_agent(agent: str) -> None:
    if not isinstance(agent, str) or not AGENT_RE.fullmatch(agent):
        raise ValueError(f"agent name must match {AGENT_RE.pattern}, got {agent!r}")
    if agent in RESERVED_AGENTS:
        raise ValueError(f"agent name {agent!r} is reserved")


_STATUS_BITS = "1 collided, 2 off track, 4 stale control/braking, 8 respawned"

TOPICS: Mapping[str, TopicSpec] = MappingProxyType({
    "clock": TopicSpec(
        "/clock", "rosgraph_msgs/msg/Clock", DEFAULT_QOS, "s (sim time)",
        "Simulation clock; every header stamp in the stack is in this time base."),
    "race_state": TopicSpec(
        "/race/state", "sensor_msgs/msg/JointState", DEFAULT_QOS,
        "x, y, s, e, progress: m; psi: rad; v: m/s; status: bit flags",
        "Atomic joint state of all cars per tick. name = <car>/<field> for field in "
        "(x, y, psi, v, s, e, progress, status), car-major; position = values. x, y in the "
        "map frame; s = arc length on the centre line; e = lateral offset, left positive; "
        "progress = cumulative arc length incl. laps; status = " + _STATUS_BITS + "."),
    "odom": TopicSpec(
        "/{agent}/odom", "nav_msgs/msg/Odometry", DEFAULT_QOS, "m, rad, m/s",
        "Per-car odometry (agent = car name): frame map, child <car>/base_link, pose from "
        "(x, y, psi), twist.linear.x = v."),
    "control": TopicSpec(
        "/{agent}/control", "sensor_msgs/msg/JointState", DEFAULT_QOS, "a: m/s^2; delta: rad",
        "Control of one agent: name = (accel, steer), position = (a, delta); a reverse-gear "
        "request (a stalled car backing up) adds name reverse, position 1.0; header.stamp = "
        "the stamp of the state it answers."),
    "opinion": TopicSpec(
        "/{agent}/opinion", "sensor_msgs/msg/JointState", DEFAULT_QOS, "1 (opinion state)",
        "Opinion states z of every player in this agent's game: name = <car>/<option> (e.g. "
        "ego/overtake, rival/block), position = z."),
    "cost_weights": TopicSpec(
        "/{agent}/cost_weights", "sensor_msgs/msg/JointState", DEFAULT_QOS, "1 (cost weight)",
        "Cost weights theta of those opinions in this agent's game, same layout as opinion: Neural NOD's "
        "bounded, non-negative map `costs.opinion_weights` of the opinions; the opinions themselves for the "
        "other game policies."),
    "nod_params": TopicSpec(
        "/{agent}/nod_params", "sensor_msgs/msg/JointState", DEFAULT_QOS, "1 (d, b, lam: 1/s)",
        "NOD parameters predicted by the network: name = labels such as d/ego/overtake, "
        "gamma/ego/rival/overtake, lam; position = values."),
    "plan": TopicSpec(
        "/{agent}/plan", "std_msgs/msg/Float64MultiArray", DEFAULT_QOS, "x, y: m; psi: rad; v: m/s",
        "Planned joint trajectory: layout dims (car:<car1>,<car2>.. = N, step = T+1, "
        "field = 4) for (x, y, psi, v), data row-major. No stamp: the bag log time carries it."),
    "events": TopicSpec(
        "/race/events", "std_msgs/msg/String", EVENTS_QOS, "stamp_ns: ns (sim time)",
        "JSON object {stamp_ns, type, cars, detail}; type in (collision, off_track, overtake, "
        "lap, respawn, stale_control, planner_fallback, node_died, summary)."),
    "diagnostics": TopicSpec(
        "/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", DEFAULT_QOS, "solve_ms: ms",
        "Node health. Planner: one DiagnosticStatus nnod_planner/<agent> with key-values solve_ms, "
        "iterations, converged, fallback_used, deadline_misses, policy, and running counts of "
        "rejected and dropped /race/state messages (rejected, dropped, rejected.<reason>, "
        "dropped.<reason>). Simulator: nnod_sim with ticks, stale cars and every control message "
        "accounted for, in total and per car (controls[.<car>].received, accepted, rejected, "
        "rejected.<reason>, dropped.out_of_order, superseded, repeated, lost)."),
})
"""Every topic of the stack, by key."""

SERVICES: Mapping[str, ServiceSpec] = MappingProxyType({
    "reset": ServiceSpec(
        "/race/reset", "std_srvs/srv/Trigger",
        "Reset the race: respawn all cars at their start poses and reset opinions."),
})
"""Every service of the stack, by key."""


def topic_name(key: str, agent: str | None = None) -> str:
    """Concrete topic name for registry ``key`` (``agent`` for per-agent topics)."""
    return _spec(key).name(agent)


def service_name(key: str) -> str:
    """Service name for registry ``key``."""
    try:
        return SERVICES[key].name
    except KeyError:
        raise KeyError(f"unknown service key {key!r}; known: {sorted(SERVICES)}") from None


def find_topic(name: str) -> tuple[str, TopicSpec, str | None] | None:
    """Match a concrete topic name against the registry: (key, spec, agent) or None."""
    for key, spec in TOPICS.items():
        if not spec.per_agent:
            if name == spec.name_template:
                return key, spec, None
            continue
        pattern = re.escape(spec.name_template).replace(re.escape("{agent}"), f"({AGENT_RE.pattern})")
        m = re.fullmatch(pattern, name)
        if m and m.group(1) not in RESERVED_AGENTS:
            return key, spec, m.group(1)
    return None


def qos_profile(spec: TopicSpec | QosSpec | str):
    """rclpy ``QoSProfile`` of a TopicSpec, a registry key or a QosSpec. Imports rclpy lazily
    (the registry itself serves tools and tests without ROS)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    q = spec if isinstance(spec, QosSpec) else (_spec(spec) if isinstance(spec, str) else spec).qos
    return QoSProfile(
        history=HistoryPolicy[q.history.upper()],
        depth=q.depth,
        reliability=ReliabilityPolicy[q.reliability.upper()],
        durability=DurabilityPolicy[q.durability.upper()],
    )


def per_topic(counts: Mapping[str, int]) -> str:
    """"/a 3, /b 5" (sorted by topic) of message counts {topic: n}, or "no topics"."""
    return ", ".join(f"{t} {n}" for t, n in sorted(counts.items())) or "no topics"


def markdown_table() -> str:
    """The README's topic table (one row per topic) followed by the service table."""
    def cell(text: str) -> str:
        # '<car>' would render as an HTML tag; '|' would split the cell.
        return (text.replace("|", "\\|").replace("<", "&lt;").replace(">", "&gt;")
                .replace("\n", " "))

    def shown(template: str) -> str:
        return template.replace("{agent}", "<agent>")

    lines = ["| Topic | Type | QoS | Units | Description |", "|---|---|---|---|---|"]
    for spec in TOPICS.values():
        lines.append(f"| `{shown(spec.name_template)}` | `{spec.ros_type}` | {spec.qos.describe()} "
                     f"| {cell(spec.units)} | {cell(spec.description)} |")
    lines += ["", "| Service | Type | Description |", "|---|---|---|"]
    for svc in SERVICES.values():
        lines.append(f"| `{svc.name}` | `{svc.ros_type}` | {cell(svc.description)} |")
    return "\n".join(lines) + "\n"


def _spec(key: str) -> TopicSpec:
    try:
        return TOPICS[key]
    except KeyError:
        raise KeyError(f"unknown topic key {key!r}; known: {sorted(TOPICS)}") from None

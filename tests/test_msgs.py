"""Topic registry and message wrappers: round trips through real rclpy messages and CDR,
and the validation errors (which field, which topic)."""
import json
import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message

from nnod_msgs_py import topics as T
from nnod_msgs_py import wrappers as W
from nnod_msgs_py.bag import message_class, message_definition

SETTINGS = settings(max_examples=25, deadline=None)
finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
car_names = st.lists(st.from_regex(r"[a-z][a-z0-9_]{0,6}", fullmatch=True)
                     .filter(lambda s: s not in T.RESERVED_AGENTS), min_size=1, max_size=4, unique=True)


def cdr(msg):
    """Round trip through CDR serialisation."""
    return deserialize_message(serialize_message(msg), type(msg))


# ------------------------------------------------------------------------------ registry

BRIEF = {  # key: (name template, type, depth, durability)
    "clock": ("/clock", "rosgraph_msgs/msg/Clock", 10, "volatile"),
    "race_state": ("/race/state", "sensor_msgs/msg/JointState", 10, "volatile"),
    "odom": ("/{agent}/odom", "nav_msgs/msg/Odometry", 10, "volatile"),
    "control": ("/{agent}/control", "sensor_msgs/msg/JointState", 10, "volatile"),
    "opinion": ("/{agent}/opinion", "sensor_msgs/msg/JointState", 10, "volatile"),
    "cost_weights": ("/{agent}/cost_weights", "sensor_msgs/msg/JointState", 10, "volatile"),
    "nod_params": ("/{agent}/nod_params", "sensor_msgs/msg/JointState", 10, "volatile"),
    "plan": ("/{agent}/plan", "std_msgs/msg/Float64MultiArray", 10, "volatile"),
    "events": ("/race/events", "std_msgs/msg/String", 100, "transient_local"),
    "diagnostics": ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", 10, "volatile"),
}


def test_registry_covers_every_topic():
    assert set(T.TOPICS) == set(BRIEF)
    for key, (name, ros_type, depth, durability) in BRIEF.items():
        spec = T.TOPICS[key]
        assert (spec.name_template, spec.ros_type) == (name, ros_type), key
        assert spec.qos == T.QosSpec(depth, "reliable", durability, "keep_last"), key
        assert spec.units and spec.description, key
        message_class(ros_type)  # importable
        assert message_definition(ros_type)  # .msg installed, so bags get a schema
    assert T.SERVICES["reset"].name == T.service_name("reset") == "/race/reset"
    assert T.SERVICES["reset"].ros_type == "std_srvs/srv/Trigger"


def test_topic_names_and_lookup():
    assert T.topic_name("control", "ego") == "/ego/control"
    assert T.topic_name("race_state") == "/race/state"
    for bad in [("control", None), ("race_state", "ego"), ("control", "1ego"), ("control", "a/b"),
                ("plan", "race")]:
        with pytest.raises(ValueError):
            T.topic_name(*bad)
    with pytest.raises(KeyError, match="known"):
        T.topic_name("nope")
    for key, spec in T.TOPICS.items():
        name = spec.name("rival") if spec.per_agent else spec.name()
        assert T.find_topic(name) == (key, spec, "rival" if spec.per_agent else None)
    assert T.find_topic("/race/plan") is None and T.find_topic("/unknown") is None


def test_qos_profile_matches_registry():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
    for key, spec in T.TOPICS.items():
        q = T.qos_profile(key)
        assert q.depth == spec.qos.depth
        assert q.history == HistoryPolicy.KEEP_LAST
        assert q.reliability == ReliabilityPolicy.RELIABLE
        want = DurabilityPolicy.TRANSIENT_LOCAL if key == "events" else DurabilityPolicy.VOLATILE
        assert q.durability == want
    assert T.qos_profile(T.TOPICS["events"]).depth == 100
    with pytest.raises(ValueError):
        T.QosSpec(reliability="sometimes")


def test_markdown_table_has_a_row_per_topic():
    table = T.markdown_table()
    rows = [line for line in table.splitlines() if line.startswith("| `")]
    assert len(rows) == len(T.TOPICS) + len(T.SERVICES)
    for spec in T.TOPICS.values():
        shown = spec.name_template.replace("{agent}", "<agent>")
        mine = [r for r in rows if r.startswith(f"| `{shown}` |")]
        assert len(mine) == 1, shown
        assert f"`{spec.ros_type}`" in mine[0] and spec.qos.describe() in mine[0]
        assert mine[0].count(" | ") == 4  # five cells: no stray '|'
    assert any(r.startswith("| `/race/reset` |") for r in rows)
    assert "<car>" not in table.replace("`", "")  # would render as an HTML tag


# ------------------------------------------------------------------------------ wrappers

@SETTINGS
@given(cars=car_names, data=st.data())
def test_race_state_round_trip(cars, data):
    n = len(cars)
    arr = lambda *shape: np.array(data.draw(st.lists(finite, min_size=int(np.prod(shape)),
                                                     max_size=int(np.prod(shape))))).reshape(shape)
    status = data.draw(st.lists(st.integers(0, 15), min_size=n, max_size=n))
    stamp = data.draw(st.integers(0, 2**31 * 10**9 - 1))
    rs = W.RaceState(stamp, tuple(cars), arr(n, 4), arr(n), arr(n), arr(n), status)
    msg = rs.to_msg()
    assert len(msg.name) == len(msg.position) == 8 * n
    assert msg.name[:8] == [f"{cars[0]}/{f}" for f in W.STATE_FIELDS]
    for back in (W.RaceState.from_msg(msg), W.RaceState.from_msg(cdr(msg))):
        assert back.stamp_ns == stamp and back.cars == tuple(cars)
        for f in ("x", "s", "e", "progress", "status"):
            np.testing.assert_array_equal(getattr(back, f), getattr(rs, f))
        assert back.status.dtype.kind == "i"


def test_control_labelled_vector_plan_round_trip():
    c = W.Control(1_500_000_000, -2.5, 0.125)
    msg = c.to_msg()
    assert list(msg.name) == ["accel", "steer"] and list(msg.position) == [-2.5, 0.125]
    assert W.Control.from_msg(msg) == W.Control.from_msg(cdr(msg)) == c
    assert not c.reverse
    r = W.Control(7, -1.0, 0.2, True)
    msg = r.to_msg()
    assert list(msg.name) == ["accel", "steer", "reverse"] and list(msg.position) == [-1.0, 0.2, 1.0]
    assert W.Control.from_msg(msg) == W.Control.from_msg(cdr(msg)) == r
    with pytest.raises(W.MessageError, match="reverse"):
        W.Control(7, -1.0, 0.2, 1.0)

    labels = ("ego/overtake", "ego/follow", "ego/inside", "ego/outside", "rival/block",
              "rival/inside", "rival/outside")
    lv = W.LabelledVector(7, labels, np.linspace(-1, 1, 7))
    for back in (W.LabelledVector.from_msg(lv.to_msg()), W.LabelledVector.from_msg(cdr(lv.to_msg()))):
        assert back.labels == labels and back.stamp_ns == 7
        np.testing.assert_array_equal(back.values, lv.values)
    nod = W.LabelledVector(0, ("lam", "d/ego/overtake"), [2.0, 0.5])
    assert nod.as_dict() == {"lam": 2.0, "d/ego/overtake": 0.5}

    states = np.random.default_rng(0).normal(size=(2, 21, 4))
    plan = W.Plan(("ego", "rival"), states)
    msg = plan.to_msg()
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [
        ("car:ego,rival", 2, 168), ("step", 21, 84), ("field", 4, 4)]
    np.testing.assert_array_equal(np.asarray(msg.data), states.ravel())
    for back in (W.Plan.from_msg(msg), W.Plan.from_msg(cdr(msg))):
        assert back.cars == ("ego", "rival")
        np.testing.assert_array_equal(back.states, states)


def test_event_diagnostics_odometry_clock_round_trip():
    ev = W.RaceEvent(3_000_000_000, "overtake", ("ego", "rival"), {"gap_m": 1.5, "lap": 2})
    obj = json.loads(ev.to_msg().data)
    assert obj == {"stamp_ns": 3_000_000_000, "type": "overtake", "cars": ["ego", "rival"],
                   "detail": {"gap_m": 1.5, "lap": 2}}
    assert W.RaceEvent.from_msg(ev.to_msg()) == W.RaceEvent.from_msg(cdr(ev.to_msg())) == ev

    d = W.PlannerDiagnostics(42, "ego", 3.1415926, 12, False, True, 3, "neural_nod")
    msg = d.to_msg()
    (status,) = msg.status
    assert status.name == "nnod_planner/ego" and status.level == DiagnosticStatus.WARN
    assert {k.key: k.value for k in status.values}["fallback_used"] == "true"
    assert W.PlannerDiagnostics.from_msg(msg) == W.PlannerDiagnostics.from_msg(cdr(msg), agent="ego") == d
    ok = W.PlannerDiagnostics(42, "rival", 1.0, 3, True, False, 0, "mlp_ig").to_msg()
    assert ok.status[0].level == DiagnosticStatus.OK
    both = DiagnosticArray(status=[msg.status[0], ok.status[0]])
    assert W.PlannerDiagnostics.from_msg(both, agent="rival").policy == "mlp_ig"
    with pytest.raises(W.MessageError, match="expected one status"):
        W.PlannerDiagnostics.from_msg(both)

    odom = W.odometry(5, "ego", [1.0, -2.0, 3.0, 4.5])
    assert (odom.header.frame_id, odom.child_frame_id) == ("map", "ego/base_link")
    q = odom.pose.pose.orientation
    assert math.isclose(2 * math.atan2(q.z, q.w), 3.0) and math.isclose(q.x**2 + q.y**2 + q.z**2 + q.w**2, 1)
    assert odom.twist.twist.linear.x == 4.5
    stamp, car, x4 = W.odometry_state(cdr(odom))
    assert (stamp, car) == (5, "ego")
    np.testing.assert_allclose(x4, [1.0, -2.0, 3.0, 4.5])
    assert W.ns_from_stamp(W.clock(1_234_567_890_123).clock) == 1_234_567_890_123


# ---------------------------------------------------------------------------- validation

def good_state(**kw):
    args = dict(stamp_ns=1, cars=("ego", "rival"), x=np.zeros((2, 4)), s=[0, 1], e=[0, 0],
                progress=[0, 1], status=[0, 9])
    args.update(kw)
    return W.RaceState(**args)


@pytest.mark.parametrize("kw, field", [
    (dict(x=np.zeros((2, 3))), "x"),
    (dict(x=np.zeros((3, 4))), "x"),
    (dict(s=[0.0, np.nan]), "s"),
    (dict(e=[np.inf, 0]), "e"),
    (dict(progress=[0.0]), "progress"),
    (dict(status=[0, 16]), "status"),
    (dict(status=[0.5, 0]), "status"),
    (dict(cars=("ego", "ego")), "cars"),
    (dict(cars=("ego", "a/b")), "cars"),
    (dict(stamp_ns=-1), "stamp_ns"),
    (dict(stamp_ns=1.5), "stamp_ns"),
])
def test_race_state_rejects(kw, field):
    with pytest.raises(W.MessageError) as err:
        good_state(**kw)
    assert err.value.field == field and "/race/state" in str(err.value) and field in str(err.value)


def test_from_msg_rejects_wrong_layouts():
    msg = good_state().to_msg()
    msg.position = list(msg.position)[:-1]
    with pytest.raises(W.MessageError, match="position"):
        W.RaceState.from_msg(msg)
    msg = good_state().to_msg()
    msg.name = list(msg.name[:7]) + ["ego/zzz"] + list(msg.name[8:])
    with pytest.raises(W.MessageError, match="name"):
        W.RaceState.from_msg(msg)

    def control(names, pos):
        m = W.JointState()
        m.name, m.position = names, pos
        return m

    for names, pos, field in [(["steer", "accel"], [0.0, 0.0], "name"), (["accel"], [0.0], "name"),
                              (["accel", "steer"], [0.0, 0.0, 1.0], "position"),
                              (["accel", "steer"], [np.nan, 0.0], "a"),
                              (["accel", "steer"], [0.0, np.inf], "delta"),
                              (["accel", "steer", "reverse"], [0.0, 0.0, 0.5], "position"),
                              (["accel", "steer", "reverse"], [0.0, 0.0, np.nan], "position"),
                              (["accel", "steer", "gear"], [0.0, 0.0, 1.0], "name")]:
        with pytest.raises(W.MessageError) as err:
            W.Control.from_msg(control(names, pos), topic="/ego/control")
        assert err.value.field == field and str(err.value).startswith("/ego/control:")
    with pytest.raises(W.MessageError, match="expected JointState"):
        W.Control.from_msg(W.String())

    with pytest.raises(W.MessageError, match="values"):
        W.LabelledVector(0, ("a", "b"), [1.0])
    with pytest.raises(W.MessageError, match="values"):
        W.LabelledVector.from_msg(control(["a", "b"], [1.0, np.inf]), topic="/ego/opinion")
    with pytest.raises(W.MessageError, match="labels"):
        W.LabelledVector(0, ("a", "a"), [1.0, 2.0])

    with pytest.raises(W.MessageError, match="states"):
        W.Plan(("ego",), np.zeros((2, 3, 4)))
    with pytest.raises(W.MessageError, match="states"):
        W.Plan(("ego",), np.full((1, 3, 4), np.nan))
    good = W.Plan(("ego", "rival"), np.zeros((2, 3, 4)))
    for mutate, field in [(lambda m: setattr(m.layout.dim[1], "stride", 5), "layout.dim"),
                          (lambda m: setattr(m.layout.dim[0], "label", "cars"), "layout.dim"),
                          (lambda m: setattr(m, "data", list(m.data)[:-1]), "data"),
                          (lambda m: setattr(m.layout.dim[0], "label", "car:ego"), "layout.dim[0]")]:
        msg = good.to_msg()
        mutate(msg)
        with pytest.raises(W.MessageError) as err:
            W.Plan.from_msg(msg, topic="/ego/plan")
        assert err.value.field == field and "/ego/plan" in str(err.value)


def test_event_and_diagnostics_reject():
    with pytest.raises(W.MessageError, match="type"):
        W.RaceEvent(0, "crash")
    with pytest.raises(W.MessageError, match="detail"):
        W.RaceEvent(0, "lap", ("ego",), {"t": float("nan")})
    with pytest.raises(W.MessageError, match="detail"):
        W.RaceEvent(0, "lap", ("ego",), {"t": object()})
    for text in ["not json", json.dumps({"type": "lap"}),
                 '{"stamp_ns": 1, "type": "lap", "cars": [], "detail": {"x": NaN}}',
                 json.dumps({"stamp_ns": 1, "type": "lap", "cars": "ego", "detail": {}})]:
        with pytest.raises(W.MessageError):
            W.RaceEvent.from_msg(W.String(data=text))
    with pytest.raises(W.MessageError, match="solve_ms"):
        W.PlannerDiagnostics(0, "ego", -1.0, 1, True, False, 0, "p")
    with pytest.raises(W.MessageError, match="iterations"):
        W.PlannerDiagnostics(0, "ego", 1.0, 1.5, True, False, 0, "p")
    msg = W.PlannerDiagnostics(0, "ego", 1.0, 1, True, False, 0, "p").to_msg()
    msg.status[0].values = [kv for kv in msg.status[0].values if kv.key != "policy"]
    with pytest.raises(W.MessageError, match="policy"):
        W.PlannerDiagnostics.from_msg(msg)
    with pytest.raises(W.MessageError, match="x4"):
        W.odometry(0, "ego", [0.0, 0.0, np.nan, 1.0])


def test_per_topic_counts_line():
    from nnod_msgs_py.topics import per_topic

    assert per_topic({"/b": 5, "/a": 3}) == "/a 3, /b 5"
    assert per_topic({}) == "no topics"

"""nnod-race's own ROS node: it watches /race/state, /race/events and /diagnostics, publishes
node_died events, and gives the race's outcome from the states it saw when the sim wrote none.
"""
from __future__ import annotations

import numpy as np


class Monitor:
    """The launcher's own node: watches /race/state and /race/events."""

    def __init__(self, cars):
        from rclpy.node import Node
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String

        from nnod_msgs_py.topics import qos_profile, topic_name

        self.node = Node("nnod_race")
        self.cars = cars
        self.first = self.last = None
        self.events: list = []
        self.node.create_subscription(JointState, topic_name("race_state"), self._on_state, qos_profile("race_state"))
        self.node.create_subscription(String, topic_name("events"), self._on_event, qos_profile("events"))
        from diagnostic_msgs.msg import DiagnosticArray

        self.planner_counts: dict = {}  # agent -> the newest counts on /diagnostics
        self.node.create_subscription(DiagnosticArray, topic_name("diagnostics"), self._on_diag,
                                      qos_profile("diagnostics"))
        self.pub_events = self.node.create_publisher(String, topic_name("events"), qos_profile("events"))

    def _on_state(self, msg):
        from nnod_msgs_py.wrappers import RaceState

        try:
            st = RaceState.from_msg(msg)
        except ValueError:
            return
        if self.first is None:
            self.first = st
        self.last = st

    def _on_event(self, msg):
        from nnod_msgs_py.wrappers import RaceEvent

        try:
            self.events.append(RaceEvent.from_msg(msg))
        except ValueError:
            pass

    def _on_diag(self, msg):
        from nnod_msgs_py.wrappers import PlannerDiagnostics

        try:
            d = PlannerDiagnostics.from_msg(msg)
        except ValueError:
            return
        self.planner_counts[d.agent] = dict(d.counts)

    def car_state(self, car: str):
        """(stamp_ns, v, status) of `car` in the newest state, or None."""
        st = self.last
        if st is None or car not in st.cars:
            return None
        i = st.cars.index(car)
        return st.stamp_ns, float(st.x[i, 3]), int(st.status[i])

    def node_died(self, name: str, rc) -> None:
        from nnod_msgs_py.wrappers import RaceEvent

        stamp = self.last.stamp_ns if self.last is not None else 0
        try:
            self.pub_events.publish(RaceEvent(stamp, "node_died", (), {"node": name, "returncode": rc}).to_msg())
        except ValueError:
            pass

    def summary_from_states(self, length: float | None = None) -> dict | None:
        """Outcome (race_sim.race.outcome) from the first and last states seen (positions
        s_init + progress with s_init = s - progress of the first state, each car within half a
        lap of the ego as the sim has them (`race.start_positions`) if the lap `length` (m) is
        given)."""
        from nnod_msgs_py.wrappers import CarStatus
        from race_sim.race import RaceState, outcome, start_positions

        if self.first is None or self.last is None or len(self.last.cars) < 2:
            return None
        f, l = self.first, self.last
        s_init = f.s - f.progress
        if length is not None:
            s_init = start_positions(s_init, length)

        def state(m):
            st = np.asarray(m.status, int)
            return RaceState(m.x, m.progress, m.s, s_init, (st & int(CarStatus.COLLIDED)) > 0,
                             (st & int(CarStatus.OFF_TRACK)) > 0, np.zeros(len(m.cars), int), 0)

        o = outcome(state(f), state(l))
        return dict(safe=bool(o.safe), overtook=bool(o.overtook), leading_distance_m=float(o.leading_distance),
                    lap_time_s=None, sim_time_s=l.stamp_ns / 1e9, source="launcher /race/state")

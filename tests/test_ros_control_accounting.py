"""Every control message is accounted for (issue #12): a 1 kHz flood of controls on
/ego/control (valid ones mixed with each kind of malformed one) from this test process to a
real nnod-sim process over real DDS. The sim's /diagnostics then account for every message
sent: received + lost == sent, and received == accepted + rejected + dropped; every rejection
reason is counted and logged. Before, about 31 % of such a flood was never counted anywhere
and only the first 5 and every 100th rejection reached the log."""
from __future__ import annotations

import contextlib
import math
import time

import yaml

from rosutil import Listener, NodeProcess, script

N_SENT = 2000
N_BURST = 20000


def test_control_flood_is_fully_accounted_for(tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from nnod_msgs_py.topics import qos_profile
    from nnod_msgs_py.wrappers import stamp_from_ns

    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": {
        "cars": ["ego", "rival"], "lockstep": False, "track": "default", "duration": 0.0,
        "startup_timeout": 0.5, "diagnostics_period": 0.5}}}))
    deep = qos_profile("diagnostics")
    deep.depth = 1000
    with contextlib.ExitStack() as stack:
        lis = stack.enter_context(Listener({"/diagnostics": (DiagnosticArray, deep),
                                            "/clock": (Clock, qos_profile("clock"))}, name="test_flood"))
        sim = stack.enter_context(NodeProcess("nnod_sim", [script("nnod-sim"), "--ros-args", "--params-file",
                                                           str(params)], tmp_path))
        lis.wait_for(lambda: lis.get("/clock") and lis.get("/clock")[-1].clock.sec >= 1, 120,
                     "the sim to run for 1 s", alive=(sim,))
        pub = lis.publisher("/ego/control", JointState, qos_profile("control"))
        lis.wait_for(lambda: pub.get_subscription_count() >= 1, 20, "the sim to subscribe", alive=(sim,))

        def marker():
            time.sleep(0.5)
            m = JointState(name=["accel", "steer"], position=[-1.0, 0.0])
            m.header.stamp = stamp_from_ns(0)
            pub.publish(m)

        # Handshake: the sim cannot count what DDS dropped before its reader matched this
        # writer (it sees sequence numbers only from the first delivered message on), so valid
        # controls go out until one is received; the settled counts are the baseline.
        def received():
            return int(lis.sim_diagnostics().get("controls.ego.received", 0))

        deadline = time.monotonic() + 60
        while not received():
            assert time.monotonic() < deadline, "the sim never received a handshake control"
            marker()
        n0 = len(lis.get("/diagnostics"))
        settled = lis.wait_for(lambda: _settled(lis, n0), 30, "the sim's counts to settle", alive=(sim,))
        base = {k: int(v) for k, v in settled.items() if k.startswith("controls.")}

        kinds = {"bad_layout": 0, "non_finite": 0, "future_stamp": 0}
        t_start = time.monotonic()
        for k in range(N_SENT):
            m = JointState(name=["accel", "steer"], position=[-1.0, 0.0])
            m.header.stamp = stamp_from_ns(0)
            if k % 10 == 3:
                m.name = ["a", "b"]
                kinds["bad_layout"] += 1
            elif k % 10 == 6:
                m.position = [math.nan, 0.0]
                kinds["non_finite"] += 1
            elif k % 10 == 9:
                m.header.stamp = stamp_from_ns(10**15)
                kinds["future_stamp"] += 1
            pub.publish(m)
            # ~1 kHz
            while time.monotonic() < t_start + (k + 1) * 1e-3:
                pass
        marker()  # a loss is seen at the next message that arrives: one more, after a pause

        def done():
            d = lis.sim_diagnostics()
            got = delta(d, "received") + delta(d, "lost")
            return d if got >= N_SENT + 1 else None

        def delta(d, key):
            k = f"controls.ego.{key}"
            return int(d.get(k, 0)) - base.get(k, 0)

        d = lis.wait_for(done, 30, f"the sim to account for {N_SENT + 1} controls", alive=(sim,))
        c = lambda key: delta(d, key)  # noqa: E731 (reads the latest d)
        assert c("received") + c("lost") == N_SENT + 1, d
        assert c("received") == c("accepted") + c("rejected") + c("dropped"), d
        assert c("received") >= 0.5 * N_SENT, d        # the queue is drained, not overwritten
        if c("lost") == 0:
            for kind, n in kinds.items():
                assert c(f"rejected.{kind}") == n, (kind, d)
        for kind in kinds:
            assert c(f"rejected.{kind}") > 0, (kind, d)
            assert f"({kind}," in sim.output(), kind
        assert int(d["controls.received"]) == int(d["controls.ego.received"])  # the rival sent nothing
        assert int(d["rejected_controls/ego"]) == int(d["controls.ego.rejected"])

        # A burst as fast as this process can publish: whatever DDS drops (the publisher's
        # keep_last history overwrites unsent samples) is counted as lost.
        for _ in range(N_BURST):
            m = JointState(name=["accel", "steer"], position=[-1.0, 0.0])
            m.header.stamp = stamp_from_ns(0)
            pub.publish(m)
        marker()
        total = N_SENT + 1 + N_BURST + 1

        def done2():
            d = lis.sim_diagnostics()
            got = delta(d, "received") + delta(d, "lost")
            return d if got >= total else None

        d = lis.wait_for(done2, 30, f"the sim to account for {total} controls", alive=(sim,))
        assert c("received") + c("lost") == total, d
        assert c("received") == c("accepted") + c("rejected") + c("dropped"), d
        assert sim.alive


def _settled(lis, n0: int) -> dict | None:
    """The sim's newest diagnostics once two consecutive /diagnostics reports after the first
    n0 agree on the control counts (nothing in flight), else None."""
    msgs = [m for m in lis.get("/diagnostics")[n0:] if any(s.name == "nnod_sim" for s in m.status)]
    if len(msgs) < 2:
        return None
    a, b = ({k.key: k.value for s in m.status if s.name == "nnod_sim" for k in s.values
             if k.key.startswith("controls.")} for m in msgs[-2:])
    return lis.sim_diagnostics() if a == b else None

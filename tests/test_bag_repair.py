"""Bags survive crashes (issue #12): a recorder SIGKILLed over real DDS leaves a bag that the
seeking readers refuse; `nnod-bag repair` rewrites it into a complete one that rosbags'
AnyReader and mcap's reader with CRC validation read in full; the loss is <= 0.5 s of sim time.
The bag tools exit non-zero with a clear message on a file that is not a readable bag (an MCAP
magic followed by garbage) or that holds no messages."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from nnod_msgs_py.bag import MAGIC, BagReader, BagTruncatedWarning, BagWriter

HERE = Path(__file__).resolve().parent
PUBLISHER = HERE / "ros_publisher_helper.py"
BIN = Path(sys.executable).parent
RATE = 50.0




def tool(*args, timeout=120):
    out = subprocess.run([str(BIN / args[0]), *map(str, args[1:])], capture_output=True, text=True,
                         timeout=timeout)
    return out.returncode, out.stdout + out.stderr


def seeking_reads(path):
    """(rosbags count, mcap validating count) or the exception each raised."""
    res = []
    try:
        with AnyReader([Path(path)]) as r:
            res.append(sum(1 for _ in r.messages()))
    except Exception as exc:  # noqa: BLE001 - what a user would see
        res.append(exc)
    try:
        with open(path, "rb") as f:
            res.append(sum(1 for _ in make_reader(f, validate_crcs=True).iter_messages()))
    except Exception as exc:  # noqa: BLE001
        res.append(exc)
    return res


def test_sigkilled_recorder_bag_is_repaired(tmp_path, procs):
    bag = tmp_path / "killed.mcap"
    progress = tmp_path / "progress.txt"
    rec = procs([BIN / "nnod-record", "--output", bag], "record")
    pub = procs([sys.executable, PUBLISHER, "--ticks", 600, "--rate", RATE, "--progress", progress], "publisher")
    deadline = time.monotonic() + 60
    tick = -1
    while tick < 150:  # 3 s of recording
        assert time.monotonic() < deadline and pub.poll() is None, pub.log_path.read_text()
        time.sleep(0.02)
        if progress.exists():
            try:
                tick = int(progress.read_text().split()[0])
            except (IndexError, ValueError):
                pass
    os.kill(rec.pid, signal.SIGKILL)
    last_stamp = int(progress.read_text().split()[1])
    assert rec.wait(timeout=10) == -signal.SIGKILL
    os.killpg(pub.pid, signal.SIGKILL)

    # What a crash leaves: the streaming reader recovers it, the seeking readers refuse it.
    with pytest.warns(BagTruncatedWarning):
        streamed = list(BagReader(bag).records())
    msgs = [rec for kind, _, _, rec in streamed if kind == "message"]
    chans = {c.topic: c for kind, c, _, _ in streamed if kind == "channel"}
    assert len(msgs) > 100
    assert {"/clock", "/race/state", "/ego/control"} <= set(chans)
    for c in chans.values():  # QoS and type hash recorded with the first message already
        assert yaml.safe_load(c.metadata["offered_qos_profiles"])[0]["reliability"] == "reliable"
        assert c.metadata["topic_type_hash"].startswith("RIHS01_")
    before = seeking_reads(bag)
    assert all(isinstance(r, Exception) for r in before), before
    loss_s = (last_stamp - max(m.log_time for m in msgs)) / 1e9
    assert loss_s <= 0.5, f"lost {loss_s:.2f} s of sim time"

    # Repair into a new file, then in place.
    fixed = tmp_path / "fixed.mcap"
    rc, out = tool("nnod-bag", "repair", bag, fixed)
    assert rc == 0, out
    assert f"{len(msgs)} messages" in out and "was truncated" in out
    assert seeking_reads(fixed) == [len(msgs), len(msgs)]
    with open(fixed, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(msgs)
        assert summary.statistics.message_end_time == max(m.log_time for m in msgs)
        assert summary.chunk_indexes, "no chunk indexes"
        for c in summary.channels.values():
            assert c.metadata == chans[c.topic].metadata
        got = [(m.log_time, m.publish_time, m.sequence, bytes(m.data)) for _, _, m in reader.iter_messages(log_time_order=False)]
        (meta,) = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
    assert got == [(m.log_time, m.publish_time, m.sequence, bytes(m.data)) for m in msgs]
    info = yaml.safe_load(meta.metadata["serialized_metadata"])
    assert info["message_count"] == len(msgs) and info["storage_identifier"] == "mcap"
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    assert sum(counts.values()) == len(msgs) and set(counts) == set(chans)
    with AnyReader([fixed]) as r:
        assert {c.topic: c.msgcount for c in r.connections} == counts
        assert r.connections[0].ext.offered_qos_profiles
    BagReader(fixed).metadata()  # our reader: complete now
    reader = BagReader(fixed)
    assert sum(1 for _ in reader.messages(raw=True)) == len(msgs) and reader.truncated is False

    rc, out = tool("nnod-bag", "repair", bag)  # in place
    assert rc == 0, out
    assert seeking_reads(bag) == [len(msgs), len(msgs)]
    rc, out = tool("nnod-bag", "info", bag)
    assert rc == 0 and "complete" in out and "/race/state" in out, out


def test_bag_tools_refuse_garbage_and_empty_bags(tmp_path):
    garbage = tmp_path / "garbage.mcap"
    junk = bytearray(np.random.default_rng(7).bytes(4096))
    junk[0] = 0xAB  # not the Header opcode (0x01) that must follow the magic
    garbage.write_bytes(MAGIC + bytes(junk))
    empty = tmp_path / "empty.mcap"
    BagWriter(empty).close()  # a complete bag with no messages
    text = tmp_path / "text.mcap"
    text.write_text("hello\n")
    for path, why in ((garbage, "not a readable MCAP bag"), (empty, "holds no messages"),
                      (text, "not an MCAP file"), (tmp_path / "missing.mcap", "no such bag file")):
        out_rrd = tmp_path / f"{path.stem}.rrd"
        rc, out = tool("nnod-bag2rerun", path, out_rrd)
        assert rc == 1, (path, out)
        assert why in out and "truncated" not in out, out
        assert not out_rrd.exists() or out_rrd.stat().st_size == 0 or path == empty
        for args in (("repair", path, tmp_path / "o.mcap"), ("info", path)):
            rc, out = tool("nnod-bag", *args)
            assert rc == 1 and why in out, (args, out)
        assert not (tmp_path / "o.mcap").exists()
    rc, out = tool("nnod-replay", garbage, "--rate", "10")
    assert rc == 1 and "not a readable MCAP bag" in out, out

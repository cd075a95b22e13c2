"""BagWriter / QueuedBagWriter / recover: files read back by independent readers (rosbags, mcap)."""
import struct
import threading
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import QosDurability, QosReliability
from rosbags.typesys import Stores, get_typestore

from tentacle_interfaces import contract
from tentacle_policy import ros2msg
from tentacle_policy.mcap_writer import BagWriter, QueuedBagWriter, recover, type_hash

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types


def joint_state(i: int) -> bytes:
    """A JointState in CDR (serialized by rosbags, independently of the code under test)."""
    msg = T["sensor_msgs/msg/JointState"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=100 + i, nanosec=7),
                                        frame_id="base"),
        name=["joint_1", "joint_2"], position=np.array([0.01 * i, -0.02 * i]),
        velocity=np.array([], float), effort=np.array([], float))
    return bytes(STORE.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


def point(i: int) -> bytes:
    msg = T["geometry_msgs/msg/PointStamped"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=i, nanosec=0),
                                        frame_id="base"),
        point=T["geometry_msgs/msg/Point"](x=0.1 * i, y=0.2, z=0.0))
    return bytes(STORE.serialize_cdr(msg, "geometry_msgs/msg/PointStamped"))


def read_all(path: Path):
    """(topic, log_time, rawdata, decoded) of every message, with rosbags' AnyReader."""
    with AnyReader([path]) as reader:
        return [(c.topic, t, raw, reader.deserialize(raw, c.msgtype))
                for c, t, raw in reader.messages()], list(reader.connections)


def write_sample(path: Path, n: int = 50, flush_every: int = 0) -> BagWriter:
    bag = BagWriter(path)
    js = bag.add_topic("/tentacle/joint_states", "sensor_msgs/msg/JointState", contract.TOPICS["joint_states"].qos)
    goal = bag.add_topic("/tentacle/goal", "geometry_msgs/msg/PointStamped", contract.TOPICS["goal"].qos)
    bag.add_metadata("run", {"namespace": "/tentacle"})
    for i in range(n):
        bag.write(js, joint_state(i), log_time=1_000 + 10 * i, publish_time=ros2msg.header_stamp_ns(joint_state(i)))
        if i % 10 == 0:
            bag.write(goal, point(i), log_time=1_001 + 10 * i)
        if flush_every and (i + 1) % flush_every == 0:
            bag.flush()
    return bag


def test_bag_is_rosbag2_layout_and_decodes_with_rosbags(tmp_path):
    path = tmp_path / "a.mcap"
    write_sample(path).close()
    messages, connections = read_all(path)
    by_topic = {c.topic: c for c in connections}
    assert by_topic["/tentacle/joint_states"].msgtype == "sensor_msgs/msg/JointState"
    assert by_topic["/tentacle/joint_states"].msgcount == 50
    assert by_topic["/tentacle/goal"].msgcount == 5
    qos = by_topic["/tentacle/goal"].ext.offered_qos_profiles[0]
    assert (qos.reliability, qos.durability, qos.depth) == (QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, 1)
    assert by_topic["/tentacle/joint_states"].ext.offered_qos_profiles[0].durability == QosDurability.VOLATILE
    assert all(c.ext.serialization_format == "cdr" for c in connections)
    js = [m for m in messages if m[0] == "/tentacle/joint_states"]
    assert [m[2] for m in js] == [joint_state(i) for i in range(50)]  # bytes untouched, in order
    assert [m[1] for m in js] == [1_000 + 10 * i for i in range(50)]
    assert [m[3].position.tolist() for m in js] == [[0.01 * i, -0.02 * i] for i in range(50)]
    assert [m[3].point.x for m in messages if m[0] == "/tentacle/goal"] == [0.1 * i for i in range(0, 50, 10)]

    with open(path, "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert {s.name: s.encoding for s in summary.schemas.values()} == {
            "sensor_msgs/msg/JointState": "ros2msg", "geometry_msgs/msg/PointStamped": "ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        assert {c.topic: c.metadata["topic_type_hash"] for c in summary.channels.values()} == {
            "/tentacle/joint_states": type_hash("sensor_msgs/msg/JointState"),
            "/tentacle/goal": type_hash("geometry_msgs/msg/PointStamped")}
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        assert summary.statistics.message_count == 55
        seqs = {}
        for _, channel, message in reader.iter_messages():
            seqs.setdefault(channel.topic, []).append((message.sequence, message.publish_time))
        assert seqs["/tentacle/joint_states"] == [(i + 1, (100 + i) * 10**9 + 7) for i in range(50)]
        assert seqs["/tentacle/goal"] == [(k + 1, 1_001 + 100 * k) for k in range(5)]  # default: log time
        assert [(m.name, m.metadata) for m in reader.iter_metadata()] == [("run", {"namespace": "/tentacle"})]


def test_never_overwrites_and_rejects_bad_input(tmp_path):
    path = tmp_path / "a.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(FileExistsError):
        BagWriter(path)
    assert path.read_bytes() == b"precious"
    bag = BagWriter(tmp_path / "b.mcap")
    bag.add_topic("/x", "geometry_msgs/msg/PointStamped", contract.RELIABLE)
    with pytest.raises(ValueError, match="already has a channel"):
        bag.add_topic("/x", "geometry_msgs/msg/PointStamped", contract.RELIABLE)
    with pytest.raises(ros2msg.DefinitionError, match="geometry_msgs/msg/Nope"):
        bag.add_topic("/y", "geometry_msgs/msg/Nope", contract.RELIABLE)
    with pytest.raises(TypeError, match="must be str"):
        bag.add_metadata("run", {"count": 3})
    bag.close()
    with pytest.raises(ValueError, match="flush_period"):
        BagWriter(tmp_path / "c.mcap", flush_period=0)


def test_flushed_chunks_survive_a_writer_that_never_closes(tmp_path):
    """What a killed recorder leaves: rosbags rejects it, recover() keeps the flushed chunks."""
    path = tmp_path / "killed.mcap"
    write_sample(path, n=50, flush_every=20)  # chunks closed after 20 and 40 messages, never closed
    with pytest.raises(AnyReaderError):
        read_all(path)
    assert recover(path, tmp_path / "fixed.mcap") == 20 + 2 + 20 + 2  # joint_states + goal
    messages, _ = read_all(tmp_path / "fixed.mcap")
    js = [m for m in messages if m[0] == "/tentacle/joint_states"]
    assert [m[2] for m in js] == [joint_state(i) for i in range(40)]
    with open(tmp_path / "fixed.mcap", "rb") as fh:
        reader = make_reader(fh)
        assert [m.name for m in reader.iter_metadata()] == ["run"]
        assert reader.get_header().profile == "ros2"


def test_recover_cuts_torn_records_at_any_byte(tmp_path):
    path = tmp_path / "full.mcap"
    write_sample(path, n=60, flush_every=10).close()
    data = path.read_bytes()
    ends = []  # message count at the end of each complete chunk
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        times = [message.log_time for _, _, message in reader.iter_messages()]
        for index in reader.get_summary().chunk_indexes:
            ends.append((index.chunk_start_offset + index.chunk_length,
                         sum(index.message_start_time <= t <= index.message_end_time for t in times)))
    assert len(ends) == 6
    header_end = 8 + 9 + struct.unpack_from("<Q", data, 9)[0]
    rng = np.random.default_rng(0)
    for n, cut in enumerate(sorted(rng.integers(header_end, len(data), 25))):
        torn = tmp_path / f"torn{n}.mcap"
        torn.write_bytes(data[:cut])
        expected = sum(count for end, count in ends if end <= cut)
        assert recover(torn, tmp_path / f"fixed{n}.mcap") == expected, cut
        assert len(read_all(tmp_path / f"fixed{n}.mcap")[0]) == expected
    assert recover(path, tmp_path / "copy.mcap") == 60 + 6  # a finished file is copied whole
    torn = tmp_path / "header_only.mcap"
    torn.write_bytes(data[:12])
    with pytest.raises(ValueError, match="no complete MCAP header"):
        recover(torn, tmp_path / "nothing.mcap")


def test_queued_writer_writes_in_order_and_drops_loudly_when_full(tmp_path):
    bag = BagWriter(tmp_path / "q.mcap")
    js = bag.add_topic("/tentacle/joint_states", "sensor_msgs/msg/JointState", contract.RELIABLE)
    warnings = []
    queued = QueuedBagWriter(bag, max_queue_bytes=10 << 20, warn=warnings.append)
    queued.put_metadata("run", {"a": "b"})
    for i in range(500):
        assert queued.put(js, joint_state(i), log_time=i + 1)
    queued.close()
    assert warnings == [] and not queued.dropped
    messages, _ = read_all(tmp_path / "q.mcap")
    assert [m[2] for m in messages] == [joint_state(i) for i in range(500)]

    bag = BagWriter(tmp_path / "full.mcap")
    js = bag.add_topic("/tentacle/joint_states", "sensor_msgs/msg/JointState", contract.RELIABLE)
    queued = QueuedBagWriter(bag, max_queue_bytes=len(joint_state(0)) - 1, warn=warnings.append)
    assert not any(queued.put(js, joint_state(i), log_time=i + 1) for i in range(3))
    queued.close()
    assert queued.dropped[js] == 3
    assert len(warnings) == 1 and "DROPPING messages, 1 so far" in warnings[0] and "max_queue_bytes" in warnings[0]


def test_queued_writer_reports_a_failing_writer(tmp_path):
    bag = BagWriter(tmp_path / "e.mcap")
    js = bag.add_topic("/tentacle/joint_states", "sensor_msgs/msg/JointState", contract.RELIABLE)
    warnings, failed = [], threading.Event()
    queued = QueuedBagWriter(bag, warn=lambda text: (warnings.append(text), failed.set()))
    queued.put_metadata("bad", {"n": 1})  # not a str: the writer thread fails on it
    assert failed.wait(10)
    assert not queued.put(js, joint_state(0), log_time=1)
    with pytest.raises(TypeError, match="must be str"):
        queued.close()
    assert "failed" in warnings[0] and "DROPPING" in warnings[1] and "writer failed" in warnings[1]
    assert bag.closed  # the file is still finished: what came before the error is readable
    read_all(tmp_path / "e.mcap")


def test_queued_writer_closes_an_idle_chunk_within_the_flush_period(tmp_path):
    """No further message needed: the thread's own timeout closes the chunk (a kill keeps it)."""
    import time

    bag = BagWriter(tmp_path / "idle.mcap", flush_period=0.2)
    js = bag.add_topic("/tentacle/joint_states", "sensor_msgs/msg/JointState", contract.RELIABLE)
    queued = QueuedBagWriter(bag, warn=print)
    for i in range(10):
        queued.put(js, joint_state(i), log_time=i + 1)
    deadline, n = time.monotonic() + 10, 0
    while n < 10 and time.monotonic() < deadline:
        (tmp_path / "r.mcap").unlink(missing_ok=True)
        n = recover(tmp_path / "idle.mcap", tmp_path / "r.mcap")
    assert n == 10, "the idle chunk was not closed within 10 s"
    queued.close()

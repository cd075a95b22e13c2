"""Bag directories (bag_dir): read back by rosbags' rosbag2 Reader, metadata.yaml included.

rosbags is an independent reader of rosbag2 bags: ``rosbags.rosbag2.Reader`` opens the
directory through its metadata.yaml (topics, types, counts, type hashes come from there)
and the MCAP files it names. The message bytes are serialized by rosbags too.
"""
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from ament_index_python.packages import get_package_share_directory
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from tentacle_interfaces import contract
from tentacle_policy import ros2msg
from tentacle_policy.bag_dir import BagDirWriter, check_bag_name, recover_bag, reindex
from tentacle_policy.mcap_writer import type_hash

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
# sensor_msgs/msg/JointState's hash as upstream rosidl generates it for Jazzy's common_interfaces
# (joint_state__description.c: 0xa1, 0x3e, 0xe3, 0xa3, ...): our lookup must agree with it.
JOINT_STATE_RIHS01 = "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"


def joint_state(i: int) -> bytes:
    msg = T["sensor_msgs/msg/JointState"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=100 + i, nanosec=0),
                                        frame_id="base"),
        name=["joint_1"], position=np.array([float(i)]), velocity=np.array([], float), effort=np.array([], float))
    return bytes(STORE.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


def installed_hash(package: str, name: str) -> str:
    data = json.loads((Path(get_package_share_directory(package)) / "msg" / f"{name}.json").read_text())
    return data["type_hashes"][0]["hash_string"]


def write_bag(directory: Path, n: int, *, close=True, flush_every=0, custom_data=None) -> BagDirWriter:
    bag = BagDirWriter(directory, custom_data=custom_data)
    js = bag.add_topic("/tentacle/joint_states", "sensor_msgs/msg/JointState", contract.TOPICS["joint_states"].qos)
    bag.add_topic("/tentacle/episode", "tentacle_interfaces/msg/Episode", contract.TOPICS["episode"].qos)
    for i in range(n):
        bag.write(js, joint_state(i), log_time=5_000 + 10 * i)
        if flush_every and (i + 1) % flush_every == 0:
            bag.flush()
    if close:
        bag.close()
    return bag


def rosbag2_records(path: Path) -> list[dict]:
    """The ``rosbag2`` metadata records of an MCAP file, serialized_metadata parsed."""
    from mcap.stream_reader import StreamReader
    from mcap.records import Metadata

    with open(path, "rb") as fh:  # a scan: works for a file without summary too
        records = []
        try:
            for r in StreamReader(fh, skip_magic=False).records:
                if isinstance(r, Metadata) and r.name == "rosbag2":
                    records.append(yaml.safe_load(r.metadata["serialized_metadata"]))
        except Exception:  # a torn end
            pass
    return records


def test_type_hash_is_the_installed_one_and_upstreams():
    assert type_hash("sensor_msgs/msg/JointState") == JOINT_STATE_RIHS01
    assert type_hash("sensor_msgs/JointState") == JOINT_STATE_RIHS01
    assert type_hash("tentacle_interfaces/msg/Episode") == installed_hash("tentacle_interfaces", "Episode")
    assert type_hash("tentacle_interfaces/msg/Episode").startswith("RIHS01_")
    with pytest.raises(ros2msg.DefinitionError, match=r"sensor_msgs/msg/Nope: no type hash in .*Nope\.json"):
        type_hash("sensor_msgs/msg/Nope")


def test_bag_directory_is_read_by_rosbags_with_metadata_yaml(tmp_path):
    bag = tmp_path / "bags" / "run1"
    write_bag(bag, 30, custom_data={"robot": "tentacle"})
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run1_0.mcap"]
    with Reader(bag) as reader:  # through metadata.yaml
        by_topic = {c.topic: c for c in reader.connections}
        assert {t: (c.msgtype, c.msgcount, c.digest) for t, c in by_topic.items()} == {
            "/tentacle/joint_states": ("sensor_msgs/msg/JointState", 30, JOINT_STATE_RIHS01),
            "/tentacle/episode": ("tentacle_interfaces/msg/Episode", 0,
                                  installed_hash("tentacle_interfaces", "Episode"))}
        qos = by_topic["/tentacle/joint_states"].ext.offered_qos_profiles[0]
        assert (qos.depth, qos.reliability.name, qos.durability.name) == (10, "RELIABLE", "VOLATILE")
        assert [(c.topic, t, raw) for c, t, raw in reader.messages()] == [
            ("/tentacle/joint_states", 5_000 + 10 * i, joint_state(i)) for i in range(30)]
        assert (reader.start_time, reader.end_time, reader.message_count) == (5_000, 5_290 + 1, 30)
        assert reader.storage.metadata.custom == {"robot": "tentacle"} and reader.ros_distro == "jazzy"
    with AnyReader([bag]) as reader:  # types rebuilt from the bag's schemas
        (c,) = [c for c in reader.connections if c.msgcount]
        assert [reader.deserialize(raw, c.msgtype).position[0] for _, _, raw in reader.messages()] == list(range(30))

    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert list(info) == ["version", "storage_identifier", "duration", "starting_time", "message_count",
                          "topics_with_message_count", "compression_format", "compression_mode",
                          "relative_file_paths", "files", "custom_data", "ros_distro"]
    assert (info["version"], info["storage_identifier"], info["relative_file_paths"]) == (9, "mcap", ["run1_0.mcap"])
    assert info["files"] == [{"path": "run1_0.mcap", "starting_time": {"nanoseconds_since_epoch": 5_000},
                              "duration": {"nanoseconds": 290}, "message_count": 30}]
    with open(bag / "run1_0.mcap", "rb") as fh:
        reader = make_reader(fh)
        channels = {c.topic: c.metadata for c in reader.get_summary().channels.values()}
    assert channels["/tentacle/joint_states"]["topic_type_hash"] == JOINT_STATE_RIHS01
    assert yaml.safe_load(channels["/tentacle/joint_states"]["offered_qos_profiles"])[0]["depth"] == 10
    opened, closed = rosbag2_records(bag / "run1_0.mcap")  # at open, then complete before the summary
    assert opened["message_count"] == 0 and opened["ros_distro"] == "jazzy" and opened["custom_data"] == {
        "robot": "tentacle"}
    assert closed == info  # the file carries the same metadata as metadata.yaml

    with pytest.raises(FileExistsError):
        BagDirWriter(bag)
    assert (bag / "metadata.yaml").exists() and len(list(bag.iterdir())) == 2
    with pytest.raises(ValueError, match="plain directory name"):
        BagDirWriter(tmp_path / "..")
    assert check_bag_name("e2_stage1_rig_seed0_20261215T043157Z") == "e2_stage1_rig_seed0_20261215T043157Z"


def test_a_killed_bag_is_recovered_into_a_reindexed_bag(tmp_path):
    """What a SIGKILL leaves: no metadata.yaml, an MCAP without summary; recover_bag mends both."""
    killed = tmp_path / "killed"
    write_bag(killed, 45, close=False, flush_every=20, custom_data={"k": "v"})  # 40 in complete chunks
    assert sorted(p.name for p in killed.iterdir()) == ["killed_0.mcap"]
    with pytest.raises(FileNotFoundError):
        Reader(killed)
    with pytest.raises(ValueError, match="no MCAP summary"):
        reindex(killed)  # an unfinished file cannot be indexed as it is
    before = (killed / "killed_0.mcap").read_bytes()

    fixed = tmp_path / "fixed"
    assert recover_bag(killed, fixed) == 40
    assert (killed / "killed_0.mcap").read_bytes() == before and not (killed / "metadata.yaml").exists()
    with Reader(fixed) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == {"/tentacle/joint_states": 40, "/tentacle/episode": 0}
        assert [raw for _, _, raw in reader.messages()] == [joint_state(i) for i in range(40)]
        assert reader.storage.metadata.custom == {"k": "v"} and reader.ros_distro == "jazzy"  # the record at open
        assert {c.digest for c in reader.connections} == {JOINT_STATE_RIHS01,
                                                          installed_hash("tentacle_interfaces", "Episode")}
    info = yaml.safe_load((fixed / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["relative_file_paths"] == ["fixed_0.mcap"] and info["message_count"] == 40
    assert info["duration"] == {"nanoseconds": 390} and info["starting_time"] == {"nanoseconds_since_epoch": 5_000}

    with pytest.raises(FileExistsError):
        recover_bag(killed, fixed)  # never overwritten
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="no .mcap file"):
        recover_bag(empty, tmp_path / "empty_fixed")
    assert not (tmp_path / "empty_fixed").exists()
    (empty / "empty_0.mcap").write_bytes(b"not an mcap file")
    with pytest.raises(ValueError):
        recover_bag(empty, tmp_path / "empty_fixed")
    assert not (tmp_path / "empty_fixed").exists()  # no half-written bag is left

    # reindex of a finished bag gives back the metadata.yaml it was written with
    shutil.copytree(fixed, tmp_path / "again")
    (tmp_path / "again" / "metadata.yaml").unlink()
    assert reindex(tmp_path / "again") == info

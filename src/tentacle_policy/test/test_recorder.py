"""The recorder in a real process, fed by real publishers; its bags read by rosbags.

A bag is a rosbag2 directory (metadata.yaml + NAME_0.mcap); rosbags opens it through its
metadata.yaml (``rosbags.rosbag2.Reader``, and ``AnyReader`` on the directory to decode).

Discovery is waited for on both sides: the publishers see the recorder's subscription
(get_subscription_count) and the recorder logs that it matched each publisher (DDS
matches the two ends separately; messages sent in between would be lost to it).
"""
import re
import signal
import time
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import Reader

from tentacle_interfaces import contract
from tentacle_model.frames import BASE_FRAME
from tentacle_model import TendonDesign
from tentacle_model.names import joint_names, winch_names
from tentacle_policy.bag_dir import recover_bag
from tentacle_policy.mcap_writer import type_hash

REPO = Path(__file__).resolve().parents[3]
PAPER = REPO / "config" / "designs" / "paper_initial.yaml"


def wait_or_show_log(ros, recorder, condition, what: str, timeout: float = 20):
    """``ros.wait_for``, but a timeout fails showing the recorder's log."""
    try:
        ros.wait_for(condition, timeout, what)
    except pytest.fail.Exception as exc:
        pytest.fail(f"{exc}; recorder log:\n{recorder.output()}")


def wait_log(ros, recorder, text: str):
    wait_or_show_log(ros, recorder, lambda: text in recorder.output(), repr(text))


def wait_matched(ros, recorder, publishers: dict, extra_subscribers: int = 0):
    for name, pub in publishers.items():
        wait_or_show_log(ros, recorder, lambda: pub.get_subscription_count() >= 1 + extra_subscribers,
                         f"the recorder subscribing to {name}")
        wait_log(ros, recorder, f"/tentacle/{name}: 1 publisher(s) matched")


def deep(qos):
    """The same QoS with a history deep enough to take a burst without losing messages."""
    qos.depth = 1000
    return qos


def over_the_wire(in_process: bytes) -> bytes:
    """What a subscriber in another process gets for a sample taken in the publisher's process.

    Fast DDS hands a subscriber in the publisher's own process the serialized sample as
    is, but one in another process gets the RTPS payload, padded with zeros to a multiple
    of 4 bytes (a MarkerArray of 773 bytes arrives as 776). The recorder keeps what it
    received, as rosbag2 does.
    """
    return bytes(in_process) + bytes(-len(in_process) % 4)


def messages_in_complete_chunks(path: Path) -> int:
    """Messages a scan of an unfinished MCAP file yields before its end (mcap's own reader)."""
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    n = 0
    with open(path, "rb") as fh:
        try:
            for record in StreamReader(fh, skip_magic=False).records:
                n += isinstance(record, Message)
        except Exception:  # the torn end, or no footer
            pass
    return n


def read_bag(path: Path):
    """({topic: (type, count)}, {topic: [(raw, decoded)]}) of a bag directory, via its metadata.yaml."""
    with AnyReader([path]) as reader:
        connections = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        messages = {}
        for c, _, raw in reader.messages():
            messages.setdefault(c.topic, []).append((raw, reader.deserialize(raw, c.msgtype)))
    return connections, messages


def test_records_every_message_exactly_and_stops_cleanly_on_sigint(ros, launch, tmp_path):
    from geometry_msgs.msg import Point, PointStamped
    from sensor_msgs.msg import JointState
    from tentacle_interfaces.msg import Episode, TendonDesign as TendonDesignMsg
    from visualization_msgs.msg import Marker, MarkerArray

    from tentacle_ros.convert import design_to_msg

    types = {"joint_states": JointState, "end_effector": PointStamped, "markers": MarkerArray,
             "goal": PointStamped, "design": TendonDesignMsg, "episode": Episode}
    pubs = {n: ros.node.create_publisher(t, f"/tentacle/{n}", contract.qos_profile(n)) for n, t in types.items()}
    wire = {n: [] for n in types}  # the exact bytes on the wire, as a second subscriber sees them
    subs = [ros.node.create_subscription(t, f"/tentacle/{n}", wire[n].append, deep(contract.qos_profile(n)),
                                         raw=True) for n, t in types.items()]
    ros.wait_for(lambda: all(s.get_publisher_count() for s in subs), 10, "the test's own subscriptions")
    design1 = TendonDesign.from_yaml(PAPER)
    design2 = design1.with_changes(stiffness=450.0)
    # latched, published before the recorder exists: it must still get them
    pubs["goal"].publish(PointStamped(point=Point(x=0.2, y=0.1)))
    pubs["design"].publish(design_to_msg(design1, "paper_initial"))

    recorder = launch("tentacle_policy", "recorder", "--ros-args", "-r", "__ns:=/tentacle",
                      "-p", f"output_dir:={tmp_path}", "-p", "bag_name:=test")
    wait_matched(ros, recorder, pubs, extra_subscribers=1)
    # depth 1: a second design before the first reached the recorder would replace it
    wait_log(ros, recorder, "design 'paper_initial'")
    n = 120
    for i in range(n):
        js = JointState(name=joint_names(3), position=[0.001 * i, -0.002 * i, 0.5])
        js.header.stamp.sec, js.header.stamp.nanosec = 1000 + i, 250
        pubs["joint_states"].publish(js)
        tip = PointStamped(point=Point(x=0.3 - 0.001 * i, y=0.01 * i))
        tip.header.frame_id = BASE_FRAME
        tip.header.stamp.sec = 2000 + i
        pubs["end_effector"].publish(tip)
        if i % 10 == 0:
            pubs["markers"].publish(MarkerArray(markers=[Marker(id=k, ns="chain", points=[Point(x=0.1 * i)])
                                                        for k in range(3)]))
        if i == 60:
            pubs["design"].publish(design_to_msg(design2, "stiffer"))
    pubs["episode"].publish(Episode(id=7, event=Episode.EVENT_START, goal=Point(x=0.2, y=0.1), policy_id="p"))
    pubs["episode"].publish(Episode(id=7, event=Episode.EVENT_END, outcome=Episode.OUTCOME_REACHED,
                                    final_distance=0.004, closed_loop=True, policy_id="p"))
    from rclpy.duration import Duration
    assert all(p.wait_for_all_acked(Duration(seconds=10)) for p in pubs.values())
    expected_counts = {"joint_states": n, "end_effector": n, "markers": n // 10, "goal": 1, "design": 2, "episode": 2}
    ros.wait_for(lambda: all(len(wire[k]) == c for k, c in expected_counts.items()), 10,
                 f"the test's copies ({ {k: len(v) for k, v in wire.items()} } of {expected_counts})")
    assert recorder.stop(signal.SIGINT) == 0, recorder.log_path.read_text()
    log = recorder.log_path.read_text()  # after stop(): the fixture has closed its handle
    assert "wrote" in log and "DROPPED" not in log

    bag = tmp_path / "test"  # the bag directory: what `ros2 bag record -s mcap -o test` leaves
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "test_0.mcap"]
    connections, messages = read_bag(bag)
    # every default topic has a channel, with its contract type; unpublished ones are empty
    assert connections == {f"/tentacle/{t}": (contract.TOPICS[t].type, expected_counts.get(t, 0))
                           for t in contract.RECORDED_BY_DEFAULT}
    with Reader(bag) as reader:  # metadata.yaml: the types' RIHS01 hashes, the totals
        assert {c.topic: c.digest for c in reader.connections} == {
            f"/tentacle/{t}": type_hash(contract.TOPICS[t].type) for t in contract.RECORDED_BY_DEFAULT}
        assert reader.message_count == sum(expected_counts.values()) and reader.ros_distro == "jazzy"
        assert {c.ext.offered_qos_profiles[0].durability.name for c in reader.connections
                if c.topic in ("/tentacle/goal", "/tentacle/design")} == {"TRANSIENT_LOCAL"}
    for name in types:
        assert [raw for raw, _ in messages.get(f"/tentacle/{name}", [])] == [over_the_wire(b) for b in wire[name]], name
    js = [m for _, m in messages["/tentacle/joint_states"]]
    assert [m.position.tolist() for m in js] == [[0.001 * i, -0.002 * i, 0.5] for i in range(n)]
    assert [m.name for m in js[:1]] == [["joint_1", "joint_2", "joint_3"]]
    tips = [m for _, m in messages["/tentacle/end_effector"]]
    assert [(m.header.stamp.sec, m.point.x, m.point.y) for m in tips] == \
        [(2000 + i, 0.3 - 0.001 * i, 0.01 * i) for i in range(n)]
    assert [len(m.markers) for _, m in messages["/tentacle/markers"]] == [3] * (n // 10)
    assert messages["/tentacle/goal"][0][1].point.x == 0.2
    designs = [m for _, m in messages["/tentacle/design"]]
    assert [(d.name, d.digest, d.stiffness) for d in designs] == [
        ("paper_initial", design1.digest(), design1.stiffness), ("stiffer", design2.digest(), 450.0)]
    episodes = [m for _, m in messages["/tentacle/episode"]]
    assert [(e.id, e.event, e.outcome, e.final_distance) for e in episodes] == [
        (7, Episode.EVENT_START, Episode.OUTCOME_NONE, 0.0), (7, Episode.EVENT_END, Episode.OUTCOME_REACHED, 0.004)]

    with open(bag / "test_0.mcap", "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        assert {c.metadata["topic_type_hash"] for c in summary.channels.values()} == {
            type_hash(contract.TOPICS[t].type) for t in contract.RECORDED_BY_DEFAULT}
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        stamps = [(m.publish_time, m.sequence) for _, c, m in reader.iter_messages(topics=["/tentacle/joint_states"])]
        assert stamps == [((1000 + i) * 10**9 + 250, i + 1) for i in range(n)]  # publish_time = header stamp
        metadata = {}
        for record in reader.iter_metadata():
            metadata.setdefault(record.name, []).append(record.metadata)
    run = metadata["run"][0]
    assert run["namespace"] == "/tentacle" and run["node"] == "/tentacle/recorder"
    assert run["topics"].split(",") == [f"/tentacle/{t}" for t in contract.RECORDED_BY_DEFAULT]
    assert run["host"] and int(run["start_time_ns"]) > 0 and re.fullmatch(r"[0-9a-f]{40}(\+dirty)?", run["git_commit"])
    assert [(d["name"], d["digest"]) for d in metadata["design"]] == [
        ("paper_initial", design1.digest()), ("stiffer", design2.digest())]
    for record, design in zip(metadata["design"], (design1, design2)):
        (tmp_path / "d.yaml").write_text(record["yaml"])
        assert TendonDesign.from_yaml(tmp_path / "d.yaml") == design
        assert yaml.safe_load(record["yaml"])["meta"]["digest"] == design.digest()
    assert metadata["recorder"][0]["dropped"] == "{}"
    # rosbag2's own record, at open and complete at the stop: the metadata.yaml content
    assert len(metadata["rosbag2"]) == 2
    assert yaml.safe_load(metadata["rosbag2"][-1]["serialized_metadata"]) == \
        yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def test_sigterm_finishes_a_default_named_bag_with_its_metadata(ros, launch, tmp_path):
    from sensor_msgs.msg import JointState

    pub = ros.node.create_publisher(JointState, "/tentacle/winch_states", contract.qos_profile("winch_states"))
    recorder = launch("tentacle_policy", "recorder", "--ros-args", "-r", "__ns:=/tentacle",
                      "-p", f"output_dir:={tmp_path}", "-p", "topics:=[winch_states]")
    wait_matched(ros, recorder, {"winch_states": pub})
    for i in range(30):
        pub.publish(JointState(name=winch_names(2), position=[0.1 * i, 0.0]))
    from rclpy.duration import Duration
    assert pub.wait_for_all_acked(Duration(seconds=10))
    assert recorder.stop(signal.SIGTERM) == 0, recorder.log_path.read_text()
    (bag,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert re.fullmatch(r"tentacle_\d{8}T\d{6}Z", bag.name)
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", f"{bag.name}_0.mcap"]
    assert str(bag) in recorder.log_path.read_text()  # the path is logged at start
    connections, messages = read_bag(bag)
    assert connections == {"/tentacle/winch_states": ("sensor_msgs/msg/JointState", 30)}
    with Reader(bag) as reader:
        assert [c.digest for c in reader.connections] == [type_hash("sensor_msgs/msg/JointState")]
    assert [m.position[0] for _, m in messages["/tentacle/winch_states"]] == [0.1 * i for i in range(30)]


def test_a_killed_recorder_keeps_what_it_had_a_second_before(ros, launch, tmp_path):
    """SIGKILL: no metadata.yaml, an MCAP without summary, maybe a torn chunk. rosbags rejects
    the bag; recover_bag mends it, keeping every message that reached the file."""
    from sensor_msgs.msg import JointState

    pub = ros.node.create_publisher(JointState, "/tentacle/joint_states", contract.qos_profile("joint_states"))
    recorder = launch("tentacle_policy", "recorder", "--ros-args", "-r", "__ns:=/tentacle",
                      "-p", f"output_dir:={tmp_path}", "-p", "bag_name:=killed",
                      "-p", "topics:=[joint_states]")
    wait_matched(ros, recorder, {"joint_states": pub})
    sent = []  # (send time ns, index)
    start = time.monotonic()
    i = 0
    while time.monotonic() - start < 3.0:
        pub.publish(JointState(name=["joint_1"], position=[float(i)]))
        sent.append((time.time_ns(), i))
        i += 1
        time.sleep(0.004)  # pacing the stream, not waiting for anything
    killed_at = time.time_ns()
    recorder.proc.kill()
    recorder.proc.wait(10)

    bag = tmp_path / "killed"
    assert sorted(p.name for p in bag.iterdir()) == ["killed_0.mcap"]  # no metadata.yaml
    with pytest.raises((AnyReaderError, FileNotFoundError)):
        read_bag(bag)
    count = recover_bag(bag, tmp_path / "fixed")
    assert count == messages_in_complete_chunks(bag / "killed_0.mcap")
    connections, messages = read_bag(tmp_path / "fixed")
    got = [int(m.position[0]) for _, m in messages["/tentacle/joint_states"]]
    assert got == list(range(count))  # a gap-free prefix of what was sent, every message intact
    old = sum(t < killed_at - 1_500_000_000 for t, _ in sent)
    assert count >= old > 0, f"recovered {count} of {len(sent)}; {old} were sent > 1.5 s before the kill"
    with Reader(tmp_path / "fixed") as reader:
        assert reader.message_count == count and reader.ros_distro == "jazzy"
        assert [c.digest for c in reader.connections] == [type_hash("sensor_msgs/msg/JointState")]
    with open(tmp_path / "fixed" / "fixed_0.mcap", "rb") as fh:
        assert [m.name for m in make_reader(fh).iter_metadata()] == ["rosbag2", "run"]


@pytest.mark.parametrize("param, needle", [("topics:=[joint_states,nope]", "topics:"),
                                           ("bag_name:=../x", "bag_name:"),
                                           ("bag_name:=taken", "never overwritten"),
                                           ("queue_depth:=many", "queue_depth")])
def test_bad_parameters_exit_with_the_parameter_named(launch, tmp_path, param, needle):
    (tmp_path / "taken").mkdir()  # an existing bag directory
    recorder = launch("tentacle_policy", "recorder", "--ros-args", "-p", f"output_dir:={tmp_path}", "-p", param)
    assert recorder.proc.wait(30) == 2, recorder.output()
    assert needle in recorder.output(), recorder.output()
    assert [p.name for p in tmp_path.iterdir() if p.is_dir()] == ["taken"]  # no bag left behind
    assert not list((tmp_path / "taken").iterdir())


def test_sigterm_under_steady_traffic_stops_at_once_and_records_up_to_the_signal(ros, launch, tmp_path):
    """A sim node keeps publishing at 100 Hz: the recorder must not wait for a quiet moment
    that never comes. Exit within about 1 s of SIGTERM; nothing received after it in the bag,
    what came before it on disk (a finished file)."""
    from sensor_msgs.msg import JointState

    sim = launch("tentacle_sim", "sim_node", "--ros-args", "-r", "__ns:=/tentacle", "-p", "publish_rate:=100.0")
    seen = []
    ros.node.create_subscription(JointState, "/tentacle/joint_states", lambda m: seen.append(m),
                                 contract.qos_profile("joint_states"))
    ros.wait_for(lambda: len(seen) >= 10, 20, "the sim node publishing")
    topics = ["joint_states", "winch_states", "end_effector"]
    recorder = launch("tentacle_policy", "recorder", "--ros-args", "-r", "__ns:=/tentacle",
                      "-p", f"output_dir:={tmp_path}", "-p", "bag_name:=steady",
                      "-p", f"topics:=[{','.join(topics)}]")
    for name in topics:
        wait_log(ros, recorder, f"/tentacle/{name}: 1 publisher(s) matched")
    time.sleep(1.5)  # let the stream run into the bag
    assert sim.alive() and recorder.alive()
    signal_ns = time.time_ns()
    start = time.monotonic()
    recorder.proc.send_signal(signal.SIGTERM)
    code = recorder.proc.wait(30)
    took = time.monotonic() - start
    print(f"recorder stopped {took:.3f} s after SIGTERM")
    assert code == 0, recorder.output()
    assert took < 3.0, f"{took:.2f} s to stop:\n{recorder.output()}"
    assert sim.alive()

    bag = tmp_path / "steady"
    with AnyReader([bag]) as reader:  # a finished bag (metadata.yaml, summary): rosbags reads it
        times = {c.topic: [] for c in reader.connections}
        for c, log_time, _ in reader.messages():
            times[c.topic].append(log_time)
    for name in topics:
        got = times[f"/tentacle/{name}"]
        assert len(got) >= 50, (name, len(got))
        late = (max(got) - signal_ns) / 1e6
        print(f"{name}: {len(got)} messages, the last {late:+.1f} ms from the signal")
        assert late < 20, f"{name}: recorded a message {late:.1f} ms after SIGTERM"
        assert late > -200, f"{name}: the last {-late:.0f} ms before SIGTERM are missing"


def test_recover_command_mends_a_killed_recorders_bag(ros, launch, tmp_path):
    """``ros2 run tentacle_policy recover BAG``: the SIGKILLed recorder's bag becomes one
    rosbags reads (an old single .mcap file too); an existing output is never overwritten;
    bad input exits 2 naming it."""
    from sensor_msgs.msg import JointState

    pub = ros.node.create_publisher(JointState, "/tentacle/joint_states", contract.qos_profile("joint_states"))
    recorder = launch("tentacle_policy", "recorder", "--ros-args", "-r", "__ns:=/tentacle",
                      "-p", f"output_dir:={tmp_path}", "-p", "bag_name:=killed",
                      "-p", "topics:=[joint_states]", "-p", "flush_period:=0.2")
    wait_matched(ros, recorder, {"joint_states": pub})
    start, i = time.monotonic(), 0
    while time.monotonic() - start < 1.5:
        pub.publish(JointState(name=["joint_1"], position=[float(i)]))
        i += 1
        time.sleep(0.004)  # pacing the stream, not waiting for anything
    recorder.proc.kill()
    recorder.proc.wait(10)
    bag = tmp_path / "killed"
    with pytest.raises((AnyReaderError, FileNotFoundError)):
        read_bag(bag)
    before = (bag / "killed_0.mcap").read_bytes()

    def run(*args):
        proc = launch("tentacle_policy", "recover", *args)
        return proc.proc.wait(60), proc.output()

    code, out = run(bag)
    assert code == 0, out
    fixed = tmp_path / "killed_recovered"
    kept = int(re.search(r"(\d+) messages kept in (\S+)", out).group(1))
    assert re.search(r"messages kept in (\S+)", out).group(1) == str(fixed)
    assert sorted(p.name for p in fixed.iterdir()) == ["killed_recovered_0.mcap", "metadata.yaml"]
    _, messages = read_bag(fixed)
    got = [int(m.position[0]) for _, m in messages["/tentacle/joint_states"]]
    assert got == list(range(kept)) and 0 < kept <= i, (kept, i)
    assert kept == messages_in_complete_chunks(bag / "killed_0.mcap")
    assert (bag / "killed_0.mcap").read_bytes() == before and not (bag / "metadata.yaml").exists()  # untouched

    fixed_bytes = (fixed / "metadata.yaml").read_bytes()
    code, out = run(bag)  # the default output exists now
    assert code == 2 and str(fixed) in out and "never overwritten" in out, out
    assert (fixed / "metadata.yaml").read_bytes() == fixed_bytes
    code, out = run(bag, "--out", tmp_path / "other")
    assert code == 0 and f"{kept} messages kept" in out and (tmp_path / "other" / "metadata.yaml").exists(), out
    old = tmp_path / "old.mcap"  # a recording from before bag directories: a single file
    old.write_bytes(before)
    code, out = run(old)
    assert code == 0 and f"{kept} messages kept in {tmp_path / 'old_recovered.mcap'}" in out, out
    assert [int(m.position[0]) for _, m in read_bag(tmp_path / "old_recovered.mcap")[1]["/tentacle/joint_states"]] \
        == list(range(kept))
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    code, out = run(junk)
    assert code == 2 and str(junk) in out and "Traceback" not in out, out
    assert not (tmp_path / "junk_recovered.mcap").exists()  # no half-written output is left
    junk_bag = tmp_path / "junk"
    junk_bag.mkdir()
    (junk_bag / "junk_0.mcap").write_bytes(b"not an mcap file at all")
    code, out = run(junk_bag)
    assert code == 2 and str(junk_bag) in out and "Traceback" not in out, out
    assert not (tmp_path / "junk_recovered").exists()
    code, out = run(tmp_path / "missing.mcap")
    assert code == 2 and str(tmp_path / "missing.mcap") in out, out

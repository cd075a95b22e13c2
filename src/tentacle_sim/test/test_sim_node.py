"""The simulated tentacle: its pure core, then the real node started with `ros2 run` in its own
process and driven over DDS from this one (the `launch` and `ros` fixtures of conftest.py)."""
import re
import signal
import threading

import numpy as np
import pytest

from tentacle_interfaces import contract
from tentacle_model import end_effector, forward_kinematics, solve
from tentacle_model.names import joint_names, winch_names
from tentacle_model.sampling import random_design
from tentacle_sim.sim_chain import SimTentacle, tendon_paths

NS = "/tentacle"
EXACT = 1e-9


# --- the pure core --------------------------------------------------------------------------
def test_winches_follow_at_once_without_a_speed_limit(paper_design):
    sim = SimTentacle(paper_design)
    assert sim.winch_angles.tolist() == [0.0, 0.0]
    sim.command(np.array([1.0, 2.0]))
    sim.advance(0.01)
    eq = solve(paper_design, np.array([1.0, 2.0]))
    assert np.array_equal(sim.winch_angles, [1.0, 2.0])
    assert np.allclose(sim.equilibrium.joint_angles, eq.joint_angles, atol=EXACT, rtol=0)
    assert np.allclose(sim.winch_velocity, [100.0, 200.0])
    assert np.allclose(sim.winch_torque, eq.tension * paper_design.winch_radii)
    assert np.allclose(sim.points[-1], end_effector(eq.joint_angles, paper_design.link_lengths))


def test_speed_limit_moves_at_most_speed_times_dt(paper_design):
    sim = SimTentacle(paper_design, max_winch_speed=2.0)
    sim.command(np.array([1.0, -0.5]))
    sim.advance(0.1)
    assert np.allclose(sim.winch_angles, [0.2, -0.2]) and np.allclose(sim.winch_velocity, [2.0, -2.0])
    for _ in range(10):
        sim.advance(0.1)
    assert np.allclose(sim.winch_angles, [1.0, -0.5]) and np.allclose(sim.winch_velocity, 0.0)


def test_a_saturated_winch_stalls_where_the_chain_stops(paper_design):
    sim = SimTentacle(paper_design)
    sim.command(np.array([6.0, 0.0]))  # 30 mm of tendon; the chain gives up 23.6 mm at its stops
    sim.advance(0.01)
    eq = solve(paper_design, np.array([6.0, 0.0]))
    assert eq.saturated and np.allclose(sim.winch_angles, eq.effective_winch_angles)
    assert sim.winch_angles[0] < 6.0 and np.allclose(sim.equilibrium.joint_angles, eq.joint_angles)


def test_tendon_paths_start_behind_the_base_and_follow_the_pulleys(paper_design):
    eq = solve(paper_design, np.array([1.0, 1.0]))
    points = forward_kinematics(eq.joint_angles, paper_design.link_lengths)
    paths = tendon_paths(paper_design, eq.joint_angles, points)
    assert paths.shape == (2, 4, 2) and np.all(paths[:, 0, 0] < 0)
    gaps = np.linalg.norm(paths[:, 1:] - points[None, :-1], axis=-1)
    assert np.allclose(gaps, paper_design.flexion_radii)


# --- the node in its own process --------------------------------------------------------------
class Graph:
    """The test side of the graph: contract QoS, the latest messages, a command publisher."""

    TOPICS = ("joint_states", "winch_states", "end_effector", "markers", "design")

    def __init__(self, ros, topics=TOPICS):
        from geometry_msgs.msg import PointStamped
        from sensor_msgs.msg import JointState
        from tentacle_interfaces.msg import TendonDesign
        from visualization_msgs.msg import MarkerArray

        self.ros, self.lock = ros, threading.Lock()
        # Only what a test needs: this process must keep up with the node's rate.
        self.log = {name: [] for name in topics}
        types = {"joint_states": JointState, "winch_states": JointState, "end_effector": PointStamped,
                 "markers": MarkerArray, "design": TendonDesign}
        self.subs = [self.subscribe(name, types[name]) for name in self.log]
        self.commands = ros.node.create_publisher(JointState, f"{NS}/winch_commands",
                                                  contract.qos_profile("winch_commands"))
        self.goal = ros.node.create_publisher(PointStamped, f"{NS}/goal", contract.qos_profile("goal"))

    def reset(self):
        with self.lock:
            for messages in self.log.values():
                messages.clear()

    def subscribe(self, name, msg_type, into=None):
        into = self.log[name] if into is None else into

        def keep(msg):
            with self.lock:
                into.append(msg)
        return self.ros.node.create_subscription(msg_type, f"{NS}/{name}", keep, contract.qos_profile(name))

    def last(self, name):
        with self.lock:
            return self.log[name][-1] if self.log[name] else None

    def count(self, name):
        with self.lock:
            return len(self.log[name])

    sim = None

    def wait_ready(self, sim):
        self.sim = sim

        def ready():
            assert sim.alive(), f"the sim node exited:\n{sim.output()}"
            return self.commands.get_subscription_count() > 0 and all(self.count(n) for n in self.log)
        self.ros.wait_for(ready, 20, "the sim node to match and publish every topic")

    def send(self, winch_angles, names=None):
        from tentacle_ros.convert import winch_command

        self.commands.publish(winch_command(winch_angles, names=names))

    def wait_joints(self, expected, what):
        """Wait for joint_states equal to ``expected`` (rad, to 1e-9); return that message."""
        def match():
            js = self.last("joint_states")
            if js is not None and len(js.position) == len(expected) \
                    and np.allclose(js.position, expected, atol=EXACT, rtol=0):
                return js
            return None
        return self.ros.wait_for(match, 10, what)

    def next_messages(self, count, *names):
        """The next ``count`` messages of each topic in ``names``, collected together."""
        start = {name: self.count(name) for name in names}

        def arrived():
            assert self.sim is None or self.sim.alive(), f"the sim node exited:\n{self.sim.output()}"
            return all(self.count(name) >= start[name] + count for name in names)
        # a shared CI machine can starve either process for seconds: wait long, fail informatively
        seen = lambda: {name: self.count(name) - start[name] for name in names}  # noqa: E731
        try:
            self.ros.wait_for(arrived, 30, f"{count} more of each of {names}")
        except BaseException:
            print(f"received since the start of the wait: {seen()}")
            raise
        with self.lock:
            return [self.log[name][start[name]:] for name in names]


@pytest.fixture
def graph(ros):
    return Graph(ros)


def assert_clean_exit(sim, sig=signal.SIGINT):
    code = sim.stop(sig)
    assert code == 0, f"exit code {code} on {sig!r}:\n{sim.log_path.read_text()}"


def set_design_caller(ros):
    """``call(msg) -> SetDesign.Response``: the sim node's set_design service, called and waited for."""
    from tentacle_interfaces.srv import SetDesign

    client = ros.node.create_client(SetDesign, f"{NS}/set_design")
    assert client.wait_for_service(timeout_sec=10)

    def call(msg):
        future = client.call_async(SetDesign.Request(design=msg))
        ros.wait_for(future.done, 10, "the set_design response")
        return future.result()
    return call


def start_sim(launch, *params):
    args = ["--ros-args", "-r", f"__ns:={NS}", "-p", "publish_rate:=200.0"]
    for p in params:
        args += ["-p", p]
    return launch("tentacle_sim", "sim_node", *args)


def test_states_match_the_model_exactly(launch, graph, ros, paper_design):
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    sim = start_sim(launch)
    graph.wait_ready(sim)
    design = graph.last("design")
    assert design.name == "paper_initial" and design.digest == paper_design.digest()

    for cmd in ([1.0, 2.0], [-0.5, 3.0], [6.0, 0.0]):  # the last one saturates winch 1
        graph.send(cmd)
        eq = solve(paper_design, np.array(cmd))
        js = graph.wait_joints(eq.joint_angles, f"joint_states for {cmd}")
        assert list(js.name) == joint_names(3)
        ws = graph.next_messages(2, "winch_states")[0][-1]
        assert list(ws.name) == winch_names(2)
        assert np.allclose(ws.position, eq.effective_winch_angles, atol=EXACT, rtol=0)
        assert np.allclose(ws.effort, eq.tension * paper_design.winch_radii, atol=EXACT, rtol=0)
        assert np.allclose(ws.velocity, 0.0)
        ee = graph.last("end_effector")
        assert ee.header.frame_id == "base" and ee.point.z == 0.0
        assert np.allclose([ee.point.x, ee.point.y], end_effector(eq.joint_angles, paper_design.link_lengths),
                           atol=EXACT, rtol=0)

    # mapped by name, any order
    graph.send([0.5, 1.5], names=["winch_2", "winch_1"])
    graph.wait_joints(solve(paper_design, np.array([1.5, 0.5])).joint_angles, "a command by name")

    markers = graph.next_messages(2, "markers")[0][-1].markers
    by_ns = {(m.ns, m.id): m for m in markers}
    assert {"chain", "joints", "tendons"} <= {m.ns for m in markers}
    chain = by_ns[("chain", 0)]
    assert chain.header.frame_id == "base" and chain.type == chain.LINE_STRIP
    fk = forward_kinematics(solve(paper_design, np.array([1.5, 0.5])).joint_angles, paper_design.link_lengths)
    assert np.allclose([[p.x, p.y] for p in chain.points], fk, atol=EXACT, rtol=0)
    assert len(by_ns[("joints", 0)].points) == 3 and ("tendons", 1) in by_ns
    slack = solve(paper_design, np.array([1.5, 0.5])).slack
    assert slack.min() < EXACT < slack.max()  # one taut tendon, one slack: both colours show
    for i in range(2):
        assert (by_ns[("tendons", i)].color.r > 0.8) == (slack[i] < EXACT), (i, slack)
    assert ("goal", 0) not in by_ns
    from geometry_msgs.msg import PointStamped
    goal = PointStamped()
    goal.header.frame_id = "base"
    goal.point.x, goal.point.y = 0.2, 0.1
    graph.goal.publish(goal)
    ros.wait_for(lambda: any(m.ns == "goal" and m.pose.position.x == 0.2
                             for m in graph.last("markers").markers), 10, "the goal in the markers")

    # The node's publishers carry the contract's QoS.
    for name in ("joint_states", "design", "markers"):
        info = ros.node.get_publishers_info_by_topic(f"{NS}/{name}")
        assert len(info) == 1, name
        want = contract.qos_profile(name)
        assert info[0].qos_profile.reliability == want.reliability == ReliabilityPolicy.RELIABLE
        assert info[0].qos_profile.durability == want.durability
    assert contract.qos_profile("design").durability == DurabilityPolicy.TRANSIENT_LOCAL

    # A subscriber that joins late still gets the latched design.
    from tentacle_interfaces.msg import TendonDesign
    late = []
    graph.subscribe("design", TendonDesign, into=late)
    ros.wait_for(lambda: late, 10, "the latched design for a late subscriber")
    assert late[0].digest == paper_design.digest()

    assert_clean_exit(sim, signal.SIGINT)


def test_bad_commands_never_reach_the_model(launch, ros, paper_design):
    graph = Graph(ros, ("joint_states", "winch_states"))
    sim = start_sim(launch)
    graph.wait_ready(sim)
    graph.send([1.0, 2.0])
    held = solve(paper_design, np.array([1.0, 2.0])).joint_angles
    graph.wait_joints(held, "the good command")

    import math
    bad = {"not finite": ([math.nan, 1.0], None), "name must list": ([1.0, 1.0], ["winch_1", "winch_9"]),
           "position must have 2 values": ([1.0, 1.0, 1.0], [])}
    for i, (rule, (values, names)) in enumerate(bad.items()):
        def rejected():
            graph.send(values, names=names)
            return "winch_commands rejected" in sim.output() and rule in sim.output()
        # Warnings are throttled (1 s per kind), so keep sending until this one shows.
        ros.wait_for(rejected, 10, f"the warning for a command breaking '{rule}'", interval=0.02)
        if i == 0:
            for _ in range(20):  # a burst: these may not flood the log
                graph.send(values, names=names)
    for js in graph.next_messages(3, "joint_states")[0]:
        assert np.allclose(js.position, held, atol=EXACT, rtol=0)
    assert sim.alive()
    log = sim.output()
    counted = int(re.findall(r"winch_commands rejected \((\d+) so far\)", log)[-1])
    assert 3 <= log.count("winch_commands rejected") < counted, log

    # Beyond winch_limits: clamped to the limit, with a warning.
    graph.send([1.0, 9.0])
    lim = paper_design.winch_limits[1, 1]
    graph.wait_joints(solve(paper_design, np.array([1.0, lim])).joint_angles, "the clamped command")
    ros.wait_for(lambda: "beyond winch_limits, clamped" in sim.output(), 10, "the clamping warning")
    assert np.allclose(graph.next_messages(1, "winch_states")[0][0].position[1],
                       solve(paper_design, np.array([1.0, lim])).effective_winch_angles[1])
    assert_clean_exit(sim, signal.SIGTERM)


def test_speed_limit_and_noise(launch, ros, paper_design):
    graph = Graph(ros, ("joint_states", "winch_states", "end_effector"))
    sim = start_sim(launch, "max_winch_speed:=4.0")
    graph.wait_ready(sim)
    graph.send([2.0, -1.0])
    eq = solve(paper_design, np.array([2.0, -1.0]))
    graph.wait_joints(eq.joint_angles, "the slow winches to arrive")
    with graph.lock:
        states = list(graph.log["winch_states"])
    # integer ns first: a float of seconds since 1970 keeps only ~0.2 µs
    t_ns = np.array([s.header.stamp.sec * 10**9 + s.header.stamp.nanosec for s in states], dtype=np.int64)
    pos = np.array([s.position for s in states])
    vel = np.array([s.velocity for s in states])
    dt, step = np.diff(t_ns) * 1e-9, np.abs(np.diff(pos, axis=0))
    assert np.all(dt > 0)
    assert np.all(step <= 4.0 * dt[:, None] + 1e-9), "a winch moved faster than max_winch_speed"
    assert np.max(step[:, 0] / dt) > 3.9  # and it did move at the limit on the way
    # velocity is the change since the node's previous tick: compare where no message was lost
    consecutive = dt < 1.5 / 200.0
    assert consecutive.sum() >= 3
    assert np.allclose(vel[1:][consecutive], (np.diff(pos, axis=0) / dt[:, None])[consecutive], atol=1e-6)
    assert_clean_exit(sim, signal.SIGINT)

    noisy = start_sim(launch, "angle_noise_std:=0.01", "position_noise_std:=0.002", "seed:=4")
    graph.reset()
    graph.wait_ready(noisy)
    joints, tips = graph.next_messages(150, "joint_states", "end_effector")
    rest = solve(paper_design, np.zeros(2)).joint_angles
    err = np.array([m.position for m in joints]) - rest
    assert 0.008 < err.std() < 0.012 and abs(err.mean()) < 0.003
    tip = end_effector(rest, paper_design.link_lengths)
    ee = np.array([[m.point.x, m.point.y] for m in tips]) - tip
    assert 0.0016 < ee.std() < 0.0024
    assert_clean_exit(noisy, signal.SIGINT)


def test_set_design_swaps_atomically_or_explains(launch, graph, ros, paper_design):
    from tentacle_ros.convert import design_to_msg

    sim = start_sim(launch)
    graph.wait_ready(sim)
    call = set_design_caller(ros)

    graph.send([1.0, 2.0])
    old = solve(paper_design, np.array([1.0, 2.0])).joint_angles
    graph.wait_joints(old, "the first design's state")

    # Rejected: the reply names the field, the old design stays in use and published.
    bad = design_to_msg(paper_design, "bad")
    bad.digest = ""
    bad.stiffness = -5.0
    reply = call(bad)
    assert not reply.success and "stiffness" in reply.message and "old one stays" in reply.message
    for js in graph.next_messages(3, "joint_states")[0]:
        assert np.allclose(js.position, old, atol=EXACT, rtol=0)
    assert graph.last("design").digest == paper_design.digest()

    # Same winches, new pre-tension (the paper's sliders): the winches stay, the chain moves.
    tensed = paper_design.with_changes(pre_elongation=[0.004, 0.002, 0.0])
    reply = call(design_to_msg(tensed, "tensed"))
    assert reply.success, reply.message
    ros.wait_for(lambda: graph.last("design").digest == tensed.digest(), 10, "the new latched design")
    graph.wait_joints(solve(tensed, np.array([1.0, 2.0])).joint_angles, "the tensed design's state")

    # Other winch and joint counts: the names change with them.
    other = random_design(np.random.default_rng(5), 3, 4)
    reply = call(design_to_msg(other, "four_links"))
    assert reply.success, reply.message
    ros.wait_for(lambda: graph.last("design").num_joints == 4, 10, "the 4-joint design")
    cmd = [0.5, -0.3, 0.8]
    graph.send(cmd)
    js = graph.wait_joints(solve(other, np.array(cmd)).joint_angles, "the 4-joint design's state")
    assert list(js.name) == joint_names(4)
    ws = graph.next_messages(1, "winch_states")[0][0]
    assert list(ws.name) == winch_names(3)
    markers = graph.next_messages(1, "markers")[0][0].markers
    assert sum(m.ns == "tendons" for m in markers) == 3
    assert_clean_exit(sim)


@pytest.mark.parametrize("param, named", [("publish_rate:=-1.0", "publish_rate"),
                                          ("publish_rate:=1e6", "publish_rate"),
                                          ("design_file:=no/such/design.yaml", "design_file"),
                                          ("max_winch_speed:=fast", "max_winch_speed"),
                                          ("seed:=-3", "seed")])
def test_bad_parameters_stop_the_node_with_the_reason(launch, param, named):
    sim = launch("tentacle_sim", "sim_node", "--ros-args", "-p", param)
    assert sim.proc.wait(30) != 0
    assert f"{named}: " in sim.output()


def test_a_second_sim_in_the_namespace_is_warned_about_and_its_leaving_too(launch, ros):
    """Two sim nodes in one namespace both publish the state topics, interleaved: each says
    so within about 2 s, naming the topic and the other node, and says when it is alone again."""
    import time

    owned = ("joint_states", "winch_states", "end_effector", "design")
    first = launch("tentacle_sim", "sim_node", "--ros-args", "-r", f"__ns:={NS}", "-p", "publish_rate:=50.0")

    def publishers(count):
        assert first.alive(), first.output()
        return all(ros.node.count_publishers(f"{NS}/{t}") == count for t in owned)
    ros.wait_for(lambda: publishers(1), 20, "the first sim node's publishers")
    second = launch("tentacle_sim", "sim_node", "--ros-args", "-r", f"__ns:={NS}", "-p", "publish_rate:=50.0")
    ros.wait_for(lambda: publishers(2), 20, "the second sim node's publishers")
    both = time.monotonic()
    warnings = [f"{NS}/{t}: also published by {NS}/sim_node" for t in owned]

    def warned(node):
        return all(w in node.output() for w in warnings)
    ros.wait_for(lambda: warned(first) and warned(second), 20, "both sim nodes warning about every owned topic",
                 interval=0.05)
    print(f"both warned {time.monotonic() - both:.2f} s after the test saw the second node's publishers")
    # From the logs' own stamps (one system clock): the second node up -> each warning.
    started = float(re.search(r"\[(\d+\.\d+)\] \[tentacle\.sim_node\]: simulating", second.output()).group(1))
    for node in (first, second):
        for w in warnings:
            at = float(re.search(r"\[(\d+\.\d+)\] \[tentacle\.sim_node\]: " + re.escape(w), node.output()).group(1))
            print(f"{w!r}: {at - started:.2f} s after the second node started")
            assert at - started < 2.0 + 2.0, f"{at - started:.2f} s\n{node.output()}"  # 2 s + a shared machine's margin
    assert "only publisher again" not in first.output()

    assert_clean_exit(second)
    ros.wait_for(lambda: all(f"{NS}/{t}: this node is its only publisher again" in first.output() for t in owned),
                 10, "the first sim node saying it is alone again", interval=0.05)
    assert first.alive()
    assert_clean_exit(first)


# --- limits: design size, non-finite states, broken files -------------------------------------
def test_the_publish_guard_helpers():
    from tentacle_ros.node_main import DropLog, all_finite

    assert all_finite([0.0, 1e308], (), [-2.0]) and all_finite()
    for bad in (float("nan"), float("inf"), -float("inf")):
        assert not all_finite([0.0], [1.0, bad])

    class Logger:
        def __init__(self):
            self.lines = []

        def error(self, text):
            self.lines.append(text)

    now = [0.0]
    log = Logger()
    drops = DropLog(log, period=1.0, clock=lambda: now[0])
    for t in (0.0, 0.2, 0.9, 1.0, 1.5):
        now[0] = t
        drops.drop("joint_states", "it holds a non-finite value")
    drops.drop("end_effector", "it holds a non-finite value")  # its own throttle
    assert drops.dropped == {"joint_states": 5, "end_effector": 1}
    assert log.lines == ["joint_states: not published, it holds a non-finite value (1 dropped so far)",
                         "joint_states: not published, it holds a non-finite value (4 dropped so far)",
                         "end_effector: not published, it holds a non-finite value (1 dropped so far)"]


def raw_design_msg(m, n, name=""):
    """The message of a plain M-winch, N-joint chain, built field by field (no TendonDesign, which
    would refuse a chain beyond its size limit)."""
    from tentacle_interfaces.msg import TendonDesign as TendonDesignMsg

    msg = TendonDesignMsg(name=name, num_winches=m, num_joints=n)
    msg.flexion_radii = [0.01] * (m * n)
    msg.winch_radii = [0.01] * m
    msg.extension_radius, msg.stiffness = 0.015, 300.0
    msg.pre_elongation, msg.link_lengths = [0.0] * n, [0.1] * n
    msg.joint_limits, msg.winch_limits = [-1.5, 1.5] * n, [-6.0, 6.0] * m
    return msg


def stamps_s(messages):
    return np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in messages])


KEEPS_TICKING = 0.3  # of the publish rate: far above a stall, below a busy machine's slowest


def test_a_design_at_the_size_limit_keeps_the_node_ticking(launch, ros):
    """N = 32, M = 8 swapped in at 100 Hz with moving winches (a solve every tick): joint_states
    keep their rate during and after the swap. One joint or winch more, or the 10,000-joint
    design that used to stall the node, is refused by the service naming the rule."""
    from tentacle_model.design import MAX_JOINTS, MAX_WINCHES
    from tentacle_ros.convert import design_to_msg

    rate = 100.0
    graph = Graph(ros, ("joint_states", "design"))
    sim = start_sim(launch, f"publish_rate:={rate}", "max_winch_speed:=0.5")
    graph.wait_ready(sim)
    call = set_design_caller(ros)

    big = random_design(np.random.default_rng(3), MAX_WINCHES, MAX_JOINTS)
    cmd = np.random.default_rng(4).uniform(-1.0, 1.0, MAX_WINCHES)  # moves for up to 2 s
    while solve(big, cmd).saturated:
        cmd = 0.8 * cmd
    before = graph.next_messages(50, "joint_states")[0]
    reply = call(design_to_msg(big, "at_the_limit"))
    assert reply.success, reply.message
    graph.send(cmd)
    graph.wait_joints(solve(big, cmd).joint_angles, "the 32-joint chain at the commanded winch angles")
    after = graph.next_messages(100, "joint_states")[0]
    with graph.lock:
        seen = [m for m in graph.log["joint_states"] if m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                >= before[0].header.stamp.sec * 10**9 + before[0].header.stamp.nanosec]
    assert list(after[-1].name) == joint_names(MAX_JOINTS)
    assert any(len(m.position) == MAX_JOINTS and not np.allclose(m.position, after[-1].position) for m in seen), \
        "the winches never moved"
    t = stamps_s(seen)
    assert np.all(np.diff(t) > 0)
    span = t[-1] - t[0]
    print(f"{len(t)} joint_states over {span:.2f} s, {len(t) / span:.1f} Hz, largest gap {np.diff(t).max():.3f} s")
    # the fault was a stall (a 21 s gap); the node's speed is bench_sim_node.py's to measure: here,
    # beside other tests on a busy machine, it only has to keep ticking (~78 Hz seen, 48 at load 5)
    assert len(t) / span > KEEPS_TICKING * rate, f"{len(t) / span:.1f} Hz"
    assert np.diff(t).max() < 1.0, f"a {np.diff(t).max():.3f} s gap in joint_states"

    for msg, field, rule in ((raw_design_msg(2, MAX_JOINTS + 1), "num_joints", "<= 32"),
                             (raw_design_msg(MAX_WINCHES + 1, 3), "num_winches", "<= 8"),
                             (raw_design_msg(2, 10_000), "num_joints", "<= 32")):
        reply = call(msg)
        assert not reply.success and "old one stays" in reply.message, reply.message
        assert f"{field}: must be {rule}" in reply.message, reply.message
    tail = graph.next_messages(50, "joint_states")[0]
    assert all(list(m.name) == joint_names(MAX_JOINTS) for m in tail)
    t = stamps_s(tail)
    assert len(t) / (t[-1] - t[0]) > KEEPS_TICKING * rate
    assert graph.last("design").digest == big.digest()
    assert_clean_exit(sim)


def test_non_finite_states_are_never_published(launch, ros):
    """Noise of std 1e308 overflows to inf in a few percent of the values: those messages are
    dropped, each topic with its own throttled error; every message that arrives is finite."""
    graph = Graph(ros, ("joint_states", "winch_states", "end_effector"))
    sim = start_sim(launch, "angle_noise_std:=1e308", "position_noise_std:=1e308")
    graph.wait_ready(sim)
    for topic in ("joint_states", "winch_states", "end_effector"):
        ros.wait_for(lambda: f"{topic}: not published, it holds a non-finite value" in sim.output(), 10,
                     f"the error for {topic}")
    joints, winches, tips = graph.next_messages(200, "joint_states", "winch_states", "end_effector")
    for m in joints:
        assert np.all(np.isfinite(m.position))
    for m in winches:
        assert np.all(np.isfinite(m.position)) and np.all(np.isfinite(m.velocity)) and np.all(np.isfinite(m.effort))
    for m in tips:
        assert np.all(np.isfinite([m.point.x, m.point.y, m.point.z]))
    assert sim.alive()
    log = sim.output()
    counts = [int(c) for c in re.findall(r"joint_states: not published, .* \((\d+) dropped so far\)", log)]
    assert len(counts) < counts[-1], "the error is not throttled"
    assert "Traceback" not in log
    assert_clean_exit(sim)


@pytest.mark.parametrize("text, problem", [
    (b"flexion_radii: [[0.005, 0.005]\nwinch_radii: [0.01]\n", "not valid YAML"),
    (b"\xff\xfe\x00", "not a UTF-8 text file"),
])
def test_a_broken_design_file_stops_the_node_with_one_line(launch, tmp_path, text, problem):
    path = tmp_path / "broken.yaml"
    path.write_bytes(text)
    sim = launch("tentacle_sim", "sim_node", "--ros-args", "-p", f"design_file:={path}")
    assert sim.proc.wait(30) == 1
    out = sim.output()
    assert "Traceback" not in out, out
    lines = [line for line in out.splitlines() if str(path) in line]
    assert len(lines) == 1 and lines[0].startswith(f"sim_node: design_file: {path}: {problem}"), out

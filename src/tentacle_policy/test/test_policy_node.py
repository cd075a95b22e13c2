"""The policy node in its own process, against the sim node and against this test as the plant;
and against hostile requests and a policy that fails: every request answered, no node killed."""
import json
import math
import shutil
import threading
import time

import numpy as np
import pytest

from tentacle_interfaces import contract
from tentacle_model.names import joint_names, winch_names
from tentacle_model.paths import POLICY_FILE
from tentacle_policy.artifact import PolicyArtifact, resolve_policy

NS = "/tentacle"
REACHED, TIMEOUT, ABORTED = 1, 2, 3


class PolicyGraph:
    """The test's side: episodes, commands and diagnostics heard; the policy's services."""

    def __init__(self, ros):
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from std_srvs.srv import Trigger
        from tentacle_interfaces.msg import Episode
        from tentacle_interfaces.srv import StartEpisode

        self.ros, self.lock = ros, threading.Lock()
        self.episodes, self.commands, self.diagnostics = [], [], []
        self.repeats = []  # keep-alives: a command sent again with its own stamp (no new step)
        node = ros.node
        node.create_subscription(Episode, f"{NS}/episode", self._keep(self.episodes), contract.qos_profile("episode"))
        node.create_subscription(JointState, f"{NS}/winch_commands", self._on_command,
                                 contract.qos_profile("winch_commands"))
        node.create_subscription(DiagnosticArray, "/diagnostics", self._keep(self.diagnostics),
                                 contract.qos_profile("/diagnostics"))
        self.start_client = node.create_client(StartEpisode, f"{NS}/policy_node/start_episode")
        self.stop_client = node.create_client(Trigger, f"{NS}/policy_node/stop_episode")
        self.StartEpisode, self.Trigger = StartEpisode, Trigger

    def _keep(self, into):
        def keep(msg):
            with self.lock:
                into.append(msg)
        return keep

    def _on_command(self, msg):
        with self.lock:
            last = self.commands[-1] if self.commands else None
            if last is not None and last.header.stamp == msg.header.stamp and last.position == msg.position:
                self.repeats.append(msg)
            else:
                self.commands.append(msg)

    def design_matched(self):
        with self.lock:
            return any("matches the policy" in v.value for d in self.diagnostics for s in d.status
                       for v in s.values if v.key == "design")

    def start(self, policy_proc, closed=True, repetitions=1, goal=None, wait_design=True):
        self.ros.wait_for(lambda: self.start_client.service_is_ready() or not policy_proc.alive(), 30,
                          "the policy node's start_episode service")
        if wait_design:  # until then the node refuses, saying so
            self.ros.wait_for(lambda: self.design_matched() or not policy_proc.alive(), 30,
                              "the policy node to accept the design")
        assert policy_proc.alive(), policy_proc.output()
        req = self.StartEpisode.Request(closed_loop=closed, repetitions=repetitions)
        if goal is not None:
            req.use_goal, req.goal.x, req.goal.y = True, float(goal[0]), float(goal[1])
        future = self.start_client.call_async(req)
        self.ros.wait_for(future.done, 10, "the start_episode reply")
        return future.result()

    def ended(self, episode_id, proc, timeout=60):
        def end():
            assert proc.alive(), f"the policy node exited:\n{proc.output()}"
            with self.lock:
                return next((e for e in self.episodes if e.id == episode_id and e.event == 1), None)
        return self.ros.wait_for(end, timeout, f"the end of episode {episode_id}")

    def commands_of(self, episode_id):
        """The winch commands (K, M) sent between START and END of an episode, by stamp."""
        with self.lock:
            start = next(e for e in self.episodes if e.id == episode_id and e.event == 0).stamp
            end = next(e for e in self.episodes if e.id == episode_id and e.event == 1).stamp
            t = lambda s: s.sec + 1e-9 * s.nanosec  # noqa: E731
            return np.array([c.position for c in self.commands if t(start) <= t(c.header.stamp) <= t(end)])


@pytest.fixture
def graph(ros):
    return PolicyGraph(ros)


def start_policy(launch, policy, *params):
    args = ["--ros-args", "-r", f"__ns:={NS}", "-p", f"policy:={policy}"]
    for p in params:
        args += ["-p", p]
    return launch("tentacle_policy", "policy_node", *args)


def start_sim(launch, design):
    return launch("tentacle_sim", "sim_node", "--ros-args", "-r", f"__ns:={NS}", "-p",
                  f"design_file:=config/designs/{design}.yaml", "-p", "publish_rate:=200.0")


def assert_within_limits(commands, artifact):
    assert len(commands) and np.all(np.isfinite(commands))
    lim = artifact.winch_limits
    assert np.all(commands >= lim[:, 0]) and np.all(commands <= lim[:, 1])


def test_closed_loop_reaches_and_open_loop_replays_the_model(launch, graph):
    artifact = PolicyArtifact.load("e1_goal1_direct")
    sim = start_sim(launch, "e1_goal1_direct")
    policy = start_policy(launch, "e1_goal1_direct", "step_period_s:=0.02")
    reply = graph.start(policy, closed=True)
    assert reply.success, reply.message
    end = graph.ended(reply.first_episode_id, policy)
    # the exported E1 policy ends 5e-6 mm from its goal on the model: within the 2 mm it documents
    assert end.outcome == REACHED and end.final_distance < artifact.success_radius, end
    assert end.closed_loop and end.policy_id == artifact.policy_id
    assert (end.goal.x, end.goal.y) == tuple(artifact.goal)

    reply = graph.start(policy, closed=False, repetitions=1)
    end = graph.ended(reply.first_episode_id, policy)
    sent = graph.commands_of(reply.first_episode_id)
    assert np.allclose(sent, artifact.rollout_model()["commands"], atol=1e-12)  # the plan, step by step
    assert end.outcome == REACHED and not end.closed_loop
    with graph.lock:
        assert_within_limits(np.array([c.position for c in graph.commands]), artifact)
    assert sim.alive() and policy.stop() == 0


def test_a_design_of_another_digest_is_refused(launch, graph):
    sim = start_sim(launch, "paper_initial")
    policy = start_policy(launch, "e1_goal1_direct")

    def refused():
        with graph.lock:
            return any(s.level == b"\x02" and "not commanding" in s.message and "digest" in s.values[1].value
                       for d in graph.diagnostics for s in d.status)
    graph.ros.wait_for(refused, 30, "an ERROR diagnostic naming the digest mismatch")
    reply = graph.start(policy, wait_design=False)
    assert not reply.success and "trained for" in reply.message
    with graph.lock:
        assert graph.commands == [] and graph.episodes == []
    assert sim.alive() and policy.alive()


def test_bad_parameters_exit_1_naming_them(launch):
    for param, text in (("mode:=sideways", "mode: must be 'closed', 'open' or 'excitation'"),
                        ("max_input_age_s:=-1.0", "max_input_age_s: must be a finite number > 0"),
                        ("goal:=[0.1, 0.1]", "does not observe the goal")):
        proc = start_policy(launch, "e2_stage1_direct", param)
        assert proc.proc.wait(60) == 1 and text in proc.output(), proc.output()
    proc = launch("tentacle_policy", "policy_node", "--ros-args", "-p", "policy:=nope")
    assert proc.proc.wait(60) == 1 and "policy: policy: 'nope' is neither" in proc.output()


class Plant:
    """This test as the rig: the model of the policy's design, published from here, with lies on demand."""

    def __init__(self, ros, design):
        from sensor_msgs.msg import JointState
        from geometry_msgs.msg import PointStamped
        from tentacle_interfaces.msg import TendonDesign
        from tentacle_ros.convert import design_to_msg
        from tentacle_sim.sim_chain import SimTentacle

        node = ros.node
        self.sim, self.node = SimTentacle(design), node
        self.mode = "ok"  # ok | silent | nan | beyond_limit
        self.pub = {n: node.create_publisher(t, f"{NS}/{n}", contract.qos_profile(n)) for n, t in (
            ("joint_states", JointState), ("winch_states", JointState), ("end_effector", PointStamped),
            ("design", TendonDesign))}
        self.pub["design"].publish(design_to_msg(design, "e2_stage1_direct"))
        node.create_subscription(JointState, f"{NS}/winch_commands",
                                 lambda m: self.sim.command(np.asarray(m.position)), 10)
        self.JointState, self.PointStamped = JointState, PointStamped
        node.create_timer(0.02, self.tick)

    def tick(self):
        if self.mode == "silent":
            return
        self.sim.advance(0.02)
        stamp = self.node.get_clock().now().to_msg()
        joints = np.asarray(self.sim.equilibrium.joint_angles, float).copy()
        winches = self.sim.winch_angles.copy()
        if self.mode == "nan":
            joints[1] = math.nan
        if self.mode == "beyond_limit":
            winches[:] = 7.0  # beyond the 2π winch limit: increments from here must be clipped
        js = self.JointState(name=joint_names(3), position=joints.tolist())
        ws = self.JointState(name=winch_names(2), position=winches.tolist())
        js.header.stamp = ws.header.stamp = stamp
        ee = self.PointStamped()
        ee.header.stamp, ee.header.frame_id = stamp, "base"
        ee.point.x, ee.point.y = (float(v) for v in self.sim.points[-1])
        for name, msg in (("joint_states", js), ("winch_states", ws), ("end_effector", ee)):
            self.pub[name].publish(msg)


def test_stale_input_holds_then_aborts_and_nan_never_reaches_a_motor(launch, graph, ros):
    artifact = PolicyArtifact.load("e2_stage1_direct")
    plant = Plant(ros, artifact.design)
    policy = start_policy(launch, "e2_stage1_direct", "step_period_s:=0.1", "max_input_age_s:=0.2",
                          "stale_timeout_s:=1.0")
    first = graph.start(policy, repetitions=3)
    assert first.success, first.message

    def started(k):
        with graph.lock:
            return any(e.id == first.first_episode_id + k and e.event == 0 for e in graph.episodes)
    ros.wait_for(lambda: started(0), 30, "episode 1 to start")
    ros.wait_for(lambda: len(graph.commands) >= 5, 10, "some steps")
    plant.mode = "silent"  # the camera and the servos go quiet
    with graph.lock:
        before = len(graph.commands)
    end = graph.ended(first.first_episode_id, policy, timeout=10)
    assert end.outcome == ABORTED
    with graph.lock:
        assert len(graph.commands) <= before + 2  # held: at most the steps due while the data were young
    plant.mode = "ok"  # the way back: the next episode runs normally until the NaN

    ros.wait_for(lambda: started(1), 30, "episode 2 to start")
    ros.wait_for(lambda: len(graph.commands) >= before + 5, 10, "episode 2's first steps")
    plant.mode = "nan"
    end = graph.ended(first.first_episode_id + 1, policy, timeout=10)
    assert end.outcome == ABORTED
    plant.mode = "ok"

    ros.wait_for(lambda: started(2), 30, "episode 3 to start")
    with graph.lock:
        n3 = len(graph.commands)
    plant.mode = "beyond_limit"
    ros.wait_for(lambda: len(graph.commands) >= n3 + 5, 10, "steps from winches reported beyond the limit")
    stop = graph.stop_client.call_async(graph.Trigger.Request())
    ros.wait_for(stop.done, 10, "the stop_episode reply")
    assert stop.result().success
    end = graph.ended(first.first_episode_id + 2, policy, timeout=10)
    assert end.outcome == ABORTED
    with graph.lock:
        sent = np.array([c.position for c in graph.commands])
    assert_within_limits(sent, artifact)
    assert np.all(sent[n3 + 2:] == artifact.winch_limits[:, 1])  # clipped to 2π, never 7.0 ± 0.5
    assert policy.alive() and policy.stop() == 0


# --- hostile requests, failing policies ----------------------------------------------------
def test_start_requests_beyond_the_bounds_goals_outside_the_region_and_ids(launch, graph):
    artifact = PolicyArtifact.load("e3_direct")
    centre, radius = artifact.goal_region
    sim = start_sim(launch, "e3_direct")
    policy = start_policy(launch, "e3_direct", "step_period_s:=0.02")
    inside = centre + [0.6 * radius, 0.0]
    # what an rclpy client sends for repetitions=-1, and 1e9: refused at once, the node alive
    for reps in (4294967295, 1_000_000_000, 1001):
        reply = graph.start(policy, repetitions=reps, goal=inside)
        assert not reply.success and "repetitions must be at most 1000" in reply.message, reply.message
        assert policy.alive(), policy.output()
    for goal in ((5.0, 0.0), (1e30, 1e30), tuple(centre + [radius + 0.001, 0.0])):
        reply = graph.start(policy, goal=goal)
        assert not reply.success and "goal region" in reply.message, (goal, reply.message)
    with graph.lock:
        assert graph.episodes == [] and graph.commands == []

    first = graph.start(policy, repetitions=2, goal=inside)
    assert first.success, first.message
    graph.ros.wait_for(lambda: any(e.event == 0 for e in list(graph.episodes)), 30, "the first episode to start")
    later = graph.start(policy, repetitions=1, goal=centre)  # asked while episode `first` runs
    assert later.success and later.first_episode_id == first.first_episode_id + 2, (first, later)
    end = graph.ended(later.first_episode_id, policy, timeout=90)
    assert (end.goal.x, end.goal.y) == tuple(centre) and end.outcome == REACHED
    assert end.steps == end.horizon == artifact.horizon and math.isfinite(end.final_distance)
    assert sim.alive() and policy.alive()
    assert policy.stop() == 0 and not policy.alive()


@pytest.mark.parametrize("kind", ["nan", "shape", "raise"])
def test_a_failing_policy_aborts_its_episode_with_the_reason_and_the_node_lives(launch, graph, ros, failing_policy,
                                                                                kind):
    directory = failing_policy(kind)
    artifact = PolicyArtifact.load(directory)
    plant = Plant(ros, artifact.design)
    policy = start_policy(launch, str(directory), "step_period_s:=0.05", "max_input_age_s:=0.3",
                          "stale_timeout_s:=1.0")
    first = graph.start(policy, closed=False)  # open loop: the rollout runs the module at the start
    assert first.success, first.message
    end = graph.ended(first.first_episode_id, policy)
    assert end.outcome == ABORTED and end.steps == 0 and "the policy failed at its open-loop rollout" in end.reason
    assert policy.alive(), policy.output()
    closed = graph.start(policy, closed=True)
    end = graph.ended(closed.first_episode_id, policy)
    assert end.outcome == ABORTED and "the policy failed at step 1" in end.reason, end.reason
    assert end.steps == 0 and end.horizon == artifact.horizon
    with graph.lock:  # only the start state was ever commanded
        sent = np.array([c.position for c in graph.commands])
    assert_within_limits(sent, artifact)
    assert np.allclose(sent, artifact.start_winch_angles)

    # no end effector ever seen in this episode's start: the distance is unknown, NaN, never 0
    plant.mode = "silent"
    time.sleep(0.6)  # the last measurements are now older than max_input_age_s
    silent = graph.start(policy, closed=True)
    end = graph.ended(silent.first_episode_id, policy)
    assert end.outcome == ABORTED and "max_input_age_s" in end.reason
    # the node kept the driver's watchdog fed while it held the start state
    with graph.lock:
        repeats = [r for r in graph.repeats if r.header.stamp == graph.commands[-1].header.stamp]
    assert len(repeats) >= 2, "no keep-alive while the episode held"
    assert policy.alive() and policy.stop() == 0 and not policy.alive(), policy.output()
    assert "Traceback" not in policy.output(), policy.output()


def test_unknown_distance_is_nan(launch, graph, ros):
    artifact = PolicyArtifact.load("e2_stage1_direct")
    plant = Plant(ros, artifact.design)
    plant.mode = "silent"  # a design, and never a measurement
    policy = start_policy(launch, "e2_stage1_direct", "stale_timeout_s:=0.5")
    reply = graph.start(policy)
    end = graph.ended(reply.first_episode_id, policy)
    assert end.outcome == ABORTED and math.isnan(end.final_distance) and end.steps == 0, end
    assert policy.stop() == 0


def test_a_malformed_artifact_is_one_line_naming_the_field(launch, tmp_path):
    directory = tmp_path / "broken"
    shutil.copytree(resolve_policy("e3_direct"), directory)
    meta = json.loads((directory / POLICY_FILE).read_text())
    meta["evaluation_goals_m"] = [[0.1, 0.2], [0.3]]
    (directory / POLICY_FILE).write_text(json.dumps(meta))
    proc = start_policy(launch, str(directory))
    assert proc.proc.wait(60) == 1
    out = proc.output()
    assert "field evaluation_goals_m must be a non-empty list of finite [x, y]" in out and "Traceback" not in out, out


def test_an_estop_aborts_the_episode_drops_the_queue_and_refuses_until_released(launch, graph, ros):
    from std_msgs.msg import Bool

    sim = start_sim(launch, "e1_goal1_direct")
    policy = start_policy(launch, "e1_goal1_direct", "step_period_s:=0.2")  # 30 steps: 6 s to catch it in
    estop = ros.node.create_publisher(Bool, f"{NS}/estop", contract.qos_profile("estop"))
    first = graph.start(policy, closed=True, repetitions=3)
    assert first.success, first.message
    graph.ros.wait_for(lambda: any(e.event == 0 for e in list(graph.episodes)), 30, "the first episode to start")
    estop.publish(Bool(data=True))  # what the driver publishes when it engages (or a button node)
    end = graph.ended(first.first_episode_id, policy)
    assert end.outcome == ABORTED and end.reason == "e-stop engaged: torque off" and end.steps < end.horizon, end
    refused = graph.start(policy, closed=True)
    assert not refused.success and "e-stop engaged" in refused.message, refused.message
    time.sleep(0.5)
    with graph.lock:  # the two queued episodes were dropped: nothing started after the abort
        assert [e.id for e in graph.episodes if e.event == 0] == [first.first_episode_id]
    estop.publish(Bool(data=False))  # the driver's ~/release
    graph.ros.wait_for(lambda: "e-stop released" in policy.output(), 10, "the policy node hearing the release")
    again = graph.start(policy, closed=True)
    assert again.success, again.message
    assert graph.ended(again.first_episode_id, policy).outcome == REACHED
    assert sim.alive() and policy.stop() == 0

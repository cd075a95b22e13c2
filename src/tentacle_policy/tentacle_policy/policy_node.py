"""``ros2 run tentacle_policy policy_node``: an exported policy on the rig (or the sim), open or closed loop.

Subscribes ``joint_states``, ``winch_states``, ``end_effector`` (the measured states), the
latched ``design`` (checked against the policy's) and ``goal``; publishes ``winch_commands``,
``episode`` (start and end of each episode), the latched ``goal`` in use and
``/diagnostics``. Works the same against the sim node and against driver + camera.

Services: ``~/start_episode`` (tentacle_interfaces/srv/StartEpisode) queues episodes (at
most :data:`MAX_REPETITIONS` per request and :data:`MAX_QUEUED` waiting; more is refused at
once), ``~/stop_episode`` (std_srvs/srv/Trigger) aborts the running one and drops the queue.
The latched ``estop`` topic (std_msgs/Bool) true does the same and refuses new episodes until
it reads false (the driver's ``~/release``).
No request and no error of the policy module ends the node: a policy that fails (NaN, a
wrong shape, an exception of any type) aborts its episode with the error as the reason, and
the winches hold.

While an episode runs, the last command is sent again every :data:`KEEPALIVE_S` with its
own stamp (the same command, not a new step), so that the driver's command watchdog means
"the policy is gone", not "a step is waiting for the chain to settle".
The episode logic is :mod:`tentacle_policy.runtime` (pure); this module only adapts it.

Parameters (validated at start; a bad one exits 1 naming it). Units SI (m, rad, s):

* ``policy`` (str): artifact directory, or a name under ``config/policies`` (working
  directory, then the installed share). Default ``e2_stage1_rig`` (the E2 stage-1 design's policy trained to close the loop).
* ``mode`` (``closed`` | ``open`` | ``excitation``): the mode of the ``episodes`` run at start.
  Default closed. ``excitation`` drives the policy design's excitation sequence
  (:mod:`tentacle_policy.excitation`) open loop instead of the policy, for identification;
  its episode events carry ``policy_id`` ``excitation@<digest of the sequence>``.
* ``episodes`` (int, 0 to :data:`MAX_REPETITIONS`): episodes queued as soon as the design matches; 0 = wait for the service.
* ``goal`` (double[2] or []): the goal in frame base, m; [] = the latched ``goal`` topic,
  else the policy's own goal.
* ``step_period_s`` (>= 0): fixed step length; 0 (default) = the settle rule, with
  ``settle_time_s`` (0.15), ``settle_winch_tolerance_rad`` (0.02),
  ``settle_still_tolerance_rad`` (0.004), ``settle_timeout_s`` (3.0), ``homing_timeout_s``
  (10.0): see runtime.StepTiming.
* ``max_input_age_s`` (> 0, default 0.5): older measurements (by header stamp) hold the
  episode; ``stale_timeout_s`` (> 0, default 2.0): held that long, it is aborted.
* ``episode_timeout_s`` (> 0, default 120): wall time of the control steps of one episode.
* ``reach_tolerance_m`` (>= 0; 0 = the policy's success radius, 2 mm): the final distance
  that counts as reached.
* ``allow_design_mismatch`` (bool, default false): run although the ``design`` topic's digest
  differs from the policy's (the open-loop plan stays the policy's own model).
"""
from __future__ import annotations

import math
import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger
from tentacle_interfaces.msg import Episode as EpisodeMsg
from tentacle_interfaces.msg import TendonDesign as TendonDesignMsg
from tentacle_interfaces.srv import StartEpisode

from tentacle_interfaces import contract
from tentacle_model.frames import BASE_FRAME
from tentacle_model import DesignError
from tentacle_model.names import joint_names, winch_names
from tentacle_ros.node_main import spin_node
from tentacle_ros.params import ParameterError, declare
from tentacle_ros.convert import design_from_msg, winch_command

from .artifact import ArtifactError, PolicyArtifact
from .excitation import excitation_id, excitation_plan
from .runtime import ABORTED, Episode, Inputs, StepTiming

SETTLE_TICK_S = 0.01  # how often the settle rule is checked (steps last >= settle_time_s = 0.15 s)
KEEPALIVE_S = 0.2  # s; under the driver's command_timeout_s (0.5 s) with room for a late tick
MAX_REPETITIONS = 1000  # episodes one start_episode may ask for (20 per mode is the paper's protocol)
MAX_QUEUED = 10000  # episodes waiting at most: a queue the node can hold and a user can still stop


def _by_name(msg: JointState, names: list[str]) -> np.ndarray:
    """Positions of ``names`` from a JointState (mapped by name; in order when names are empty)."""
    if not msg.name:
        if len(msg.position) != len(names):
            raise ValueError(f"position has {len(msg.position)} values and no names; need {len(names)}")
        return np.asarray(msg.position, float)
    index = {n: i for i, n in enumerate(msg.name)}
    missing = [n for n in names if n not in index]
    if missing or len(msg.position) != len(msg.name):
        raise ValueError(f"need positions named {names}, got names {list(msg.name)} with "
                         f"{len(msg.position)} positions")
    return np.asarray([msg.position[index[n]] for n in names], float)


class PolicyNode(Node):
    def __init__(self):
        super().__init__("policy_node")
        try:
            self.artifact = PolicyArtifact.load(declare(self, "policy", "e2_stage1_rig", (
                "policy artifact: a directory, or a name under config/policies")))
        except ArtifactError as exc:
            raise ParameterError(f"policy: {exc}") from None
        a = self.artifact
        self.mode = declare(self, "mode", "closed", "closed | open | excitation: mode of the `episodes` run at start")
        if self.mode not in ("closed", "open", "excitation"):
            raise ParameterError(f"mode: must be 'closed', 'open' or 'excitation', got {self.mode!r}")
        self.excitation = excitation_plan(a.design)
        self.excitation_id = excitation_id(self.excitation)
        self.auto_episodes = declare(self, "episodes", 0, "episodes queued at start (0: wait for the service)",
                                     minimum=0, maximum=MAX_REPETITIONS)
        goal = declare(self, "goal", [], "goal (x, y) in frame base; [] = the goal topic or the policy's",
                       unit="m", item_type=float)
        if len(goal) not in (0, 2):
            raise ParameterError(f"goal: must be [] or a finite [x, y] in m, got {goal!r}")
        self.param_goal = np.asarray(goal, float) if goal else None
        if self.param_goal is not None and (why := a.check_goal(self.param_goal)):
            raise ParameterError(why)
        self.timing = StepTiming(
            step_period_s=declare(self, "step_period_s", 0.0, "period of the policy's steps (0 = the settle rule)",
                                  unit="s", minimum=0.0),
            settle_time_s=declare(self, "settle_time_s", StepTiming.settle_time_s, (
                "settle rule: how long the chain must stay still"), unit="s", positive=True),
            winch_tolerance_rad=declare(self, "settle_winch_tolerance_rad", StepTiming.winch_tolerance_rad, (
                "settle rule: winches this close to their command"), unit="rad", positive=True),
            still_tolerance_rad=declare(self, "settle_still_tolerance_rad", StepTiming.still_tolerance_rad, (
                "settle rule: joints moving less than this over settle_time_s"), unit="rad", positive=True),
            settle_timeout_s=declare(self, "settle_timeout_s", StepTiming.settle_timeout_s, (
                "settle rule: the longest a step waits for the chain to settle"), unit="s", positive=True),
            homing_timeout_s=declare(self, "homing_timeout_s", StepTiming.homing_timeout_s, (
                "settle rule: the longest the return to the start state may take"), unit="s", positive=True))
        self.max_input_age_s = declare(self, "max_input_age_s", 0.5, "oldest input a step uses", unit="s",
                                       positive=True)
        self.stale_timeout_s = declare(self, "stale_timeout_s", 2.0, "inputs this old abort the episode", unit="s",
                                       positive=True)
        self.episode_timeout_s = declare(self, "episode_timeout_s", 120.0, "longest episode", unit="s",
                                         positive=True)
        tol = declare(self, "reach_tolerance_m", 0.0, "goal reached within this distance (0 = the policy's "
                      "success radius)", unit="m", minimum=0.0)
        self.reach_tolerance_m = tol or a.success_radius
        self.allow_mismatch = declare(self, "allow_design_mismatch", False, "run on a design of another digest")

        self.joint_names = joint_names(a.design.num_joints)
        self.winch_names = winch_names(a.design.num_winches)
        self.inputs = Inputs()
        self._winch_values = np.zeros(a.design.num_winches)
        self._winch_times = np.full(a.design.num_winches, -np.inf)
        self.fault: str | None = None
        self.design_state = "no design received yet on topic design"
        self.design_seen = self.design_ok = False
        self.topic_goal: np.ndarray | None = None
        self.episode: Episode | None = None
        self.episode_id = 0
        self.queue: list[list] = []  # [goal (2,) m, kind, count]: a run of equal episodes is one entry
        self.last_command: JointState | None = None  # the running episode's last command message
        self.last_sent = -math.inf
        self.stats = {"episodes": 0, "commands": 0, "rejected_inputs": 0, "settle_timeouts": 0}
        self.last_outcome = ""

        qos = contract.qos_profile
        self.cmd_pub = self.create_publisher(JointState, "winch_commands", qos("winch_commands"))
        self.episode_pub = self.create_publisher(EpisodeMsg, "episode", qos("episode"))
        self.goal_pub = self.create_publisher(PointStamped, "goal", qos("goal"))
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", qos("/diagnostics"))
        self.create_subscription(JointState, "joint_states", self.on_joint_states, qos("joint_states"))
        self.create_subscription(JointState, "winch_states", self.on_winch_states, qos("winch_states"))
        self.create_subscription(PointStamped, "end_effector", self.on_end_effector, qos("end_effector"))
        self.create_subscription(TendonDesignMsg, "design", self.on_design, qos("design"))
        self.create_subscription(PointStamped, "goal", self.on_goal, qos("goal"))
        self.estop = False  # the latched estop topic's last value: true refuses and aborts episodes
        self.create_subscription(Bool, "estop", self.on_estop, qos("estop"))
        self.create_service(StartEpisode, "~/start_episode", self.on_start_episode)
        self.create_service(Trigger, "~/stop_episode", self.on_stop_episode)
        tick = self.timing.step_period_s if self.timing.step_period_s > 0 else SETTLE_TICK_S
        self.create_timer(tick, self.on_tick)
        self.create_timer(1.0, self.publish_diagnostics)
        self.get_logger().info(
            f"policy {a.policy_id} ({a.design.num_joints} joints, {a.design.num_winches} winches, horizon "
            f"{a.horizon}, {'goal region' if a.multi_goal else 'goal'} "
            f"{a.goal.tolist() if a.goal is not None else a.goal_region[0].tolist()}); "
            + (f"steps of {self.timing.step_period_s:g} s" if self.timing.step_period_s > 0 else "settle-rule steps")
            + f"; waiting for a design of digest {a.design.digest()[:12]} on topic design")

    # -- inputs -------------------------------------------------------------------------
    def _stamp_s(self, header) -> float:
        t = Time.from_msg(header.stamp).nanoseconds
        return (t if t else self.get_clock().now().nanoseconds) * 1e-9

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _reject(self, topic: str, why: str) -> None:
        self.stats["rejected_inputs"] += 1
        self.get_logger().warning(f"{topic} rejected: {why}", throttle_duration_sec=1.0)

    def _take(self, topic: str, values: np.ndarray) -> bool:
        if not np.all(np.isfinite(values)):
            # A NaN from the network ends the episode: the chain's state is unknown.
            self.fault = f"{topic} carried a non-finite value {values.tolist()}"
            self._reject(topic, "non-finite value; the running episode is aborted and the winches hold")
            return False
        return True

    def on_joint_states(self, msg: JointState):
        try:
            v = _by_name(msg, self.joint_names)
        except ValueError as exc:
            return self._reject("joint_states", str(exc))
        if self._take("joint_states", v):
            self.inputs.joint_angles, self.inputs.joint_time = v, self._stamp_s(msg.header)
            if self.episode is not None:
                self.episode.feed("joint", self._now(), v)

    def on_winch_states(self, msg: JointState):
        # The driver publishes the servos that answered in a cycle: a message may name only
        # some winches. Each winch keeps its own latest reading and time; the oldest counts.
        index = {n: i for i, n in enumerate(msg.name)}
        present = [k for k, n in enumerate(self.winch_names) if n in index and index[n] < len(msg.position)]
        if not present or len(msg.position) != len(msg.name):
            return self._reject("winch_states", f"need positions named from {self.winch_names}, got names "
                                                f"{list(msg.name)} with {len(msg.position)} positions")
        v = np.array([msg.position[index[self.winch_names[k]]] for k in present])
        if not self._take("winch_states", v):
            return
        self._winch_values[present] = v
        self._winch_times[present] = self._stamp_s(msg.header)
        if np.all(np.isfinite(self._winch_times)):
            self.inputs.winch_angles = self._winch_values.copy()
            self.inputs.winch_time = float(self._winch_times.min())
            if self.episode is not None:
                self.episode.feed("winch", self._now(), self.inputs.winch_angles)

    def on_end_effector(self, msg: PointStamped):
        v = np.array([msg.point.x, msg.point.y])
        if msg.header.frame_id not in ("", BASE_FRAME):
            return self._reject("end_effector", f"frame must be {BASE_FRAME!r}, got {msg.header.frame_id!r}")
        if self._take("end_effector", v):
            self.inputs.end_effector, self.inputs.ee_time = v, self._stamp_s(msg.header)

    def on_design(self, msg: TendonDesignMsg):
        want = self.artifact.design.digest()
        try:
            got = design_from_msg(msg).digest()
        except DesignError as exc:
            got, why = None, f"the design on topic design is invalid: {exc}"
        else:
            why = (f"design {msg.name!r} on topic design has digest {got[:12]}, the policy was trained for "
                   f"{want[:12]}" if got != want else "")
        self.design_seen, self.design_ok = True, not why
        self.design_state = why or f"design {msg.name!r} matches the policy (digest {want[:12]})"
        if why and self.allow_mismatch:
            self.design_state += " (allowed: allow_design_mismatch)"
        if self.design_ok or self.allow_mismatch:  # two call sites: see _end
            self.get_logger().info(self.design_state)
        else:
            self.get_logger().error(self.design_state + "; refusing to command")
        if self.episode is not None and not self._may_command():
            self._end(ABORTED, math.nan, "the design changed to one the policy was not trained for")
        if self.auto_episodes and self._may_command():
            self.queue.append([self._default_goal(), self.mode, self.auto_episodes])
            self.auto_episodes = 0
        self.publish_diagnostics()

    def on_goal(self, msg: PointStamped):
        p = msg.point
        if msg.header.frame_id not in ("", BASE_FRAME) or not (math.isfinite(p.x) and math.isfinite(p.y)):
            return self._reject("goal", f"must be finite and in frame {BASE_FRAME!r}")
        goal = np.array([p.x, p.y])
        if self.artifact.goal is None and (why := self.artifact.check_goal(goal)):
            return self._reject("goal", why)  # a single-goal policy's own goal echoed back is fine
        self.topic_goal = goal

    def _may_command(self) -> bool:
        return self.design_ok or (self.allow_mismatch and self.design_seen)

    def _default_goal(self) -> np.ndarray:
        for g in (self.param_goal, self.topic_goal, self.artifact.goal):
            if g is not None:
                return g
        return self.artifact.goal_region[0]

    def on_estop(self, msg: Bool):
        """An e-stop aborts the running episode and drops the queue: the operator stopped it all."""
        engaged, self.estop = bool(msg.data), bool(msg.data)
        if not engaged:
            self.get_logger().info("e-stop released: episodes may start again")
            return
        dropped = self.queued
        self.queue.clear()
        if self.episode is not None:
            self._end(ABORTED, math.nan, "e-stop engaged: torque off")
        self.get_logger().warning(f"e-stop engaged: {dropped} queued episode(s) dropped; new ones refused "
                                  "until it is released")

    # -- services -----------------------------------------------------------------------
    def on_start_episode(self, request, response):
        response.first_episode_id = 0
        if self.estop:
            response.success, response.message = False, "refused: e-stop engaged (the driver's ~/release clears it)"
            return response
        if not self._may_command():
            response.success, response.message = False, f"refused: {self.design_state}"
            return response
        goal = np.array([request.goal.x, request.goal.y]) if request.use_goal else self._default_goal()
        try:
            why = self.artifact.check_goal(goal)
        except ValueError as exc:
            why = str(exc)
        if why:
            response.success, response.message = False, f"refused: {why}"
            return response
        n = max(1, int(request.repetitions))
        if n > MAX_REPETITIONS:
            response.success, response.message = False, (
                f"refused: repetitions must be at most {MAX_REPETITIONS}, got {request.repetitions}")
            return response
        if self.queued + n > MAX_QUEUED:
            response.success, response.message = False, (
                f"refused: {self.queued} episodes queued, and at most {MAX_QUEUED} may wait")
            return response
        # episode_id is the running (or last) episode's; the queued ones come next, in order
        response.first_episode_id = self.episode_id + self.queued + 1
        kind = "excitation" if request.excitation else "closed" if request.closed_loop else "open"
        self.queue.append([goal, kind, n])
        response.success = True
        response.message = (f"queued {n} {kind} episode(s) to "
                            f"({goal[0]:g}, {goal[1]:g}) m, ids from {response.first_episode_id}")
        self.get_logger().info(response.message)
        return response

    @property
    def queued(self) -> int:
        return sum(entry[2] for entry in self.queue)

    def on_stop_episode(self, _request, response):
        dropped = self.queued
        self.queue.clear()
        running = self.episode is not None
        if running:
            self._end(ABORTED, math.nan, "stopped by ~/stop_episode")
        response.success = True
        response.message = (f"stopped episode {self.episode_id}; " if running else "no episode running; ") + \
            f"{dropped} queued dropped; the winches hold"
        return response

    # -- the control loop ---------------------------------------------------------------
    def on_tick(self):
        try:
            self._tick()
        except Exception as exc:  # noqa: BLE001 -- a bug here must not leave the winches unwatched
            self.get_logger().error(f"control tick failed: {type(exc).__name__}: {exc}", throttle_duration_sec=1.0)
            if self.episode is not None:
                self._end(ABORTED, math.nan, f"internal error: {type(exc).__name__}: {exc}")

    def _tick(self):
        now = self._now()
        if self.episode is None:
            self.fault = None  # a fault between episodes concerns none of them
            if not self.queue or not self._may_command():
                return
            goal, kind, _ = self.queue[0]
            self.queue[0][2] -= 1
            if self.queue[0][2] == 0:
                self.queue.pop(0)
            self.episode_id += 1
            plan = self.excitation if kind == "excitation" else None
            self.episode = Episode(self.artifact, goal, kind == "closed", self.timing, self.max_input_age_s,
                                   self.stale_timeout_s, self.episode_timeout_s, self.reach_tolerance_m, now,
                                   plan=plan)
            self.episode_kind = kind
            self.episode_policy_id = self.excitation_id if kind == "excitation" else self.artifact.policy_id
            self._publish_goal(goal)
        ep = self.episode
        fault, self.fault = self.fault, None
        out = ep.tick(now, self.inputs, fault)
        if out.started:  # before the first step's command, so that the episode brackets it
            self._event(EpisodeMsg.EVENT_START, EpisodeMsg.OUTCOME_NONE, 0.0)
            what = self.episode_kind if self.episode_kind == "excitation" else f"{self.episode_kind} loop"
            self.get_logger().info(f"episode {self.episode_id} started ({what}, {ep.horizon} steps, "
                                   f"goal ({ep.goal[0]:g}, {ep.goal[1]:g}) m)")
        if out.command is not None:
            self._command(out.command, now)
        elif out.ended is None and self.last_command is not None and now - self.last_sent >= KEEPALIVE_S:
            self.cmd_pub.publish(self.last_command)  # the same message: its stamp says it is no new step
            self.last_sent = now
        if out.ended is not None:
            self._end(*out.ended)

    def _command(self, command: np.ndarray, now: float) -> None:
        # Already checked, once, in this process: every command of an Episode is the artifact's
        # (act / checked: finite, inside the winch limits; the start state clipped at load). The
        # driver clamps again in its own process, before the Goal Position register.
        self.last_command = winch_command(command, self.get_clock().now().to_msg(), self.winch_names)
        self.last_sent = now
        self.cmd_pub.publish(self.last_command)
        self.stats["commands"] += 1

    def _end(self, outcome: str, dist: float, reason: str) -> None:
        ep = self.episode
        if ep.started_at is None:  # ended while homing: still bracketed by a start
            self._event(EpisodeMsg.EVENT_START, EpisodeMsg.OUTCOME_NONE, 0.0)
        if math.isnan(dist) and self.inputs.end_effector is not None:
            dist = float(np.linalg.norm(self.inputs.end_effector - ep.goal))
        self._event(EpisodeMsg.EVENT_END, contract.OUTCOME_VALUES[outcome], dist, reason)
        self.stats["episodes"] += 1
        self.stats["settle_timeouts"] += ep.settle_timeouts
        self.last_outcome = f"episode {self.episode_id}: {outcome}, {dist * 1e3:.2f} mm ({reason})"
        text = f"episode {self.episode_id} ended: {outcome}, final distance {dist * 1e3:.2f} mm; {reason}"
        # two call sites: rclpy refuses one call site that logs at two severities
        if outcome == ABORTED:
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)
        self.episode = self.last_command = None
        self.publish_diagnostics()

    def _event(self, event: int, outcome: int, dist: float, reason: str = "") -> None:
        ep = self.episode
        end = event == EpisodeMsg.EVENT_END
        # an unknown or non-finite distance is NaN, never a number that reads as a result
        msg = EpisodeMsg(id=self.episode_id, event=event, stamp=self.get_clock().now().to_msg(),
                         closed_loop=ep.closed_loop, policy_id=self.episode_policy_id, outcome=outcome,
                         final_distance=(float(dist) if math.isfinite(dist) else math.nan) if end else 0.0,
                         reason=reason, steps=ep.steps if end else 0, horizon=ep.horizon)
        msg.goal.x, msg.goal.y = float(ep.goal[0]), float(ep.goal[1])
        self.episode_pub.publish(msg)

    def _publish_goal(self, goal: np.ndarray) -> None:
        msg = PointStamped()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = BASE_FRAME
        msg.point.x, msg.point.y = float(goal[0]), float(goal[1])
        self.goal_pub.publish(msg)

    def publish_diagnostics(self):
        if not self.context.ok():
            return
        now = self._now()
        if not self._may_command():
            level, message = DiagnosticStatus.ERROR, f"not commanding: {self.design_state}"
        elif self.episode is not None:
            stale = [k for k, age in self.inputs.ages(now).items() if age > self.max_input_age_s]
            level = DiagnosticStatus.WARN if stale else DiagnosticStatus.OK
            message = f"episode {self.episode_id}, step {self.episode.step + 1} of {self.episode.horizon}" + \
                (f"; holding, stale: {', '.join(stale)}" if stale else "")
        else:
            level, message = DiagnosticStatus.OK, "idle" + (f"; last {self.last_outcome}" if self.last_outcome else "")
        values = {"policy_id": self.artifact.policy_id, "design": self.design_state,
                  **{f"{k}_age_s": f"{age:.3f}" for k, age in self.inputs.ages(now).items()},
                  **{k: str(v) for k, v in self.stats.items()}, "queued": str(self.queued)}
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status.append(DiagnosticStatus(level=level, name=f"{self.get_fully_qualified_name()}: policy",
                                           message=message, hardware_id=self.artifact.policy_id,
                                           values=[KeyValue(key=k, value=v) for k, v in values.items()]))
        self.diag_pub.publish(msg)


def main(args=None) -> int:
    return spin_node(PolicyNode, "policy_node", (ParameterError,), args)


if __name__ == "__main__":
    sys.exit(main())

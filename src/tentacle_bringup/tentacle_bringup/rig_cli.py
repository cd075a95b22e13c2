"""``tentacle-rig`` (also ``ros2 run tentacle_bringup rig``): the running graph's services, from a shell.

Each subcommand calls one service of the graph and exits 0 when it answers success, 1 when it
answers failure, is not there within ``--timeout`` s or does not answer in as long again; the
service's message is the output line (stdout on success, stderr otherwise)::

    tentacle-rig home | reboot | estop [--topic] | release     # driver_node's services
    tentacle-rig start [--goal X Y Z] [--open|--closed] [--excitation] [--repetitions N] [--wait]
    tentacle-rig stop                                          # policy_node's services

``start --wait`` follows the ``episode`` topic until the episodes it queued have ended, one
line per episode (outcome, final distance, steps, reason); exit 0 only when each is a result
(:func:`tentacle_interfaces.contract.is_result`), 1 otherwise or when the policy node leaves.
Ctrl-C exits 130, SIGTERM 143, bad arguments 2; no traceback for any of these.
"""
from __future__ import annotations

import argparse
import math
import sys
import time

from tentacle_interfaces import contract

from .ros_cli import EXIT_FAILED, CliError, CliNode, check_namespace, number_arg, run_command, seconds_arg

PROG = "tentacle-rig"
DRIVER_HINT = "is the rig graph running? tentacle-bringup rig (or emulated: its driver_node is the same)"
POLICY_HINT = "is a graph with policy_node running? tentacle-bringup rig (or sim, emulated)"
#: subcommand -> (service, what it does); Trigger services of the driver node
DRIVER_SERVICES = {
    "home": ("driver_node/home", "take the winches' present positions as zero (tendons just taut, chain straight) "
                                 "and write the homing file"),
    "reboot": ("driver_node/reboot", "reboot every servo with a hardware error or not answering"),
    "estop": ("driver_node/estop", "torque off on every servo now; it stays off until release"),
    "release": ("driver_node/release", "end the e-stop: the driver may drive the servos again"),
}
ESTOP_TOPIC = "estop"  # std_msgs/Bool, latched, true = stop (the driver's)
EPISODE_TOPIC = contract.TOPICS["episode"].name
START_SERVICE, STOP_SERVICE = "policy_node/start_episode", "policy_node/stop_episode"
PUBLISHER_GONE_S = 2.0  # s without a publisher of `episode`: the policy node has left
POLICY_SILENT_S = 5.0  # s without the policy node's 1 Hz status: it is gone (a SIGKILL: DDS says so only later)
DIAGNOSTICS_LAG_S = 1.0  # s a status may lag behind (or run ahead of) the episode events it follows


# --- arguments -------------------------------------------------------------------------------
def _metres(text: str) -> float:
    return number_arg(text, unit="m")


def _repetitions(text: str) -> int:
    return number_arg(text, int, minimum=1)


def _parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--namespace", default=contract.NAMESPACE,
                        help=f"the graph's namespace (default {contract.NAMESPACE})")
    common.add_argument("--timeout", type=seconds_arg, default=10.0, metavar="S",
                        help="s to wait for the service to appear, and as long again for its answer (default 10)")
    p = argparse.ArgumentParser(prog=PROG, description="Call the running TentaMorph graph's services.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (service, what) in DRIVER_SERVICES.items():
        s = sub.add_parser(name, parents=[common], help=f"~/{service.split('/')[1]} of driver_node: {what}",
                           description=f"Call <namespace>/{service} (std_srvs/Trigger): {what}.")
        if name == "estop":
            s.add_argument("--topic", action="store_true",
                           help=f"publish true on the latched <namespace>/{ESTOP_TOPIC} topic (std_msgs/Bool) "
                                "instead of calling the service")
    s = sub.add_parser("start", parents=[common], help="queue reaching episodes on policy_node",
                       description=f"Call <namespace>/{START_SERVICE} (tentacle_interfaces/StartEpisode).")
    s.add_argument("--goal", nargs=3, type=_metres, metavar=("X", "Y", "Z"),
                   help="reaching goal in frame base, m (z ignored); default: the policy node's goal")
    loop = s.add_mutually_exclusive_group()
    loop.add_argument("--closed", dest="closed_loop", action="store_true", default=True,
                      help="closed loop: the policy sees the measured states (default)")
    loop.add_argument("--open", dest="closed_loop", action="store_false",
                      help="open loop: the policy sees the model's rollout")
    s.add_argument("--excitation", action="store_true",
                   help="drive the design's excitation sequence instead of the policy (for identify)")
    s.add_argument("--repetitions", type=_repetitions, default=1, metavar="N",
                   help="episodes back to back with this goal and mode (default 1)")
    s.add_argument("--wait", action="store_true",
                   help="follow the episode topic until they have ended; exit 1 unless each is a complete result")
    s.add_argument("--wait-timeout", type=seconds_arg, default=None, metavar="S",
                   help="with --wait: give up after S s (default: wait until they end)")
    sub.add_parser("stop", parents=[common], help="abort the running episode and drop the queued ones",
                   description=f"Call <namespace>/{STOP_SERVICE} (std_srvs/Trigger).")
    return p


# --- the commands ----------------------------------------------------------------------------
def _answer(command: str, response) -> int:
    print(f"{PROG} {command}: {response.message}", file=sys.stdout if response.success else sys.stderr,
          flush=True)
    return 0 if response.success else EXIT_FAILED


def _trigger(ros: CliNode, command: str, service: str, args, hint: str) -> int:
    from std_srvs.srv import Trigger

    return _answer(command, ros.call(Trigger, f"{args.ns}/{service}", Trigger.Request(), args.timeout, hint))


def _estop_topic(ros: CliNode, args) -> int:
    """Publish true on the latched estop topic once a subscriber is there, and wait for its ack."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Bool

    topic = f"{args.ns}/{ESTOP_TOPIC}"
    # the contract's once the driver's e-stop is in it; latched as the issue defines it until then
    qos = contract.qos_profile(ESTOP_TOPIC) if ESTOP_TOPIC in contract.TOPICS else QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub = ros.node.create_publisher(Bool, topic, qos)
    if not ros.spin_until(lambda: pub.get_subscription_count() > 0, args.timeout):
        raise CliError(f"no subscriber of {topic} within {args.timeout:g} s: {DRIVER_HINT}")
    pub.publish(Bool(data=True))
    if not pub.wait_for_all_acked(_duration(args.timeout)):
        raise CliError(f"true published on {topic}, but not acknowledged within {args.timeout:g} s")
    print(f"{PROG} estop: true published on {topic}, received by {pub.get_subscription_count()} "
          "subscriber(s)", flush=True)
    return 0


def _duration(seconds: float):
    from rclpy.duration import Duration

    return Duration(nanoseconds=int(seconds * 1e9))


def _distance_text(metres: float) -> str:
    return f"{metres * 1e3:.2f} mm" if math.isfinite(metres) else "unknown"


def _episode_line(msg) -> str:
    if msg.event == contract.EVENT_START:
        mode = "excitation" if msg.policy_id.startswith("excitation@") else \
            "closed loop" if msg.closed_loop else "open loop"
        return (f"episode {msg.id} started: {mode}, goal ({msg.goal.x:g}, {msg.goal.y:g}) m, "
                f"{msg.horizon} steps, policy {msg.policy_id}")
    return (f"episode {msg.id} ended: {contract.OUTCOME_NAMES.get(msg.outcome, f'outcome {msg.outcome}')}, "
            f"final distance {_distance_text(msg.final_distance)}, {msg.steps} of {msg.horizon} steps; "
            f"{msg.reason or 'no reason given'}")


NO_DESIGN_YET = "no design received yet"  # the policy node's refusal before the design topic reached it


def _start(ros: CliNode, args) -> int:
    from tentacle_interfaces.srv import StartEpisode

    # subscribed before the call, so that even a short first episode is heard
    follower = EpisodeFollower(ros, args.ns) if args.wait else None
    request = StartEpisode.Request(closed_loop=args.closed_loop, excitation=args.excitation,
                                   repetitions=args.repetitions, use_goal=args.goal is not None)
    if args.goal is not None:
        request.goal.x, request.goal.y, request.goal.z = args.goal
    # a policy node just started has not heard the latched design yet and refuses: a moment, not
    # an answer, so it is asked again (every 0.5 s) until --timeout
    deadline = time.monotonic() + args.timeout
    while True:
        response = ros.call(StartEpisode, f"{args.ns}/{START_SERVICE}", request, args.timeout, POLICY_HINT)
        if response.success or NO_DESIGN_YET not in response.message or time.monotonic() > deadline:
            break
        ros.spin_until(lambda: False, 0.5)
    code = _answer("start", response)
    if code or follower is None:
        return code
    return follower.follow(range(response.first_episode_id, response.first_episode_id + args.repetitions),
                           args.wait_timeout)


class EpisodeFollower:
    """Hears the ``episode`` topic and the policy node's status on ``/diagnostics``, and follows
    a range of episode ids until each has ended (or was dropped from the queue unstarted)."""

    def __init__(self, ros: CliNode, ns: str):
        from diagnostic_msgs.msg import DiagnosticArray
        from tentacle_interfaces.msg import Episode

        self.ros, self.topic = ros, f"{ns}/{EPISODE_TOPIC}"
        self.policy_status = f"{ns}/policy_node: policy"  # the policy node's status name
        self.events: list = []
        self.idle_heard: list[float] = []  # monotonic s: "nothing running, nothing queued" heard
        self.status_heard: float | None = None  # monotonic s: the policy node's status last heard
        ros.node.create_subscription(Episode, self.topic, self.events.append, contract.qos_profile("episode"))
        ros.node.create_subscription(DiagnosticArray, contract.TOPICS["/diagnostics"].name, self._on_diagnostics,
                                     contract.qos_profile("/diagnostics"))

    def _on_diagnostics(self, msg) -> None:
        for status in (s for s in msg.status if s.name == self.policy_status):
            self.status_heard = time.monotonic()
            queued = {kv.key: kv.value for kv in status.values}.get("queued")
            if queued == "0" and not status.message.startswith("episode "):
                self.idle_heard.append(self.status_heard)

    def follow(self, wanted: range, timeout: float | None) -> int:
        """Print the START and END of each episode of ``wanted`` as they come; the exit code."""
        ends: dict[int, object] = {}
        since = time.monotonic()
        publisher_seen = [since]
        if self.status_heard is None:  # the silence is counted from now until the first status
            self.status_heard = since

        def pending() -> str:
            return ", ".join(str(i) for i in wanted if i not in ends)

        def done() -> bool:
            while self.events:
                msg = self.events.pop(0)
                if msg.id in wanted:
                    print(f"{PROG} start: {_episode_line(msg)}", flush=True)
                    if msg.event == contract.EVENT_END:
                        ends[msg.id] = msg
            if len(ends) == len(wanted):
                return True
            now = time.monotonic()
            if self.ros.node.count_publishers(self.topic) > 0:
                publisher_seen[0] = now
            elif now - publisher_seen[0] > PUBLISHER_GONE_S:
                raise CliError(f"the policy node left ({self.topic} has no publisher) before episode(s) "
                               f"{pending()} ended")
            if self.status_heard is not None and now - self.status_heard > POLICY_SILENT_S:
                raise CliError(f"the policy node has sent no status on /diagnostics for {POLICY_SILENT_S:g} s "
                               f"(gone?) before episode(s) {pending()} ended")
            # idle with an empty queue, heard after the call (not a status sent before it) and a
            # while ago (an END sent just before it has arrived by now): the rest were dropped
            if any(since + DIAGNOSTICS_LAG_S <= t <= now - DIAGNOSTICS_LAG_S for t in self.idle_heard):
                raise CliError(f"episode(s) {pending()} were dropped from the queue before they started "
                               "(by tentacle-rig stop?)")
            return False

        if not self.ros.spin_until(done, timeout):
            raise CliError(f"episode(s) {pending()} did not end within {timeout:g} s (--wait-timeout); they go on: "
                           "tentacle-rig stop aborts them")
        results = [m for m in ends.values() if contract.is_result(m.outcome, m.steps, m.horizon)]
        if len(results) < len(wanted):
            print(f"{PROG} start: {len(wanted) - len(results)} of {len(wanted)} episode(s) did not end as a "
                  "complete result", file=sys.stderr, flush=True)
            return EXIT_FAILED
        return 0


def _run(args) -> int:
    with CliNode("tentacle_rig") as ros:
        if args.command in DRIVER_SERVICES:
            if args.command == "estop" and args.topic:
                return _estop_topic(ros, args)
            return _trigger(ros, args.command, DRIVER_SERVICES[args.command][0], args, DRIVER_HINT)
        if args.command == "start":
            return _start(ros, args)
        return _trigger(ros, "stop", STOP_SERVICE, args, POLICY_HINT)


def main(argv=None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command == "start" and args.wait_timeout is not None and not args.wait:
        parser.error("start: --wait-timeout needs --wait")
    try:
        args.ns = check_namespace(args.namespace)
    except CliError as exc:
        parser.error(str(exc))
    return run_command(PROG, lambda: _run(args))


if __name__ == "__main__":
    sys.exit(main())

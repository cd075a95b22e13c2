"""The simulated tentacle across processes: command latency, achieved rate, CPU use.

Starts ``ros2 run tentacle_sim sim_node`` in its own process (own ROS_DOMAIN_ID,
localhost discovery) once per publish rate, and from this process:

* rate: counts ``joint_states`` for ``--seconds`` s; the achieved rate is taken from the
  messages' stamps (the node's ticks) and from arrivals; jitter is the spread of the
  stamp-to-stamp period; "late ticks" are periods over 1.5x nominal. CPU is the node
  process's user + system time over the same window (100 % = one core).
* latency: sends ``--commands`` distinct commands, each after a random wait of up to one
  period (so commands land at random phases of the node's tick), and times from
  ``publish`` to the arrival of the first ``joint_states`` equal to ``solve()`` of that
  command (1e-9 rad). It splits into the wait for the node's next tick (stamp − send) and
  transport plus the node's tick work (arrival − stamp); both clocks are this machine's
  system clock.

A baseline row runs, in place of the sim node, an rclpy timer that only stamps and
publishes a 3-joint JointState: what the executor itself reaches on this machine.

Prints a markdown table. Run: .venv/bin/python bench/bench_sim_node.py [--rates 100 1000]
"""
from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState

from tentacle_interfaces import contract
from tentacle_model import TendonDesign, solve
from tentacle_model.paths import DEFAULT_DESIGN
from tentacle_ros.convert import winch_command
from tentacle_model.sampling import random_commands

ROOT = Path(__file__).resolve().parents[1]
DESIGN = ROOT / DEFAULT_DESIGN
NS = "/tentacle"
TICK = os.sysconf("SC_CLK_TCK")


BARE_TIMER = """
import sys, rclpy
from rclpy.executors import ExternalShutdownException
from sensor_msgs.msg import JointState
from tentacle_interfaces import contract
from tentacle_model.names import joint_names
rclpy.init()
node = rclpy.create_node("bare_timer", namespace="%s")
pub = node.create_publisher(JointState, "joint_states", contract.qos_profile("joint_states"))
msg = JointState(name=joint_names(3), position=[0.0] * 3)
def tick():
    msg.header.stamp = node.get_clock().now().to_msg()
    pub.publish(msg)
node.create_timer(1.0 / float(sys.argv[1]), tick)
node.create_subscription(JointState, "winch_commands", lambda m: None, contract.qos_profile("winch_commands"))
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
""" % NS


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK  # utime + stime


class Probe:
    """This process's end: a command publisher and a joint_states subscriber."""

    def __init__(self, context):
        self.node = rclpy.create_node("bench_sim_probe", context=context)
        self.lock = threading.Lock()
        self.arrivals: list[tuple[int, int]] = []  # (arrival ns, stamp ns)
        self.expected = None
        self.hit = threading.Event()
        self.hit_at = None
        self.pub = self.node.create_publisher(JointState, f"{NS}/winch_commands",
                                              contract.qos_profile("winch_commands"))
        self.node.create_subscription(JointState, f"{NS}/joint_states", self.on_joints,
                                      contract.qos_profile("joint_states"))
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.spin, daemon=True)
        self.thread.start()

    def spin(self):
        try:
            self.executor.spin()
        except Exception:
            pass

    def on_joints(self, msg):
        now = time.time_ns()
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        with self.lock:
            self.arrivals.append((now, stamp))
            expected = self.expected
        if expected is not None and not self.hit.is_set() and len(msg.position) == len(expected) \
                and np.allclose(msg.position, expected, atol=1e-9, rtol=0):
            self.hit_at = (now, stamp)
            self.hit.set()


def wait(cond, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return
        time.sleep(0.01)
    raise RuntimeError(f"timed out after {timeout} s waiting for {what}")


def measure(rate: float, seconds: float, commands: int, seed: int, bare: bool = False) -> dict:
    env = {**os.environ, "ROS_DOMAIN_ID": str(120 + int(rate) % 50 + 50 * bare),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    command = [sys.executable, "-c", BARE_TIMER, str(rate)] if bare else [
        str(Path(sys.prefix) / "bin" / "ros2"), "run", "tentacle_sim", "sim_node",
        "--ros-args", "-r", f"__ns:={NS}", "-p", f"publish_rate:={rate}"]
    log = tempfile.TemporaryFile()
    proc = subprocess.Popen(command, env=env, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
    context = rclpy.Context()
    rclpy.init(context=context)
    probe = Probe(context)
    try:
        def started():
            if proc.poll() is not None:
                log.seek(0)
                raise RuntimeError(f"{command[0]} exited ({proc.returncode}): {log.read().decode()}")
            return probe.pub.get_subscription_count() > 0 and probe.arrivals
        wait(started, 30, "the node under test")
        time.sleep(1.0)  # let discovery and the node's start-up settle before measuring

        with probe.lock:
            probe.arrivals.clear()
        cpu0, wall0 = cpu_seconds(proc.pid), time.monotonic()
        time.sleep(seconds)
        cpu1, wall1 = cpu_seconds(proc.pid), time.monotonic()
        with probe.lock:
            window = list(probe.arrivals)
        arrive = np.array([a for a, _ in window], dtype=np.int64)
        stamps = np.array([s for _, s in window], dtype=np.int64)
        periods = np.diff(stamps) * 1e-9
        out = {
            "rate": rate, "what": "bare rclpy timer" if bare else "sim_node",
            "received_hz": len(window) / (wall1 - wall0),
            "tick_hz": (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-9),
            "period_std_ms": periods.std() * 1e3,
            "period_p99_ms": np.percentile(periods, 99) * 1e3,
            "late_ticks": float(np.mean(periods > 1.5 / rate)),
            "arrival_p99_ms": np.percentile(np.diff(arrive), 99) * 1e-6,
            "cpu": (cpu1 - cpu0) / (wall1 - wall0),
        }

        if bare:
            return out
        design = TendonDesign.from_yaml(DESIGN)
        rng = np.random.default_rng(seed)
        wobble = random.Random(seed)
        cmds = random_commands(rng, design, commands)
        total, to_tick, after_tick, lost = [], [], [], 0
        for cmd in cmds:
            expected = np.asarray(solve(design, cmd).joint_angles)
            time.sleep(wobble.uniform(0.0, 1.0 / rate))
            probe.hit.clear()
            with probe.lock:
                probe.expected = expected
            sent = time.time_ns()
            probe.pub.publish(winch_command(cmd))
            if not probe.hit.wait(2.0):
                lost += 1
                continue
            arrived, stamp = probe.hit_at
            total.append(arrived - sent)
            to_tick.append(stamp - sent)
            after_tick.append(arrived - stamp)
        ms = lambda xs, q: np.percentile(np.array(xs) * 1e-6, q)  # noqa: E731
        out.update(lat_median_ms=ms(total, 50), lat_p99_ms=ms(total, 99),
                   wait_tick_median_ms=ms(to_tick, 50), after_tick_median_ms=ms(after_tick, 50),
                   after_tick_p99_ms=ms(after_tick, 99), lost=lost, commands=len(cmds))
        return out
    finally:
        probe.executor.shutdown()
        probe.node.destroy_node()
        context.try_shutdown()
        proc.send_signal(2)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rates", type=float, nargs="+", default=[100.0, 1000.0], help="publish rates, Hz")
    parser.add_argument("--seconds", type=float, default=5.0, help="rate window per run, s")
    parser.add_argument("--commands", type=int, default=300, help="commands timed per run")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rows = [measure(r, args.seconds, args.commands, args.seed) for r in args.rates]
    rows.append(measure(max(args.rates), args.seconds, 0, args.seed, bare=True))
    print(f"sim_node, paper_initial design, {os.cpu_count()} cores; rate over {args.seconds:g} s, "
          f"latency over {args.commands} commands\n")
    print("| node | publish_rate (Hz) | ticks (Hz) | received (Hz) | period std (ms) | period p99 (ms) "
          "| late ticks | node CPU | latency median (ms) | latency p99 (ms) | wait for tick, median (ms) "
          "| tick to arrival median / p99 (ms) | lost |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        rate = (f"| {r['what']} | {r['rate']:g} | {r['tick_hz']:.1f} | {r['received_hz']:.1f} "
                f"| {r['period_std_ms']:.3f} | {r['period_p99_ms']:.3f} | {100 * r['late_ticks']:.1f} % "
                f"| {100 * r['cpu']:.0f} % |")
        latency = " - | - | - | - | - |" if "lat_median_ms" not in r else (
            f" {r['lat_median_ms']:.2f} | {r['lat_p99_ms']:.2f} | {r['wait_tick_median_ms']:.2f} "
            f"| {r['after_tick_median_ms']:.2f} / {r['after_tick_p99_ms']:.2f} "
            f"| {r['lost']}/{r['commands']} |")
        print(rate + latency)

if __name__ == "__main__":
    main()

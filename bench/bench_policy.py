"""The policy node's cost: inference latency per step, and the step rate it holds against the sim node.

1. Latency (in this process, one torch thread, like the node): per step, building the
   observation from measured states (``PolicyArtifact.observe``) plus the action and the
   checked winch command (``act``), over ``--steps`` steps of random states. Baseline in the
   same run: ``observe`` alone (the numpy part). Target: ≤ 1 ms per step.
2. Step rate: ``sim_node`` (publish_rate 200 Hz) and ``policy_node`` (``step_period_s``
   0.01, i.e. 100 Hz) in their own processes; ``--episodes`` closed-loop episodes queued via
   ``~/start_episode``; the achieved rate is the number of ``winch_commands`` inside the
   episodes over their duration (from the Episode stamps), and the command period's
   median and p99 from the command stamps.

Prints markdown tables. Run: .venv/bin/python bench/bench_policy.py [--policy e2_stage1_direct]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from tentacle_policy.artifact import PolicyArtifact

ROOT = Path(__file__).resolve().parents[1]
NS = "/tentacle"


def latency(policy: str, steps: int) -> list[tuple[str, float, float]]:
    a = PolicyArtifact.load(policy, threads=1)
    rng = np.random.default_rng(0)
    n, m = a.design.num_joints, a.design.num_winches
    states = [{"joint_angles": rng.uniform(-1, 1, n), "winch_angles": rng.uniform(-3, 3, m),
               "end_effector": rng.uniform(-0.3, 0.3, 2), "goal": rng.uniform(-0.3, 0.3, 2)} for _ in range(steps)]
    rows = []
    for label, fn in (("observe (baseline)", lambda s: a.observe(s)), ("observe + act", lambda s: a.act(a.observe(s)))):
        times = np.empty(steps)
        for i, s in enumerate(states):
            t = time.perf_counter()
            fn(s)
            times[i] = time.perf_counter() - t
        rows.append((label, float(np.median(times)) * 1e6, float(np.percentile(times, 99)) * 1e6))
    return rows


def step_rate(policy: str, episodes: int) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from tentacle_interfaces.msg import Episode
    from tentacle_interfaces.srv import StartEpisode

    from tentacle_interfaces import contract

    a = PolicyArtifact.load(policy)
    design = ROOT / a.meta["design"]["file"]
    env = {**os.environ, "ROS_DOMAIN_ID": str(150 + os.getpid() % 80), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    os.environ.update(env)
    ros2 = str(Path(sys.prefix) / "bin" / "ros2")
    logs = tempfile.mkdtemp(prefix="bench_policy_")
    procs = [subprocess.Popen([ros2, "run", pkg, exe, "--ros-args", "-r", f"__ns:={NS}", *args],
                              stdout=open(f"{logs}/{exe}.log", "wb"), stderr=subprocess.STDOUT, env=env, cwd=ROOT)
             for pkg, exe, args in (("tentacle_sim", "sim_node", ["-p", f"design_file:={design}",
                                                                       "-p", "publish_rate:=200.0"]),
                                    ("tentacle_policy", "policy_node", ["-p", f"policy:={policy}",
                                                                        "-p", "step_period_s:=0.01"]))]
    rclpy.init()
    node = rclpy.create_node("bench_policy")
    lock, commands, events = threading.Lock(), [], []

    def keep(into):
        def f(msg):
            with lock:
                into.append(msg)
        return f
    node.create_subscription(JointState, f"{NS}/winch_commands", keep(commands), contract.qos_profile("winch_commands"))
    node.create_subscription(Episode, f"{NS}/episode", keep(events), contract.qos_profile("episode"))
    client = node.create_client(StartEpisode, f"{NS}/policy_node/start_episode")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    threading.Thread(target=ex.spin, daemon=True).start()
    try:
        deadline = time.monotonic() + 60
        while True:
            if time.monotonic() > deadline:
                raise RuntimeError(f"the policy node did not accept episodes; logs in {logs}")
            if client.service_is_ready():
                fut = client.call_async(StartEpisode.Request(closed_loop=True, repetitions=episodes))
                while not fut.done():
                    time.sleep(0.01)
                if fut.result().success:
                    break
            time.sleep(0.2)  # refused until the design has arrived
        while True:
            with lock:
                ends = [e for e in events if e.event == 1]
            if len(ends) >= episodes:
                break
            if time.monotonic() > deadline + 120:
                raise RuntimeError(f"episodes did not end; logs in {logs}")
            time.sleep(0.05)
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        for p in procs:
            p.terminate()
        for p in procs:
            p.wait(10)
    t = lambda s: s.sec + 1e-9 * s.nanosec  # noqa: E731
    with lock:
        spans = [(t(s.stamp), t(e.stamp)) for s in events if s.event == 0 for e in events
                 if e.event == 1 and e.id == s.id]
        stamps = np.array(sorted(t(c.header.stamp) for c in commands
                                 if any(a0 <= t(c.header.stamp) <= b0 for a0, b0 in spans)))
    duration = sum(b - a for a, b in spans)
    periods = np.diff(stamps)
    periods = periods[periods < 0.5]  # not the gap between episodes
    return {"commands": len(stamps), "duration_s": duration, "rate_hz": len(stamps) / duration,
            "period_median_ms": float(np.median(periods)) * 1e3, "period_p99_ms": float(np.percentile(periods, 99)) * 1e3}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default="e2_stage1_direct")
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--episodes", type=int, default=10)
    args = ap.parse_args(argv)
    print(f"## Inference latency per step ({args.policy}, 1 torch thread, {args.steps} steps)\n")
    print("| what | median µs | p99 µs |\n|---|---:|---:|")
    for label, med, p99 in latency(args.policy, args.steps):
        print(f"| {label} | {med:.1f} | {p99:.1f} |")
    r = step_rate(args.policy, args.episodes)
    print(f"\n## Step rate against sim_node, step_period_s 0.01 (target 100 Hz), {args.episodes} closed-loop episodes\n")
    print("| commands | episode time s | achieved Hz | period median ms | period p99 ms |\n|---:|---:|---:|---:|---:|")
    print(f"| {r['commands']} | {r['duration_s']:.2f} | {r['rate_hz']:.1f} | {r['period_median_ms']:.2f} | "
          f"{r['period_p99_ms']:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

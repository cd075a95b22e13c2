"""Benchmark: the emulated rig's experiment beside 0, 1 and 2 CPU-bound processes.

For each load, ``tentacle-experiment --graph emulated --episodes N`` runs ``--runs`` times
with that many ``while True: pass`` processes beside it (on this 2-core machine, 1 busy
process leaves one core for the whole graph, 2 leave none). Measured per load:

* runs that exited 0, and complete episodes of those asked (every run asks 2 N);
* aborted episodes and re-runs (from the experiment's progress lines);
* the driver's reads and missed reads per 1,000 (``reads`` / ``missed_reads`` of its
  per-servo ``/diagnostics`` values, heard by this process in the run's ROS domain; a
  missed read is one status packet that did not come, before the driver's retry), and
  ``There is no status packet!`` / ``not answering`` lines in the nodes' logs;
* camera -> command latency, p50 and p99: for each closed-loop command in the bag, its
  stamp minus the capture stamp of the newest joint_states sample before it (the frame
  the policy acted on: detection, the estimator, DDS and the policy's step included).

Usage: .venv/bin/python bench/bench_rig_under_load.py [--busy 0,1,2] [--episodes 5] [--runs 1]
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
BUSY = "while True: pass"


class DiagnosticsListener:
    """The driver's per-servo counters from /diagnostics, in the experiment's ROS domain."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor

        from tentacle_interfaces import contract

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("bench_rig_under_load", context=self.ctx)
        self.latest: dict[tuple, dict] = {}  # (driver pid-less name, servo) -> values
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on, contract.qos_profile("/diagnostics"))
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def _on(self, msg):
        for s in msg.status:
            values = {v.key: v.value for v in s.values}
            if "missed_reads" in values:
                self.latest[s.name] = values

    def counts(self) -> tuple[int, int]:
        reads = sum(int(v.get("reads", 0)) for v in self.latest.values())
        return reads, sum(int(v.get("missed_reads", 0)) for v in self.latest.values())

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()


def latencies(bag: Path, out: Path) -> np.ndarray:
    """Camera -> command latency (s) of every closed-loop command of a bag."""
    from tentacle_policy.analysis import pair_episodes
    from tentacle_policy.bag_reader import read_bag

    data = read_bag(bag, out)
    t_j, t_c = data.joints.t, data.commands.t
    found = []
    for ep in pair_episodes(data):
        if ep.mode != "closed" or not ep.ended:
            continue
        for t in t_c[(t_c > ep.t_start) & (t_c <= ep.t_end)]:
            i = np.searchsorted(t_j, t, side="right") - 1
            if i >= 0:
                found.append(t - t_j[i])
    return np.asarray(found)


def one_run(busy: int, episodes: int, seed: int, work: Path, domain: int) -> dict:
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    hogs = [subprocess.Popen([sys.executable, "-c", BUSY]) for _ in range(busy)]
    listener = DiagnosticsListener()
    t0 = time.monotonic()
    try:
        proc = subprocess.run([str(Path(sys.prefix) / "bin" / "tentacle-experiment"), "--graph", "emulated",
                               "--episodes", str(episodes), "--seed", str(seed), "--verbose",
                               "--out", str(work / "run"), "--bags", str(work / "bags")],
                              capture_output=True, text=True, cwd=REPO, env=env, timeout=3600)
    finally:
        wall = time.monotonic() - t0
        for h in hogs:
            h.terminate()
            h.wait()
        reads, missed = listener.counts()
        listener.close()
    log = proc.stdout + proc.stderr
    ends = re.findall(r"^experiment: (open|closed) episode \d+(?: \(re-run\))?: (\w+)", log, re.M)
    bag = re.search(r"; bag (\S+); wrote", log)
    lat = latencies(Path(bag.group(1)), work / "analysis") if bag else np.zeros(0)
    return {"code": proc.returncode, "complete": sum(o != "aborted" for _, o in ends), "asked": 2 * episodes,
            "aborted": sum(o == "aborted" for _, o in ends), "reruns": log.count("experiment: re-running "),
            "reads": reads, "missed": missed, "no_status": log.count("There is no status packet!"),
            "not_answering": log.count("not answering"), "latency": lat, "wall": wall}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--busy", default="0,1,2", help="CPU-bound processes beside the rig, comma-separated")
    ap.add_argument("--episodes", type=int, default=5, help="episodes per mode and run (default 5)")
    ap.add_argument("--runs", type=int, default=1, help="runs per load (default 1; the issue's target: 3)")
    args = ap.parse_args(argv)
    rows = []
    for busy in (int(b) for b in args.busy.split(",")):
        results = []
        for r in range(args.runs):
            with tempfile.TemporaryDirectory(prefix="bench_rig_") as tmp:
                results.append(one_run(busy, args.episodes, r, Path(tmp), 150 + 3 * busy + r))
            res = results[-1]
            print(f"busy {busy}, run {r + 1}: exit {res['code']}, {res['complete']}/{res['asked']} complete, "
                  f"{res['aborted']} aborted, {res['reruns']} re-runs, {res['wall']:.0f} s", flush=True)
        lat = np.concatenate([r["latency"] for r in results])
        reads, missed = sum(r["reads"] for r in results), sum(r["missed"] for r in results)
        rows.append([busy, f"{sum(r['code'] == 0 for r in results)}/{len(results)}",
                     f"{sum(r['complete'] for r in results)}/{sum(r['asked'] for r in results)}",
                     sum(r["aborted"] for r in results), sum(r["reruns"] for r in results), reads,
                     f"{1000 * missed / reads:.2f}" if reads else "n/a",
                     sum(r["no_status"] for r in results), sum(r["not_answering"] for r in results),
                     f"{np.percentile(lat, 50) * 1e3:.0f}" if len(lat) else "n/a",
                     f"{np.percentile(lat, 99) * 1e3:.0f}" if len(lat) else "n/a",
                     f"{np.mean([r['wall'] for r in results]):.0f}"])
    header = ["busy", "runs exit 0", "complete/asked", "aborted", "re-runs", "reads", "missed/1000",
              "'no status packet'", "'not answering'", "cam->cmd p50 ms", "p99 ms", "wall s/run"]
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows)]
    print()
    for line in [header, *rows]:
        print("  ".join(str(x).rjust(w) for x, w in zip(line, widths)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

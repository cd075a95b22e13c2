"""Recorder loss and CPU use: 5 contract topics at 1 kHz each, recorded to MCAP.

A publisher process (this file with --publisher) publishes winch_commands, winch_states,
joint_states (sensor_msgs/JointState, 3 joints or 2 winches), end_effector
(PointStamped) and markers (a MarkerArray of 3 markers, about 0.6 kB) at --rate Hz each
on an absolute schedule, under /tentacle with the contract QoS; `ros2 run tentacle_policy
recorder` records them in another process. After the run the publisher waits until the
recorder has acknowledged every message (reliable QoS), the recorder is stopped with
SIGINT, and the bag is read back with the mcap reader.

Prints a markdown table: per topic messages sent, recorded, lost; the recorder's CPU
use (user + sys from /proc/<pid>/stat over the publishing window, in CPU-seconds per
second of wall time: 1.0 = one core), its peak queue, the file size and bytes per
message. Run: .venv/bin/python bench/bench_recorder.py [--seconds 60] [--rate 1000]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOPICS = ("winch_commands", "winch_states", "joint_states", "end_effector", "markers")


def publisher(seconds: float, rate: float) -> None:
    """The publishing process: prints START, then END with the counts as JSON."""
    import rclpy
    from geometry_msgs.msg import Point, PointStamped
    from sensor_msgs.msg import JointState
    from visualization_msgs.msg import Marker, MarkerArray

    from tentacle_interfaces import contract
    from tentacle_model.frames import BASE_FRAME
    from tentacle_model.names import joint_names, winch_names

    rclpy.init()
    node = rclpy.create_node("bench_publisher", namespace=contract.NAMESPACE)
    types = {"winch_commands": JointState, "winch_states": JointState, "joint_states": JointState,
             "end_effector": PointStamped, "markers": MarkerArray}
    pubs = {t: node.create_publisher(types[t], t, contract.qos_profile(t)) for t in TOPICS}
    deadline = time.monotonic() + 30
    while not all(p.get_subscription_count() for p in pubs.values()):
        if time.monotonic() > deadline:
            sys.exit("publisher: the recorder did not subscribe within 30 s")
        time.sleep(0.01)

    winches = JointState(name=winch_names(2), position=[0.0, 0.0], velocity=[0.0, 0.0],
                         effort=[0.0, 0.0])
    joints = JointState(name=joint_names(3), position=[0.0, 0.0, 0.0])
    tip = PointStamped()
    markers = MarkerArray(markers=[
        Marker(ns="chain", id=0, type=Marker.LINE_STRIP, points=[Point(x=0.12 * i) for i in range(4)]),
        Marker(ns="tendons", id=1, type=Marker.LINE_LIST, points=[Point(x=0.06 * i) for i in range(8)]),
        Marker(ns="goal", id=2, type=Marker.SPHERE)])
    for msg in (winches, joints, tip, *markers.markers):
        msg.header.frame_id = BASE_FRAME
    sent = dict.fromkeys(TOPICS, 0)
    period = 1.0 / rate
    print("MATCHED", flush=True)
    if sys.stdin.readline().strip() != "GO":  # the recorder's side has matched us too
        sys.exit("publisher: no GO")
    print("START", flush=True)
    start = time.monotonic()
    ticks = int(seconds * rate)
    for k in range(ticks):
        delay = start + k * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        stamp = node.get_clock().now().to_msg()
        angle = math.sin(k * period)
        winches.position = [angle, -angle]
        joints.position = [angle / 3] * 3
        tip.point.x, tip.point.y = 0.36 * math.cos(angle), 0.36 * math.sin(angle)
        for msg in (winches, joints, tip, *markers.markers):
            msg.header.stamp = stamp
        for topic, msg in (("winch_commands", winches), ("winch_states", winches),
                           ("joint_states", joints), ("end_effector", tip), ("markers", markers)):
            pubs[topic].publish(msg)
            sent[topic] += 1
    elapsed = time.monotonic() - start
    acked = all(p.wait_for_all_acked(rclpy.duration.Duration(seconds=30)) for p in pubs.values())
    print("END " + json.dumps({"sent": sent, "elapsed": elapsed, "acked": acked}), flush=True)
    node.destroy_node()
    rclpy.shutdown()


def cpu_seconds(pid: int) -> float:
    """user + sys CPU time of a process, s (from /proc/<pid>/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="publishing time, s (default 60)")
    parser.add_argument("--rate", type=float, default=1000.0, help="messages per second per topic")
    parser.add_argument("--publisher", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.publisher:
        return publisher(args.seconds, args.rate)

    sys.path.insert(0, str(ROOT))
    from conftest import NodeProcess  # the shared launcher (own ROS_DOMAIN_ID, localhost only)
    from mcap.reader import make_reader

    out = Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    recorder = NodeProcess("tentacle_policy", "recorder",
                           ["--ros-args", "-r", "__ns:=/tentacle", "-p", f"output_dir:={out}",
                            "-p", "bag_name:=bench", "-p", f"topics:=[{','.join(TOPICS)}]"],
                           out / "recorder.log")
    pub = subprocess.Popen([sys.executable, __file__, "--publisher", "--seconds", str(args.seconds),
                            "--rate", str(args.rate)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                           text=True, cwd=ROOT)
    try:
        if pub.stdout.readline().strip() != "MATCHED":
            sys.exit(f"publisher failed; recorder log:\n{recorder.output()}")
        # Discovery is asymmetric: wait until the recorder reports each publisher matched.
        deadline = time.monotonic() + 30
        while recorder.output().count("1 publisher(s) matched") < len(TOPICS):
            if time.monotonic() > deadline:
                sys.exit(f"recorder did not match the publisher in 30 s:\n{recorder.output()}")
            time.sleep(0.01)
        pub.stdin.write("GO\n")
        pub.stdin.flush()
        line = pub.stdout.readline()
        if line.strip() != "START":
            sys.exit(f"publisher failed: {line!r}; recorder log:\n{recorder.output()}")
        cpu0, wall0 = cpu_seconds(recorder.proc.pid), time.monotonic()
        line = pub.stdout.readline()
        cpu1, wall1 = cpu_seconds(recorder.proc.pid), time.monotonic()
        if not line.startswith("END "):
            sys.exit(f"publisher failed: {line!r}")
        result = json.loads(line[4:])
    finally:
        pub.wait(60)
        code = recorder.stop(signal.SIGINT, timeout=60)
    bag = out / "bench" / "bench_0.mcap"  # the bag directory's MCAP file
    with open(bag, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        counts = {summary.channels[c].topic.rsplit("/", 1)[1]: n
                  for c, n in summary.statistics.channel_message_counts.items()}
        peak = next(m.metadata["peak_queue_bytes"] for m in reader.iter_metadata() if m.name == "recorder")
    sent, total_sent = result["sent"], sum(result["sent"].values())
    total_recorded = sum(counts.get(t, 0) for t in TOPICS)
    size = bag.stat().st_size
    print(f"Recorder benchmark: {len(TOPICS)} topics x {args.rate:g} Hz for {args.seconds:g} s "
          f"(publisher took {result['elapsed']:.2f} s; every message acknowledged: {result['acked']}; "
          f"recorder exit code {code})\n")
    print("| topic | sent | recorded | lost |\n|---|---|---|---|")
    for t in TOPICS:
        print(f"| {t} | {sent[t]} | {counts.get(t, 0)} | {sent[t] - counts.get(t, 0)} |")
    print(f"| **all** | {total_sent} | {total_recorded} | {total_sent - total_recorded} |\n")
    print("| recorder CPU (core-s per s) | peak writer queue | file size | bytes per message |\n|---|---|---|---|")
    print(f"| {(cpu1 - cpu0) / (wall1 - wall0):.2f} | {int(peak) / 1024:.0f} KiB | "
          f"{size / 2**20:.1f} MiB | {size / max(total_recorded, 1):.0f} |")
    for p in out.iterdir():
        p.unlink()
    out.rmdir()


if __name__ == "__main__":
    main()

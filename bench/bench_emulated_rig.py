"""One emulated-rig episode: where its wall time goes, and the closed loop's camera → command latency.

Runs ``tentacle-experiment --graph emulated`` (every real node: bus emulator with the
physical chain, Dynamixel driver over the pty, renderer, AprilTag estimator, policy node,
recorder) for ``--episodes`` open + closed episodes, then reads the bag back (rosbags) and
reports, per mode:

* episode wall time (Episode START → END) and homing (previous END → START);
* per control step: servo motion (command stamp → first winch_states within 0.02 rad of the
  command, or the winch still: a stall) and settle wait (arrival → next command), mean s;
* camera → command latency of the closed loop: for each command, its stamp minus the capture
  stamp of the newest joint_states the recorder had received before it (the frame the policy
  saw): median and p99, ms. It holds rendering, detection + estimation, DDS and the policy's
  wait for its timer.

and, in this process for comparison, the per-frame cost of rendering (Renderer.render) and
of detection + estimation (JointEstimator.estimate) at the rig's 640x480 (median ms).

Prints markdown tables. Run: .venv/bin/python bench/bench_emulated_rig.py [--episodes 2]
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def read(bag: Path):
    from rosbags.highlevel import AnyReader

    topics: dict[str, list] = {}
    with AnyReader([bag]) as reader:
        for conn, log_time, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            topics.setdefault(conn.topic.rsplit("/", 1)[-1], []).append((log_time * 1e-9, msg))
    return topics


def stamp(msg) -> float:
    s = msg.header.stamp if hasattr(msg, "header") else msg.stamp
    return s.sec + 1e-9 * s.nanosec


def analyse(topics: dict) -> dict:
    events = [m for _, m in topics["episode"]]
    commands = [(stamp(m), np.array(m.position)) for _, m in topics["winch_commands"]]
    # the driver publishes the servos that answered in a cycle: keep the full readings
    m_winches = len(commands[0][1])
    winches = [(stamp(m), np.array(m.position)) for _, m in topics["winch_states"] if len(m.position) == m_winches]
    w_t = np.array([t for t, _ in winches])
    w_v = np.array([v for _, v in winches])
    joints_log = np.array([lt for lt, _ in topics["joint_states"]])
    joints_stamp = np.array([stamp(m) for _, m in topics["joint_states"]])
    out = {}
    last_end = None
    for start in [e for e in events if e.event == 0]:
        end = next(e for e in events if e.event == 1 and e.id == start.id)
        t0, t1 = stamp(start), stamp(end)
        mode = "closed" if start.closed_loop else "open"
        row = out.setdefault(mode, {"episode_s": [], "homing_s": [], "motion_s": [], "settle_s": [], "latency_ms": []})
        row["episode_s"].append(t1 - t0)
        if last_end is not None:
            row["homing_s"].append(t0 - last_end)
        last_end = t1
        steps = [(t, c) for t, c in commands if t0 <= t <= t1]
        for k, (t, c) in enumerate(steps):
            t_next = steps[k + 1][0] if k + 1 < len(steps) else t1
            sel = (w_t > t) & (w_t <= t_next)
            if not sel.any():
                continue
            v, tt = w_v[sel], w_t[sel]
            arrived = np.all(np.abs(v - c) <= 0.02, axis=1)
            still = np.r_[False, np.all(np.abs(np.diff(v, axis=0)) < 1e-4, axis=1)]
            idx = np.flatnonzero(arrived | still)
            t_arr = tt[idx[0]] if len(idx) else t_next
            row["motion_s"].append(t_arr - t)
            row["settle_s"].append(t_next - t_arr)
            if mode == "closed":
                seen = np.flatnonzero(joints_log <= t)
                if len(seen):
                    row["latency_ms"].append((t - joints_stamp[seen[-1]]) * 1e3)
    return out


def frame_costs(frames: int = 50) -> tuple[float, float]:
    from tentacle_vision.estimator import estimator_from_files
    from tentacle_sim.renderer import Renderer, scene_from_files

    from tentacle_model.paths import DEFAULT_CAMERA_INFO, DEFAULT_DESIGN, DEFAULT_TAG_CALIBRATION, DEFAULT_TAGS

    design = ROOT / DEFAULT_DESIGN
    scene = scene_from_files(ROOT / DEFAULT_CAMERA_INFO, ROOT / DEFAULT_TAGS, design)
    renderer = Renderer(scene)
    est = estimator_from_files(scene.camera, ROOT / DEFAULT_TAGS, ROOT / DEFAULT_TAG_CALIBRATION, design)
    rng = np.random.default_rng(0)
    r_t, e_t = [], []
    for i in range(frames):
        angles = rng.uniform(-0.5, 0.5, 3)
        t = time.perf_counter()
        frame = renderer.render(angles, seed=i)
        r_t.append(time.perf_counter() - t)
        t = time.perf_counter()
        est.estimate(frame)
        e_t.append(time.perf_counter() - t)
    return float(np.median(r_t)) * 1e3, float(np.median(e_t)) * 1e3


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--policy", default="e2_stage1_rig")
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="bench_emulated_"))
    t = time.monotonic()
    proc = subprocess.run([str(Path(sys.prefix) / "bin" / "tentacle-experiment"), "--graph", "emulated",
                           "--policy", args.policy, "--episodes", str(args.episodes), "--out", str(tmp / "run"),
                           "--bags", str(tmp / "bags")], cwd=ROOT, capture_output=True, text=True)
    wall = time.monotonic() - t
    if proc.returncode != 0:
        print(proc.stdout[-3000:], proc.stderr[-3000:])
        return 1
    stats = analyse(read(next((tmp / "bags").glob("*/metadata.yaml")).parent))  # the bag directory
    print(f"## Emulated rig, {args.policy}, {args.episodes} + {args.episodes} episodes "
          f"(experiment command {wall:.0f} s wall incl. set-up, analysis)\n")
    print("| mode | episode s | homing s | steps | servo motion s/step | settle wait s/step |"
          "\n|---|---:|---:|---:|---:|---:|")
    for mode, r in stats.items():
        print(f"| {mode} | {np.mean(r['episode_s']):.2f} | {np.mean(r['homing_s']) if r['homing_s'] else float('nan'):.2f}"
              f" | {len(r['motion_s'])} | {np.mean(r['motion_s']):.3f} | {np.mean(r['settle_s']):.3f} |")
    lat = np.array(stats.get("closed", {}).get("latency_ms", []))
    render_ms, estimate_ms = frame_costs()
    print("\n| closed-loop camera → command latency, median ms | p99 ms | n | render ms/frame | detect + estimate ms/frame |"
          "\n|---:|---:|---:|---:|---:|")
    print(f"| {np.median(lat):.1f} | {np.percentile(lat, 99):.1f} | {len(lat)} | {render_ms:.1f} | {estimate_ms:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Camera joint estimator accuracy and speed on rendered 640x480 frames.

Frames of the default emulated rig (tentacle_sim.renderer: camera 0.6 m above the
table, fx 600 px, 30 mm AprilTag 36h11 tags, lighting gradient, blur 0.6 px, noise 2
grey levels), at joint angles drawn uniformly within the joint limits (±π/2) among those
where every tag is in the frame; estimated with the shipped calibration
(config/vision/tag_calibration.yaml). Prints one markdown table: per method, the
joint-angle error (median, p95, max, rad), end-effector error (median, p95, mm), frames
rejected, and frames per second on one core (cv2.setNumThreads(1), detection + estimation,
rendering excluded). Methods:

* plane + edges (the node's): corners by ArUco CORNER_REFINE_SUBPIX then edge-line fit,
  yaw by back-projection onto the calibrated table plane and a square fit;
* plane + SUBPIX only: the same without the edge-line fit;
* IPPE yaw + edges: each tag's yaw from its own solvePnP (SOLVEPNP_IPPE_SQUARE) pose,
  relative to the table plane's frame, instead of the plane fit.

Run: .venv/bin/python bench/bench_vision.py [--frames 300]
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

from tentacle_model import TendonDesign, end_effector
from tentacle_model.paths import DEFAULT_DESIGN, DEFAULT_TAG_CALIBRATION, DEFAULT_TAGS
from tentacle_vision import geometry as g
from tentacle_vision.estimator import JointEstimator
from tentacle_vision.layout import TagCalibration, TagLayout
from tentacle_sim.renderer import Renderer, Scene, default_camera

ROOT = Path(__file__).resolve().parents[1]


def ippe_angles(est: JointEstimator, corners: dict) -> np.ndarray | None:
    """Joint angles from each tag's own IPPE_SQUARE pose (yaw about the plane normal)."""
    lay, cal, cam = est.layout, est.calibration, est.camera
    if any(i not in corners for i in lay.ids):
        return None
    plane_rot = cal.camera_from_plane[:3, :3]
    yaws = []
    for i in lay.ids:
        rot = g.tag_pose_pnp(corners[i], lay.tag_size, cam.camera_matrix, cam.distortion)[:3, :3]
        r = plane_rot.T @ rot
        yaws.append(np.arctan2(r[1, 0], r[0, 0]))
    yaws[0] += cal.base_in_base_tag[2]
    return g.wrap(np.diff(yaws) - cal.joint_offsets)


def main(argv=None):
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=300)
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    design = TendonDesign.from_yaml(ROOT / DEFAULT_DESIGN)
    layout = TagLayout.from_yaml(ROOT / DEFAULT_TAGS)
    cal = TagCalibration.from_yaml(ROOT / DEFAULT_TAG_CALIBRATION)
    scene = Scene(default_camera(), layout, np.asarray(design.link_lengths))
    renderer = Renderer(scene)
    rng = np.random.default_rng(2024)
    configs = []
    while len(configs) < args.frames:
        theta = rng.uniform(-np.pi / 2, np.pi / 2, 3)
        if renderer.visible(theta):
            configs.append(theta)
    t0 = time.perf_counter()
    frames = [renderer.render(theta, seed=k) for k, theta in enumerate(configs)]
    render_fps = len(frames) / (time.perf_counter() - t0)

    def make(edge):
        est = JointEstimator(scene.camera, layout, cal, design.link_lengths, design.joint_limits)
        est.detector.edge_refinement = edge
        return est

    rows = []
    for name, est, mode in (("plane + edges (node)", make(True), "plane"), ("plane + SUBPIX only", make(False), "plane"),
                            ("IPPE yaw + edges", make(True), "ippe")):
        errs, ee, rejected, times = [], [], 0, []
        for theta, frame in zip(configs, frames):
            est.reset()
            t = time.perf_counter()
            out = est.estimate(frame)
            times.append(time.perf_counter() - t)
            if mode == "ippe":
                angles = ippe_angles(est, out.corners)
                if angles is None:
                    rejected += 1
                    continue
                errs.append(np.abs(angles - theta))
                continue
            if not out.ok:
                rejected += 1
                continue
            errs.append(np.abs(out.joint_angles - theta))
            ee.append(np.linalg.norm(out.end_effector - end_effector(theta, design.link_lengths)))
        e = np.concatenate(errs)
        ee_txt = f"{np.median(ee) * 1e3:.3f} / {np.percentile(ee, 95) * 1e3:.3f}" if ee else "-"
        fps = f"{1 / np.median(times):.0f}" if mode == "plane" else "-"
        rows.append(f"| {name} | {np.median(e):.5f} | {np.percentile(e, 95):.5f} | {e.max():.4f} | {ee_txt} | "
                    f"{rejected}/{len(configs)} | {fps} |")
    print(f"{len(configs)} rendered 640x480 frames (render: {render_fps:.0f} frames/s), one core\n")
    print("| method | joint error median (rad) | p95 (rad) | max (rad) | end effector median / p95 (mm) | rejected "
          "| frames/s |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    print("\nTargets: median ≤ 0.005 rad, p95 ≤ 0.02 rad, ≥ 30 frames/s.")


if __name__ == "__main__":
    main()

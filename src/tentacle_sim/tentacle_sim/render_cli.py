"""tentacle-vision-render: frames of the chain as the overhead camera sees them.

  tentacle-vision-render chain --angles 0 0 0 --output straight.png
  tentacle-vision-render chain --trajectory traj.csv --output frames/   (one PNG a row)
  tentacle-vision-render chain --trajectory traj.csv --output clip.avi  (MJPG video)
  tentacle-vision-render board --output board.png   (the ChArUco board to print)
  tentacle-vision-render board-views --output views/ --count 12   (synthetic calibration views)

The scene comes from --camera (camera_info YAML), --tags and --design, seen from
--height m above the table point (--camera-x, --camera-y) with --tilt-x/--tilt-y rad.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from tentacle_model.paths import (DEFAULT_BOARD, DEFAULT_CAMERA_INFO, DEFAULT_DESIGN, DEFAULT_TAGS, DESIGNS, VISION,
                                  resolve_inputs)

from tentacle_vision.calibration import BoardSpec
from tentacle_vision.camera import CameraModel
from .renderer import Renderer, render_charuco, scene_from_files
from .trajectory import load_trajectory


def board_views(spec: BoardSpec, camera: CameraModel, count: int, seed: int = 0):
    """(frames, camera_from_board poses) of random views that keep the board in the frame."""
    from tentacle_vision.geometry import rigid, rot_x, rot_y, rot_z

    rng = np.random.default_rng(seed)
    board = spec.board()
    w, h = spec.squares_x * spec.square_length, spec.squares_y * spec.square_length
    frames, poses = [], []
    while len(frames) < count:
        rot = rot_x(rng.uniform(-0.5, 0.5)) @ rot_y(rng.uniform(-0.5, 0.5)) @ rot_z(rng.uniform(-0.3, 0.3))
        centre = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.15, 0.15), rng.uniform(0.35, 0.55)])  # cover the frame
        pose = rigid(rot, centre - rot @ np.array([w / 2, h / 2, 0]))
        corners = np.array([[0, 0, 0], [w, 0, 0], [w, h, 0], [0, h, 0]], float) @ pose[:3, :3].T + pose[:3, 3]
        uv = corners[:, :2] / corners[:, 2:] * camera.fx + camera.camera_matrix[:2, 2]
        if np.any(uv < 10) or np.any(uv[:, 0] > camera.width - 10) or np.any(uv[:, 1] > camera.height - 10):
            continue
        frames.append(render_charuco(board, camera, pose, seed=int(rng.integers(1 << 30))))
        poses.append(pose)
    return frames, poses


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="tentacle-vision-render", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    c = sub.add_parser("chain")
    c.add_argument("--angles", type=float, nargs="+", help="joint angles θ_J, rad")
    c.add_argument("--trajectory", help="CSV t,joint_1,...")
    c.add_argument("--output", required=True, help=".png/.jpg file, a folder, or .avi video")
    c.add_argument("--camera", default=DEFAULT_CAMERA_INFO)
    c.add_argument("--tags", default=DEFAULT_TAGS)
    c.add_argument("--design", default=DEFAULT_DESIGN)
    c.add_argument("--height", type=float, default=0.6)
    c.add_argument("--camera-x", type=float, default=0.17)
    c.add_argument("--camera-y", type=float, default=0.0)
    c.add_argument("--tilt-x", type=float, default=0.0)
    c.add_argument("--tilt-y", type=float, default=0.0)
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--fps", type=float, default=30.0, help="frame rate of a video output")
    b = sub.add_parser("board")
    b.add_argument("--board", default=DEFAULT_BOARD)
    b.add_argument("--output", required=True)
    b.add_argument("--px-per-square", type=int, default=200)
    v = sub.add_parser("board-views")
    v.add_argument("--board", default=DEFAULT_BOARD)
    v.add_argument("--camera", default=DEFAULT_CAMERA_INFO)
    v.add_argument("--output", required=True, help="folder")
    v.add_argument("--count", type=int, default=12)
    v.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    try:
        # shipped inputs found from any directory (tentacle_model.paths)
        resolve_inputs(vars(args), {"board": VISION, "camera": VISION, "tags": VISION, "design": DESIGNS}, "--{}")
        if args.command == "board":
            spec = BoardSpec.from_yaml(args.board)
            img = spec.board().generateImage((spec.squares_x * args.px_per_square, spec.squares_y * args.px_per_square),
                                             marginSize=args.px_per_square // 2)
            cv2.imwrite(args.output, img)
            print(f"wrote {args.output}: print so a square is {spec.square_length * 1e3:.1f} mm")
            return 0
        if args.command == "board-views":
            out = Path(args.output)
            out.mkdir(parents=True, exist_ok=True)
            frames, _ = board_views(BoardSpec.from_yaml(args.board), CameraModel.from_yaml(args.camera),
                                    args.count, args.seed)
            for k, f in enumerate(frames):
                cv2.imwrite(str(out / f"board_{k:03d}.png"), f)
            print(f"wrote {len(frames)} views to {out}")
            return 0
        scene = scene_from_files(args.camera, args.tags, args.design, camera_height=args.height,
                                 camera_xy=(args.camera_x, args.camera_y), camera_tilt=(args.tilt_x, args.tilt_y))
        if (args.angles is None) == (args.trajectory is None):
            raise ValueError("chain: give exactly one of --angles and --trajectory")
        angles = np.array([args.angles]) if args.angles else load_trajectory(args.trajectory, len(scene.link_lengths))[1]
        if angles.shape[1] != len(scene.link_lengths):
            raise ValueError(f"--angles: the design has {len(scene.link_lengths)} joints, got {angles.shape[1]}")
        renderer = Renderer(scene)
        frames = (renderer.render(a, seed=args.seed + k) for k, a in enumerate(angles))
        out = Path(args.output)
        if out.suffix.lower() == ".avi":
            writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"MJPG"), args.fps, scene.camera.size)
            if not writer.isOpened():
                raise OSError(f"--output: cannot open a video writer for {out}")
            for f in frames:
                writer.write(f)
            writer.release()
        elif out.suffix:
            if len(angles) != 1:
                raise ValueError("--output: a single image file takes one configuration; give a folder")
            cv2.imwrite(str(out), next(frames))
        else:
            out.mkdir(parents=True, exist_ok=True)
            for k, f in enumerate(frames):
                cv2.imwrite(str(out / f"frame_{k:05d}.png"), f)
        print(f"wrote {len(angles)} frame(s) to {out}")
    except (ValueError, OSError) as exc:
        print(f"tentacle-vision-render: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""tentacle-vision-calibrate: capture calibration frames, write the vision calibration files.

  tentacle-vision-calibrate capture --out DIR [--count N] [--interval S] [--timeout S]
      [--source device|topic|video] [--device /dev/v4l/by-id/...|INDEX] [--width W --height H]
      [--pixel-format MJPG] [--fps F] [--topic /tentacle/image_raw] [--path FILE]
      N PNG frames (default 20), at least S s apart (default 0.5), from the camera (default
      device 0), an Image topic or a video file, as DIR/frame_0000.png ...

  tentacle-vision-calibrate intrinsics --images 'captures/board_*.png' \
      [--board config/vision/charuco_board.yaml] [--output OUT]
      camera intrinsics (K, plumb_bob distortion) from views of a ChArUco board, as a ROS
      camera_info YAML (default OUT: $TENTAMORPH_HOME/vision/camera_info.yaml).
  tentacle-vision-calibrate tags --image straight_*.png [--camera CAMERA_INFO]
      [--tags config/vision/tags.yaml] [--design config/designs/paper_initial.yaml]
      [--output OUT]
      table plane, base frame, joint offsets and link frames from frames of the chain
      held straight and still (all joint angles 0) (default OUT:
      $TENTAMORPH_HOME/vision/tag_calibration.yaml; default CAMERA_INFO: the intrinsics'
      $TENTAMORPH_HOME/vision/camera_info.yaml where it exists, else the shipped emulated one,
      and then the tag calibration is marked emulated too).

Input files: a relative path is taken from the working directory, then from the share
directory that ships it (tentacle_model.paths.resolve_input). Outputs never go into a share
directory: $TENTAMORPH_HOME defaults to ${ROS_HOME:-~/.ros}/tentamorph; use a written file
with the estimator's camera_info_file / calibration_file parameters.
"""
from __future__ import annotations

import argparse
import glob
import sys
from pathlib import Path

import cv2

from tentacle_model import TendonDesign
from tentacle_model.paths import (CAMERA_INFO_FILE, DEFAULT_BOARD, DEFAULT_CAMERA_INFO, DEFAULT_DESIGN, DEFAULT_TAGS,
                                  DESIGNS, TAG_CALIBRATION_FILE, VISION, resolve_inputs, user_output_dir)

from . import capture
from .calibration import BoardSpec, CalibrationError, calibrate_intrinsics, calibrate_tags
from .camera import CameraError, CameraModel
from .layout import LayoutError, TagLayout
from .provenance import CALIBRATED, EMULATED, calibration_source
from .sources import SourceError


def _resolve_files(args) -> None:
    """Inputs found from any directory, the output defaulted outside any share (module docstring)."""
    if args.command == "tags" and not args.camera:
        home = user_output_dir("vision") / CAMERA_INFO_FILE
        args.camera = str(home) if home.is_file() else DEFAULT_CAMERA_INFO
    resolve_inputs(vars(args), {"board": VISION, "camera": VISION, "tags": VISION, "design": DESIGNS}, "--{}")
    if not args.output:
        name = CAMERA_INFO_FILE if args.command == "intrinsics" else TAG_CALIBRATION_FILE
        args.output = str(user_output_dir("vision") / name)


def _output(args) -> str:
    """The output path, its folder made now that there is something to write."""
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    return args.output


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="tentacle-vision-calibrate", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("intrinsics", help="camera intrinsics from ChArUco board views")
    p.add_argument("--images", required=True, help="glob of the board images")
    p.add_argument("--board", default=DEFAULT_BOARD)
    p.add_argument("--output", help=f"camera_info YAML to write (default $TENTAMORPH_HOME/vision/{CAMERA_INFO_FILE})")
    p.add_argument("--name", default="overhead", help="camera_name in the YAML")
    p.add_argument("--fit-k3", action="store_true", help="also fit k3 (default: k3 = 0)")
    t = sub.add_parser("tags", help="tag offsets and base frame from one straight capture")
    t.add_argument("--image", required=True, nargs="+", help="one or more frames of the still, straight chain")
    t.add_argument("--camera", default="", help="camera_info YAML (default: $TENTAMORPH_HOME/vision/"
                   f"{CAMERA_INFO_FILE} where intrinsics wrote it, else the shipped, emulated {DEFAULT_CAMERA_INFO})")
    t.add_argument("--tags", default=DEFAULT_TAGS)
    t.add_argument("--design", default=DEFAULT_DESIGN)
    t.add_argument("--output",
                   help=f"calibration YAML to write (default $TENTAMORPH_HOME/vision/{TAG_CALIBRATION_FILE})")
    capture.add_arguments(sub.add_parser("capture", help="save calibration frames (PNG) from the camera"))
    args = parser.parse_args(argv)
    try:
        if args.command == "capture":
            written = capture.capture(args)
            print(f"wrote {len(written)} frames to {args.out}")
            return 0
        _resolve_files(args)
        if args.command == "intrinsics":
            files = sorted(glob.glob(args.images))
            if not files:
                raise CalibrationError(f"--images: no file matches {args.images!r}")
            frames = [f for f in (cv2.imread(path, cv2.IMREAD_GRAYSCALE) for path in files) if f is not None]
            res = calibrate_intrinsics(frames, BoardSpec.from_yaml(args.board), name=args.name,
                                       fix_k3=not args.fit_k3)
            res.camera.meta.update({"source": CALIBRATED, "images": args.images, "views_used": res.views_used,
                                    "reprojection_rms_px": res.rms_px})
            res.camera.to_yaml(_output(args), comment=(
                f"tentacle-vision-calibrate intrinsics: {res.views_used} of {len(files)} views, "
                f"{res.corners_used} ChArUco corners, reprojection RMS {res.rms_px:.3f} px"))
            k = res.camera.camera_matrix
            print(f"wrote {args.output}: fx {k[0, 0]:.2f} fy {k[1, 1]:.2f} cx {k[0, 2]:.2f} cy {k[1, 2]:.2f} px, "
                  f"distortion {[round(float(v), 5) for v in res.camera.distortion]}, RMS {res.rms_px:.3f} px "
                  f"over {res.views_used} views")
        else:
            images = []
            for path in args.image:
                image = cv2.imread(path, cv2.IMREAD_COLOR)
                if image is None:
                    raise CalibrationError(f"--image: cannot read {path!r}")
                images.append(image)
            design = TendonDesign.from_yaml(args.design)
            camera = CameraModel.from_yaml(args.camera)
            res = calibrate_tags(images, camera, TagLayout.from_yaml(args.tags), design.link_lengths)
            # measured through emulated intrinsics, the tag calibration is the emulated camera's too
            source = calibration_source(camera.meta, f"--camera {args.camera}")
            if source == EMULATED:
                print(f"tentacle-vision-calibrate: --camera {args.camera} is the emulated camera's: the tag "
                      "calibration is marked emulated too", file=sys.stderr)
            res.calibration.meta.update({"source": source, "images": args.image, "camera": args.camera, "tags": args.tags,
                                         "design": args.design})
            res.calibration.to_yaml(_output(args), comment=(
                "tentacle-vision-calibrate tags: table plane, base frame, joint offsets (rad) and link frames\n"
                "(m, m, rad) measured from one capture of the straight chain. Regenerate, do not edit."))
            print(f"wrote {args.output} (camera {args.camera}): joint offsets {[round(float(v), 5) for v in res.calibration.joint_offsets]} "
                  f"rad, reprojection RMS {res.rms_px:.3f} px, straightness {res.straightness * 1e3:.2f} mm")
    except (CalibrationError, CameraError, LayoutError, SourceError, ValueError, OSError) as exc:
        print(f"tentacle-vision-calibrate: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""tentacle-vision-calibrate capture: calibration frames (PNG) from the camera or its image topic.

Frames are taken at least ``interval`` s apart (the board or the chain is moved between
them) and written as ``DIR/frame_0000.png`` ...; ``intrinsics --images 'DIR/*.png'`` and
``tags --image DIR/*.png`` read them. Sources: ``device`` (a V4L2 path or index, asked for
width, height, pixel format and frame rate as the estimator asks), ``topic`` (an Image topic,
e.g. a camera driver's or render_publisher's ``/tentacle/image_raw``, any encoding the
estimator takes), ``video`` (a file; every frame is taken, no interval).
"""
from __future__ import annotations

import time
from pathlib import Path

import cv2

from tentacle_interfaces.contract import NAMESPACE
from tentacle_model.checks import check_number

from .sources import CameraSettings, SourceError, describe_device, device_target, open_source

DEFAULT_TOPIC = f"{NAMESPACE}/image_raw"


def add_arguments(c) -> None:
    """The capture subcommand's arguments on argparse parser ``c``."""
    c.add_argument("--out", required=True, help="folder the PNG frames are written to")
    c.add_argument("--count", type=int, default=20, help="frames to save (default 20)")
    c.add_argument("--interval", type=float, default=0.5, help="s between saved frames (default 0.5)")
    c.add_argument("--source", choices=("device", "topic", "video"), default="device")
    c.add_argument("--device", default="0", help="V4L2 device path (/dev/v4l/by-id/...) or index (source device)")
    c.add_argument("--width", type=int, default=0, help="px asked of the device (0 = its own)")
    c.add_argument("--height", type=int, default=0, help="px asked of the device (0 = its own)")
    c.add_argument("--pixel-format", default="", help="V4L2 FourCC asked of the device, e.g. MJPG, YUYV")
    c.add_argument("--fps", type=float, default=0.0, help="frames/s asked of the device (0 = its own)")
    c.add_argument("--topic", default=DEFAULT_TOPIC, help=f"Image topic (source topic; default {DEFAULT_TOPIC})")
    c.add_argument("--path", default="", help="video file (source video)")
    c.add_argument("--timeout", type=float, default=60.0, help="s to wait for the frames (default 60)")


def capture(args, say=print) -> list[Path]:
    """Save ``args.count`` frames from ``args.source``; the files written.

    Raises SourceError (ValueError for bad arguments) when the source cannot give them.
    """
    check_number("--count", args.count, int, minimum=1)
    check_number("--interval", args.interval, float, minimum=0.0, unit="s")
    check_number("--timeout", args.timeout, float, positive=True, unit="s")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    frames = _topic_frames(args) if args.source == "topic" else _capture_frames(args, say)
    written, last = [], -float("inf")
    deadline = time.monotonic() + args.timeout
    for frame, stamp in frames:
        if args.source != "video" and stamp - last < args.interval:
            continue
        last = stamp
        path = out / f"frame_{len(written):04d}.png"
        if not cv2.imwrite(str(path), frame):
            raise OSError(f"--out: cannot write {path}")
        written.append(path)
        if len(written) == args.count or time.monotonic() > deadline:
            break
    if hasattr(frames, "close"):
        frames.close()
    if len(written) < args.count:
        raise SourceError(f"--source {args.source}: {len(written)} of {args.count} frames within {args.timeout:g} s "
                          f"({_what(args)})")
    return written


def _what(args) -> str:
    return {"topic": f"topic {args.topic}", "video": f"video {args.path}"}.get(args.source, f"device {args.device}")


def _capture_frames(args, say):
    """(frame, capture time s) of a device or a video file, until it ends or the timeout."""
    if args.source == "video":
        if not args.path:
            raise ValueError("--path: required for --source video")
        source = open_source("video", args.path)
    else:
        target = device_target(args.device)
        say(describe_device(target)[0])
        source = open_source("device", device=target, settings=CameraSettings(
            args.width, args.height, args.pixel_format, args.fps))
        got = source.got
        say(f"camera gives {got.width}x{got.height} px {got.pixel_format} at {got.fps:g} frames/s"
            + (f"; it refused: {'; '.join(source.differs)}" if source.differs else ""))
    deadline = time.monotonic() + args.timeout
    try:
        while time.monotonic() < deadline:
            frame, stamp = source.read()
            if frame is None:
                return
            yield frame, stamp
    finally:
        source.close()


def _topic_frames(args):
    """(frame, arrival time s) of an Image topic, until the timeout."""
    import queue

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image

    from tentacle_interfaces.contract import qos_profile

    from .images import image_to_array

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("vision_capture", context=context)
    inbox: queue.Queue = queue.Queue(maxsize=2)  # the newest frames; older ones are not views

    def on_image(msg):
        try:
            frame = image_to_array(msg)
        except ValueError as exc:
            node.get_logger().warning(f"{args.topic}: frame skipped: {exc}", throttle_duration_sec=5.0)
            return
        if inbox.full():
            inbox.get_nowait()
        inbox.put((frame, time.monotonic()))

    node.create_subscription(Image, args.topic, on_image, qos_profile("image_raw"))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    deadline = time.monotonic() + args.timeout
    try:
        while time.monotonic() < deadline and context.ok():
            executor.spin_once(timeout_sec=0.1)
            while not inbox.empty():
                yield inbox.get_nowait()
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()

"""source: topic fed as a standard camera driver feeds it (usb_cam, v4l2_camera): image_raw in
rgb8, bgr8, mono8 and packed YUV 4:2:2 with camera_info beside it, the estimator in its own
process taking the intrinsics from the camera_info topic. Each encoding must give the rendered
angles; a UYVY frame labelled YUYV must not (the byte order is what is tested)."""
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import CameraInfo, Image, JointState

from tentacle_interfaces import contract
from tentacle_vision.images import camera_info_msg

NS = ["--ros-args", "-r", "__ns:=/tentacle"]


def bt601_yuv422(bgr: np.ndarray, order: str) -> bytes:
    """Packed 4:2:2 bytes of a BGR frame as a camera sends them (BT.601, Y 16..235), each pixel
    pair's chroma averaged; ``order`` 'UYVY' (usb_cam 'yuv422') or 'YUYV' ('yuv422_yuy2')."""
    b, g, r = (bgr[..., k].astype(np.float64) for k in range(3))
    y = 16 + 0.257 * r + 0.504 * g + 0.098 * b
    u = 128 - 0.148 * r - 0.291 * g + 0.439 * b
    v = 128 + 0.439 * r - 0.368 * g - 0.071 * b
    u2, v2 = (c.reshape(c.shape[0], -1, 2).mean(-1) for c in (u, v))
    y0, y1 = y[:, 0::2], y[:, 1::2]
    planes = (u2, y0, v2, y1) if order == "UYVY" else (y0, u2, y1, v2)
    return np.clip(np.round(np.stack(planes, -1)), 0, 255).astype(np.uint8).tobytes()


def driver_image(bgr: np.ndarray, encoding: str, stamp) -> Image:
    h, w = bgr.shape[:2]
    if encoding in ("yuv422", "yuv422_yuy2"):
        data, step = bt601_yuv422(bgr, "UYVY" if encoding == "yuv422" else "YUYV"), 2 * w
    elif encoding == "mono8":
        grey = (0.299 * bgr[..., 2] + 0.587 * bgr[..., 1] + 0.114 * bgr[..., 0]).round().astype(np.uint8)
        data, step = grey.tobytes(), w
    else:
        data, step = (bgr[..., ::-1] if encoding == "rgb8" else bgr).tobytes(), 3 * w
    msg = Image(height=h, width=w, encoding=encoding, is_bigendian=0, step=step, data=data)
    msg.header.stamp, msg.header.frame_id = stamp, "camera_optical_frame"
    return msg


ENCODINGS = ("rgb8", "bgr8", "mono8", "yuv422", "yuv422_yuy2")


def test_each_camera_driver_encoding_gives_the_angles(launch, ros, inbox, renderer, scene, visible_configurations):
    image_pub = ros.node.create_publisher(Image, "/tentacle/image_raw", contract.qos_profile("image_raw"))
    info_pub = ros.node.create_publisher(CameraInfo, "/tentacle/camera_info", contract.qos_profile("camera_info"))
    estimates = inbox(JointState, "joint_states")
    diags = inbox(DiagnosticArray, "/diagnostics")
    node = launch("tentacle_vision", "joint_estimator", *NS, "-p", "source:=topic", "-p", "camera_info_file:=''",
                  "-p", "allow_emulated_calibration:=true")  # the frames are rendered
    ros.wait_for(lambda: image_pub.get_subscription_count() >= 1 and info_pub.get_subscription_count() >= 1, 20,
                 "the estimator subscribed to image_raw and camera_info")
    thetas = visible_configurations(renderer, len(ENCODINGS), seed=4, scale=0.5)
    frames = [renderer.render(t, seed=k) for k, t in enumerate(thetas)]
    sent: dict = {}  # (sec, nanosec) -> (encoding, truth)

    def stamp_of(m):
        return (m.header.stamp.sec, m.header.stamp.nanosec)

    def send(k, encoding):
        stamp = ros.node.get_clock().now().to_msg()
        info_pub.publish(camera_info_msg(scene.camera, stamp, "camera_optical_frame"))
        image_pub.publish(driver_image(frames[k], encoding, stamp))
        sent[(stamp.sec, stamp.nanosec)] = (encoding, thetas[k])

    def seen() -> dict:
        with estimates.lock:
            return {sent[stamp_of(m)][0]: (np.array(m.position), sent[stamp_of(m)][1])
                    for m in estimates.items if stamp_of(m) in sent}

    def every_encoding_seen():
        for k, encoding in enumerate(ENCODINGS):  # images are best effort: resend what is not seen
            if encoding not in seen():
                send(k, encoding)
        return len(seen()) == len(ENCODINGS)

    ros.wait_for(every_encoding_seen, 40, f"an estimate from each of {ENCODINGS}", interval=0.3)
    for encoding, (got, truth) in seen().items():
        assert np.abs(got - truth).max() < 0.01, (encoding, got, truth)

    # the same UYVY bytes labelled YUYV: luma and chroma swapped, no tag found, no estimate
    before = int(diags.estimator_values().get("rejected_missing_tag", "0"))
    for _ in range(5):
        stamp = ros.node.get_clock().now().to_msg()
        wrong = driver_image(frames[0], "yuv422", stamp)
        wrong.encoding = "yuv422_yuy2"
        sent[(stamp.sec, stamp.nanosec)] = ("mislabelled", thetas[0])
        image_pub.publish(wrong)
    ros.wait_for(lambda: int(diags.estimator_values().get("rejected_missing_tag", "0")) > before, 10,
                 "the mislabelled frames counted as missing tags")
    assert "mislabelled" not in seen()
    assert node.alive() and node.stop() == 0

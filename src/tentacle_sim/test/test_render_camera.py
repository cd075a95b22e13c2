"""render_publisher's camera: intrinsics and distortion in place of the file's (a factory-fresh
camera unlike the shipped camera_info), published as given or as an uncalibrated driver does."""
import threading

from sensor_msgs.msg import CameraInfo, Image

from tentacle_interfaces import contract

NS = ["--ros-args", "-r", "__ns:=/rcam"]


def test_render_publisher_renders_and_publishes_the_intrinsics_it_is_given(launch, ros, tmp_path):
    infos, images, lock = [], [], threading.Lock()

    def keep(box):
        def add(msg):
            with lock:
                box.append(msg)
        return add

    for msg_type, topic, box in ((CameraInfo, "camera_info", infos), (Image, "image_raw", images)):
        ros.node.create_subscription(msg_type, f"/rcam/{topic}", keep(box), contract.qos_profile(topic))
    (tmp_path / "still.csv").write_text("t,joint_1,joint_2,joint_3\n0,0.1,0,0\n0.1,0.1,0,0\n")
    node = launch("tentacle_sim", "render_publisher", *NS, "-p", f"trajectory_file:={tmp_path / 'still.csv'}",
                  "-p", "loop:=true", "-p", "intrinsics:=[625.0, 622.0, 327.5, 236.0]",
                  "-p", "distortion:=[-0.12, 0.05, 0.0, 0.0, 0.0]")
    ros.wait_for(lambda: len(infos) >= 1 and len(images) >= 1, 20, "camera_info and image_raw")
    with lock:
        info = infos[-1]
    assert list(info.k) == [625.0, 0.0, 327.5, 0.0, 622.0, 236.0, 0.0, 0.0, 1.0]
    assert list(info.d) == [-0.12, 0.05, 0.0, 0.0, 0.0] and (info.width, info.height) == (640, 480)
    assert "camera fx 625 fy 622 cx 327.5 cy 236 px" in node.output()
    assert node.stop() == 0

    bad = launch("tentacle_sim", "render_publisher", *NS, "-p", "intrinsics:=[625.0, 622.0]")
    assert bad.proc.wait(30) == 1
    assert "intrinsics: must be [] or [fx, fy, cx, cy] in px, got [625.0, 622.0]" in bad.output(), bad.output()
    negative = launch("tentacle_sim", "render_publisher", *NS, "-p", "intrinsics:=[-625.0, 622.0, 320.0, 240.0]")
    assert negative.proc.wait(30) == 1 and "camera_matrix: must be" in negative.output(), negative.output()
    assert "Traceback" not in bad.output() + negative.output()

"""End to end: `ros2 run tentacle_sim bus_emulator` + `driver_node` in the graph, real processes."""
import math
import os
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from tentacle_driver import config as driver_config
from tentacle_interfaces.contract import qos_profile

REPO = Path(__file__).resolve().parents[3]
NS = "/tentacle"


def test_driver_node_with_emulator(launch, ros, tmp_path, monkeypatch):
    monkeypatch.setenv("TENTAMORPH_HOME", str(tmp_path / "home"))  # the homing file goes here (the nodes inherit it)
    cfg_path = tmp_path / "rig.yaml"
    cfg_path.write_text((REPO / "config/driver/xm430_rig.yaml").read_text())
    driver_config.save_zero_offsets(cfg_path, [300, 5000])
    cfg_text = cfg_path.read_text()
    link = tmp_path / "bus"
    emulator = launch("tentacle_sim", "bus_emulator", "--ros-args", "-r", f"__ns:={NS}",
                      "-p", f"config:={cfg_path}", "-p", f"link:={link}")
    ros.wait_for(lambda: link.exists(), 20, "the emulator's pty link")
    assert "bus_emulator: port /dev/pts/" in emulator.output()
    driver = launch("tentacle_driver", "driver_node", "--ros-args", "-r", f"__ns:={NS}",
                    "-p", f"config:={cfg_path}", "-p", f"port:={link}", "-p", "require_homing:=false")

    node = ros.node
    states, diags = [], []
    node.create_subscription(JointState, f"{NS}/winch_states", states.append, qos_profile("winch_states"))
    node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, qos_profile("/diagnostics"))
    commands = node.create_publisher(JointState, f"{NS}/winch_commands", qos_profile("winch_commands"))
    faults = node.create_publisher(String, f"{NS}/bus_emulator/fault", 10)
    # each servo is set up on its own: on a busy machine the first states may name one of them
    ros.wait_for(lambda: states and states[-1].name == ["winch_1", "winch_2"], 30,
                 "winch_states naming both servos from driver_node")
    assert states[-1].position == [0.0, 0.0] or max(map(abs, states[-1].position)) < 1e-3
    ros.wait_for(lambda: commands.get_subscription_count() > 0, 15, "driver subscribing winch_commands")

    def command(a, b):
        commands.publish(JointState(name=["winch_1", "winch_2"], position=[a, b]))

    def latest(name):
        for msg in reversed(states):
            if name in msg.name:
                return msg.position[msg.name.index(name)]

    def status(winch):
        for arr in reversed(diags):
            for st in arr.status:
                if st.name.endswith(winch):
                    return st

    def follow(a, b, what):
        def reached():
            command(a, b)
            time.sleep(0.05)
            return abs(latest("winch_1") - a) < 2e-3 and abs(latest("winch_2") - b) < 2e-3
        ros.wait_for(reached, 15, what)

    follow(0.5, -0.3, "the winches following winch_commands")
    # the read counts and round trips, per servo on /diagnostics (a benchmark reads them there)
    n_diag = len(diags)
    ros.wait_for(lambda: len(diags) > n_diag, 10, "a /diagnostics after the winches moved")
    for winch in ("winch_1", "winch_2"):
        values = {kv.key: kv.value for kv in status(winch).values}
        reads, missed, recovered = (int(values[k]) for k in ("reads", "missed_reads", "retries_recovered"))
        assert reads > 50 and 0 <= recovered <= missed <= reads, values
        p50, p99, wait = (float(values[k]) for k in ("rtt_p50_ms", "rtt_p99_ms", "reply_timeout_ms"))
        assert 0 < p50 <= p99 and wait >= 10.0, values  # the shipped latency timer, 4 ms: floor 10 ms
    effort_ok = all(len(m.effort) == len(m.name) == len(m.velocity) for m in states[-20:])
    assert effort_ok
    follow(2 * math.pi, -0.3, "winch_1 at its limit")
    command(9.0, -0.3)  # beyond the limit: clamped, with a warning
    ros.wait_for(lambda: "clamped to the winch limits: winch_1 +9.000 -> +6.283 rad" in driver.output(),
                 10, "the clamp warning")
    time.sleep(0.3)
    assert abs(latest("winch_1") - 2 * math.pi) < 2e-3
    commands.publish(JointState(name=["winch_1", "winch_2"], position=[float("nan"), 0.0]))
    ros.wait_for(lambda: "rejected: winch_commands: position of winch_1 is not finite" in driver.output(),
                 10, "the NaN command rejected")

    faults.publish(String(data="offline 2"))
    ros.wait_for(lambda: (st := status("winch_2")) is not None and st.level == DiagnosticStatus.ERROR
                 and "not answering" in st.message and st.hardware_id == "dynamixel ID 2", 15,
                 "diagnostics reporting ID 2 not answering")
    n = len(states)
    ros.wait_for(lambda: len(states) > n + 5 and states[-1].name == ["winch_1"], 10,
                 "winch_1 still published while winch_2 is off the bus")
    faults.publish(String(data="online 2"))
    # (no commands for a while: the watchdog WARNs while holding, so "not ERROR" is the mark)
    ros.wait_for(lambda: status("winch_2").level != DiagnosticStatus.ERROR
                 and states[-1].name == ["winch_1", "winch_2"], 15, "winch_2 reconnected")

    home = node.create_client(Trigger, f"{NS}/driver_node/home")
    assert home.wait_for_service(timeout_sec=10)
    future = home.call_async(Trigger.Request())
    ros.wait_for(future.done, 10, "the homing service")
    assert future.result().success, future.result().message
    homed, homing_file = driver_config.load_homed(cfg_path)
    assert homing_file == tmp_path / "home" / "driver" / "rig.homing.yaml"
    assert str(homing_file) in future.result().message
    assert [w.zero_offset for w in homed.winches] != [300, 5000]
    assert cfg_path.read_text() == cfg_text  # the config itself is never edited
    ros.wait_for(lambda: max(abs(latest("winch_1")), abs(latest("winch_2"))) < 2e-3, 10,
                 "winch angles ~0 after homing")

    assert driver.stop() == 0 and "servos left per on_shutdown = disable" in driver.log_path.read_text()
    assert emulator.stop() == 0 and not os.path.lexists(link)

"""bus_emulator as a factory-fresh, unhomed rig (``-p baudrate:=57600 -p initial_angles:=random``):
the configured IDs at 57,600 bps, each shaft at a seeded angle the driver's config does not
know; read with the real dynamixel-sdk over the node's real pty, and with tentacle-driver."""
import os
import random
import subprocess
import sys
import time
from pathlib import Path

from dynamixel_sdk import COMM_RX_TIMEOUT, COMM_SUCCESS, PacketHandler, PortHandler


def wait_until(condition, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def test_factory_state_57600_and_random_initial_angles(launch, tmp_path):
    link = tmp_path / "u2d2"
    node = launch("tentacle_sim", "bus_emulator", "--ros-args", "-r", "__ns:=/factory_test",
                  "-p", f"link:={link}", "-p", "baudrate:=57600", "-p", "initial_angles:=random", "-p", "seed:=7")
    wait_until(lambda: "true_joint_states at" in node.output() or not node.alive(), 30, "the emulator's start-up")
    assert node.alive(), node.output()
    rng = random.Random(7)
    zeros = [rng.randrange(4096) for _ in (1, 2)]  # where each tendon is just taut, nobody knows yet
    starts = [z - rng.randrange(100, 1024) for z in zeros]  # as assembled: unwound, slack
    assert f"shafts at {starts} ticks (random)" in node.output()
    expected = [t % 4096 for t in starts]  # a servo powers up knowing only its angle within a turn
    port = PortHandler(str(link))
    assert port.openPort() and port.setBaudRate(1_000_000)
    ph = PacketHandler(2.0)
    try:
        assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT  # not at the rig's 1 Mbps yet
        assert port.setBaudRate(57600)
        for servo_id, ticks in zip((1, 2), expected):
            assert ph.read1ByteTxRx(port, servo_id, 8) == (1, COMM_SUCCESS, 0)
            assert ph.read4ByteTxRx(port, servo_id, 132) == (ticks, COMM_SUCCESS, 0)
    finally:
        port.closePort()
    env = {k: v for k, v in os.environ.items() if k != "_ROS_WHEELS_BOOTSTRAP_COMPLETE"}
    # homing's half done by hand: winch 1 turned (torque off) until its tendon is just taut
    fault = subprocess.run([str(Path(sys.prefix) / "bin" / "tentacle-emulator-fault"), "taut 1",
                            "--namespace", "/factory_test"], capture_output=True, text=True, timeout=60, env=env)
    assert fault.returncode == 0, fault.stderr
    wait_until(lambda: "fault: turn 1 " in node.output(), 10, "the emulator turning winch 1 by hand")
    port = PortHandler(str(link))
    assert port.openPort() and port.setBaudRate(57600)
    try:
        taut, comm, _ = ph.read4ByteTxRx(port, 1, 132)
        assert comm == COMM_SUCCESS and abs(taut - zeros[0]) <= 40, (taut, zeros[0])  # a hand's feel: ~10 ticks
        assert ph.write1ByteTxRx(port, 2, 64, 1)[0] == COMM_SUCCESS  # torque on: a hand cannot turn it
    finally:
        port.closePort()
    fault = subprocess.run([str(Path(sys.prefix) / "bin" / "tentacle-emulator-fault"), "taut 2",
                            "--namespace", "/factory_test"], capture_output=True, text=True, timeout=60, env=env)
    wait_until(lambda: "ID 2 has torque on: a hand cannot turn its horn" in node.output(), 10, "the refusal")
    scan = subprocess.run([str(Path(sys.prefix) / "bin" / "tentacle-driver"), "scan", "--port", str(link),
                           "--baud", "57600", "--baud", "1000000"], capture_output=True, text=True, timeout=60, env=env)
    assert scan.returncode == 0 and scan.stdout.splitlines() == [
        "id=1 model=1020 baud=57600 firmware=48 (XM430-W350)", "id=2 model=1020 baud=57600 firmware=48 (XM430-W350)"]


def test_initial_angles_must_be_config_or_random(launch, tmp_path):
    node = launch("tentacle_sim", "bus_emulator", "--ros-args", "-r", "__ns:=/factory_test_bad",
                  "-p", f"link:={tmp_path / 'u2d2'}", "-p", "initial_angles:=sideways")
    node.proc.wait(30)
    assert node.proc.returncode == 1
    assert "initial_angles: must be 'config' or 'random', got 'sideways'" in node.output()

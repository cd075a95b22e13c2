"""`tentacle-rig` on the driver's services, against the emulated rig's bus and driver (GraphRunner:
bus_emulator over a real pty, driver_node with the real dynamixel-sdk), and `tentacle-diag` on
the driver's statuses.

What each command did is checked on the servos' side, through the driver's own `winch_states`:
homing makes the present position the new zero; an e-stop leaves every servo without torque
(Present Current 0, so effort 0, and a new goal is not followed) until release.
The e-stop test needs the driver's ~/estop, ~/release and `estop` topic (issue 21 item 3).
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from tentacle_bringup import GraphRunner, load_graph

REPO = Path(__file__).resolve().parents[3]
BIN = Path(sys.prefix) / "bin"
NS = "/tentacle"


def rig(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "tentacle-rig"), *args], capture_output=True, text=True, timeout=timeout,
                          cwd=REPO)


@pytest.fixture
def driver_graph():
    lines = []
    graph = load_graph("emulated", only=["bus_emulator", "driver_node"])
    with GraphRunner(graph, cwd=REPO, on_line=lambda node, stream, line: lines.append((node, line))) as g:
        g.start(timeout=60)
        yield g


class Winches:
    """The harness's side of the driver: its latest winch_states, and a goal sent at 20 Hz (as
    the policy node keeps its command fresh for the driver's command watchdog)."""

    def __init__(self, ros):
        from sensor_msgs.msg import JointState
        from tentacle_interfaces import contract

        self.ros, self.JointState, self.latest, self.goal = ros, JointState, None, None
        ros.node.create_subscription(JointState, f"{NS}/winch_states", self._on_state,
                                     contract.qos_profile("winch_states"))
        self.pub = ros.node.create_publisher(JointState, f"{NS}/winch_commands", contract.qos_profile("winch_commands"))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._send, daemon=True)
        self._thread.start()

    def _on_state(self, msg):
        self.latest = msg

    def _send(self):
        while not self._stop.wait(0.05):
            if self.goal is not None:
                msg = self.JointState(name=["winch_1", "winch_2"], position=[float(g) for g in self.goal])
                msg.header.stamp = self.ros.node.get_clock().now().to_msg()
                self.pub.publish(msg)

    def positions(self) -> np.ndarray:
        return np.array(self.ros.wait_for(lambda: self.latest, 20, "winch_states").position)

    def efforts(self) -> np.ndarray:
        return np.array(self.latest.effort)

    def reach(self, goal, what: str, timeout: float = 15.0) -> np.ndarray:
        self.goal = np.asarray(goal, dtype=float)
        self.ros.wait_for(lambda: self.latest is not None and np.allclose(self.latest.position, self.goal, atol=0.01),
                          timeout, what)
        return self.positions()

    def close(self):
        self._stop.set()
        self._thread.join(5)


@pytest.fixture
def winches(ros):
    w = Winches(ros)
    yield w
    w.close()


def test_home_reboot_and_diag_on_the_emulated_driver(driver_graph, winches, ros):
    winches.reach([0.5, -0.4], "the winches at the goal before homing")
    winches.goal = None  # homing holds where the winches are, until a new command
    homed = rig("home")
    assert homed.returncode == 0, homed.stdout + homed.stderr
    m = re.fullmatch(r"tentacle-rig home: zero offsets \[(-?\d+), (-?\d+)\] ticks written to (\S+)\n", homed.stdout)
    assert m, homed.stdout
    path = Path(m.group(3))
    assert path.parent == Path(os.environ["TENTAMORPH_HOME"]) / "driver" and path.is_file()
    written = [w["zero_offset"] for w in yaml.safe_load(path.read_text())["winches"]]
    assert written == [int(m.group(1)), int(m.group(2))]
    # the present positions are the new zero: the winches read θ_A = 0 where they stand
    ros.wait_for(lambda: np.allclose(winches.latest.position, 0.0, atol=0.005), 5, "winch_states at 0 after homing")

    rebooted = rig("reboot")
    assert rebooted.returncode == 0, rebooted.stdout + rebooted.stderr
    assert rebooted.stdout == "tentacle-rig reboot: every servo is healthy: nothing to reboot\n"

    # no commands since homing: the driver's command watchdog holds them, a WARN (which --once
    # shows and does not fail on)
    shown = subprocess.run([str(BIN / "tentacle-diag"), "--once"], capture_output=True, text=True, timeout=30)
    assert shown.returncode == 0, shown.stdout + shown.stderr
    assert [re.sub(r"  \(\d+\.\d s\)$", "", line) for line in shown.stdout.splitlines()[1:] if line] == [
        "OK     driver_node: lifecycle: active: driving the servos",
        "WARN   tentacle_driver: winch_1: watchdog: no commands, holding position",
        "WARN   tentacle_driver: winch_2: watchdog: no commands, holding position"], shown.stdout


def _torque_off(winches, ros, where: np.ndarray, what: str) -> None:
    """Every servo without torque: no current (effort 0) and a new goal not followed."""
    ros.wait_for(lambda: np.all(winches.efforts() == 0.0), 2, f"effort 0 on every winch after {what}")
    winches.goal = where + 0.6
    deadline = time.monotonic() + 1.5
    while time.monotonic() < deadline:
        assert np.allclose(winches.positions(), where, atol=0.02), f"a winch moved after {what}"
        time.sleep(0.05)


def test_estop_turns_the_torque_off_until_release(driver_graph, winches, ros):
    where = winches.reach([0.3, 0.3], "the winches at the goal, torque on")
    stopped = rig("estop")
    assert stopped.returncode == 0, stopped.stdout + stopped.stderr  # the service answered success
    assert stopped.stdout.startswith("tentacle-rig estop: "), stopped.stdout
    _torque_off(winches, ros, where, "estop")

    released = rig("release")
    assert released.returncode == 0, released.stdout + released.stderr
    where = winches.reach(where + 0.6, "the new goal followed after release")

    # the latched topic stops them the same way
    topic = rig("estop", "--topic")
    assert topic.returncode == 0, topic.stdout + topic.stderr
    assert topic.stdout == "tentacle-rig estop: true published on /tentacle/estop, received by 1 subscriber(s)\n"
    _torque_off(winches, ros, where, "estop --topic")
    assert rig("release").returncode == 0
    winches.reach(where - 0.3, "the goal followed after the second release")

"""driver_node as a lifecycle node: each state checked on the emulated servos' registers.

``driver_node`` runs in its own process (``ros2 run``); the Protocol 2.0 bus emulator runs in
the test process on a real pty, reached through a symlink (the driver's ``port``), so the
test reads the servos' Torque Enable and Goal Position registers directly. Transitions go
through the node's real lifecycle services (``~/change_state``, ``~/get_state``) from the
test's own rclpy node.
"""
import os
import re
import signal
import time
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from tentacle_driver import config as driver_config
from tentacle_sim.emulator import BusEmulator
from tentacle_interfaces.contract import qos_profile

REPO = Path(__file__).resolve().parents[3]
NS = "/tentacle"
NODE = f"{NS}/driver_node"
NAMES = ["winch_1", "winch_2"]
ZEROS = [300, 5000]  # ticks


class Rig:
    """The emulated bus (made on demand), the driver process, and the test's view of both."""

    def __init__(self, launch, ros, tmp_path, on_shutdown):
        text = (REPO / "config/driver/xm430_rig.yaml").read_text()
        # the emulator shares this process's GIL with the test's executor: the SDK's default
        # 34 ms reply timeout (latency timer 16 ms), as the other driver tests use, not the rig's 10 ms
        text, n = re.subn(r"^usb_latency_timer_ms: *\S+", "usb_latency_timer_ms: 16", text, flags=re.M)
        text, m = re.subn(r"^on_shutdown: *\S+", f"on_shutdown: {on_shutdown}", text, flags=re.M)
        assert n == m == 1
        self.cfg_path = tmp_path / "rig.yaml"
        self.cfg_path.write_text(text)
        driver_config.save_zero_offsets(self.cfg_path, ZEROS)
        self.cfg = driver_config.load(self.cfg_path)
        self.link = tmp_path / "bus"
        self.ros, self.emu = ros, None
        node = ros.node
        self.states, self.diags = [], []
        node.create_subscription(JointState, f"{NS}/winch_states", self.states.append, qos_profile("winch_states"))
        node.create_subscription(DiagnosticArray, "/diagnostics", self.diags.append, qos_profile("/diagnostics"))
        self.commands = node.create_publisher(JointState, f"{NS}/winch_commands", qos_profile("winch_commands"))
        self.change = node.create_client(ChangeState, f"{NODE}/change_state")
        self.get = node.create_client(GetState, f"{NODE}/get_state")
        self.launch, self.driver = launch, None

    def start_driver(self, *args, wait=True, require_homing=False):
        self.driver = self.launch("tentacle_driver", "driver_node", "--ros-args", "-r", f"__ns:={NS}",
                                  "-p", f"config:={self.cfg_path}", "-p", f"port:={self.link}",
                                  "-p", f"require_homing:={str(require_homing).lower()}", *args)
        if wait:
            assert self.change.wait_for_service(timeout_sec=30) and self.get.wait_for_service(timeout_sec=10), \
                self.driver.output()

    def start_bus(self, baudrate=None):
        self.emu = BusEmulator(self.cfg.ids, self.cfg.model, baudrate or self.cfg.baudrate,
                               positions={w.servo_id: float(w.zero_offset) for w in self.cfg.winches})
        os.symlink(self.emu.open(), self.link)

    def close(self):
        if self.emu is not None:
            self.emu.close()

    # -- lifecycle services --------------------------------------------------------------
    def _call(self, client, request, what):
        future = client.call_async(request)
        self.ros.wait_for(future.done, 20, what)
        return future.result()

    def state(self) -> str:
        # get_state is idempotent: asked again when an answer is late. A client can see the
        # service before the server's reply writer has matched it (DDS discovers each end on
        # its own), and that first reply is lost; seen once in a full parallel suite run.
        for _ in range(3):
            future = self.get.call_async(GetState.Request())
            deadline = time.monotonic() + 7.0
            while not future.done() and time.monotonic() < deadline:
                time.sleep(0.01)
            if future.done():
                return future.result().current_state.label
            self.get.remove_pending_request(future)
        pytest.fail(f"get_state: no answer to 3 requests in 21 s\n{self.driver.output()}")

    def transition(self, transition_id: int, label: str = "") -> bool:
        request = ChangeState.Request(transition=Transition(id=transition_id, label=label))
        return self._call(self.change, request, f"change_state {transition_id} {label!r}").success

    # -- what the servos and the driver show ---------------------------------------------
    def register(self, servo_id: int, name: str) -> int:
        with self.emu.lock:
            return self.emu.servo(servo_id).get(name)

    def torque(self) -> list[bool]:
        with self.emu.lock:
            return [self.emu.servo(i).torque_on for i in self.cfg.ids]

    def port_open(self) -> bool:
        """The driver process has the emulator's pty open."""
        pty = os.path.realpath(self.link)
        for fd in Path(f"/proc/{self.driver.proc.pid}/fd").iterdir():
            try:
                if os.readlink(fd) == pty:
                    return True
            except OSError:  # closed meanwhile
                continue
        return False

    def lifecycle_status(self, since: int = 0):
        for arr in reversed(self.diags[since:]):
            for st in arr.status:
                if st.name == "driver_node: lifecycle":
                    return st
        return None

    def trigger(self, service: str):
        client = self.ros.node.create_client(Trigger, f"{NODE}/{service}")
        assert client.wait_for_service(timeout_sec=10), f"{NODE}/{service} not offered\n{self.driver.output()}"
        return self._call(client, Trigger.Request(), service)

    def command(self, a: float, b: float):
        self.commands.publish(JointState(name=NAMES, position=[a, b]))

    def latest(self, name: str):
        for msg in reversed(self.states):
            if name in msg.name:
                return msg.position[msg.name.index(name)]
        return None

    def follow(self, a: float, b: float):
        def reached():
            self.command(a, b)
            time.sleep(0.05)
            w1, w2 = self.latest("winch_1"), self.latest("winch_2")
            return w1 is not None and abs(w1 - a) < 2e-3 and abs(w2 - b) < 2e-3
        self.ros.wait_for(reached, 15, f"the winches following winch_commands to ({a}, {b}) rad")

    def ignores_commands(self):
        """Commands for 0.5 s change no goal register, and no winch_states come."""
        time.sleep(0.3)  # states already on the way when the loop stopped
        goals = [self.register(i, "Goal Position") for i in self.cfg.ids]
        n = len(self.states)
        for _ in range(10):
            self.command(0.9, -0.7)
            time.sleep(0.05)
        assert [self.register(i, "Goal Position") for i in self.cfg.ids] == goals
        assert len(self.states) == n, "winch_states published while not active"
        self.ros.wait_for(lambda: "winch_commands ignored: the driver is inactive" in self.driver.output(),
                          10, "the log saying commands are ignored")

    def stop_driver(self):
        """SIGTERM by PID; the node exits 0 and its process is gone."""
        pid = self.driver.proc.pid
        os.kill(pid, signal.SIGTERM)
        assert self.driver.proc.wait(15) == 0, self.driver.output()
        assert not Path(f"/proc/{pid}").exists()
        return self.driver.output()


@pytest.fixture
def rig(launch, ros, tmp_path):
    made = []

    def make(on_shutdown):
        made.append(Rig(launch, ros, tmp_path, on_shutdown))
        return made[-1]

    yield make
    for r in made:
        if r.driver is not None and r.driver.alive():
            r.stop_driver()
        r.close()


def test_lifecycle_states_on_the_servos(rig):
    r = rig("disable")
    r.start_driver("-p", "autostart:=false")
    assert r.state() == "unconfigured"
    r.ros.wait_for(lambda: (st := r.lifecycle_status()) is not None and "unconfigured" in st.message, 10,
                   "the lifecycle status on /diagnostics")

    # configure with no port there yet: error processing, back to unconfigured, ERROR on /diagnostics
    n = len(r.diags)
    assert not r.transition(Transition.TRANSITION_CONFIGURE)
    assert r.state() == "unconfigured"
    r.ros.wait_for(lambda: (st := r.lifecycle_status(n)) is not None and st.level == DiagnosticStatus.ERROR
                   and "configure failed" in st.message and f"cannot open {r.link}" in st.message, 10,
                   "diagnostics ERROR naming the port that cannot be opened")
    assert "error processing: configure failed" in r.driver.output()

    # the port appears: configure succeeds -> inactive: port open, set up, torque off, commands ignored
    r.start_bus()
    assert not r.port_open()
    assert r.transition(Transition.TRANSITION_CONFIGURE), r.driver.output()
    assert r.state() == "inactive"
    assert r.port_open()
    assert r.torque() == [False, False]
    assert [r.register(i, "Operating Mode") for i in r.cfg.ids] == [5, 5]  # the set-up was written (current-based position)
    r.ignores_commands()
    assert r.torque() == [False, False]
    n = len(r.diags)
    r.ros.wait_for(lambda: (st := r.lifecycle_status(n)) is not None and st.level == DiagnosticStatus.WARN
                   and st.message.startswith("inactive"), 10, "diagnostics saying inactive, error cleared")

    # activate: torque on, holding where it was; winch_states published; commands move the servos
    assert r.transition(Transition.TRANSITION_ACTIVATE), r.driver.output()
    assert r.state() == "active"
    assert r.torque() == [True, True], r.driver.output()
    r.ros.wait_for(lambda: r.latest("winch_2") is not None, 15, "winch_states once active")
    assert max(abs(r.latest("winch_1")), abs(r.latest("winch_2"))) < 2e-3
    before = r.register(1, "Present Position")
    r.follow(0.5, -0.3)
    assert r.register(1, "Present Position") != before

    # deactivate (on_shutdown: disable): loop stopped, torque off, commands ignored
    assert r.transition(Transition.TRANSITION_DEACTIVATE)
    assert r.state() == "inactive"
    assert r.torque() == [False, False]
    r.ignores_commands()

    # cleanup: port closed; a new configure + activate drives again
    assert r.transition(Transition.TRANSITION_CLEANUP)
    assert r.state() == "unconfigured"
    r.ros.wait_for(lambda: not r.port_open(), 5, "the port closed after cleanup")
    assert r.transition(Transition.TRANSITION_CONFIGURE) and r.transition(Transition.TRANSITION_ACTIVATE)
    r.follow(-0.2, 0.4)

    out = r.stop_driver()
    assert "driver_node: stopped (active); servos left per on_shutdown = disable" in out
    assert r.torque() == [False, False]


def test_autostart_hold_deactivate_and_shutdown_transition(rig):
    r = rig("hold")
    r.start_bus()
    r.start_driver()  # autostart (default): driving at once, as `ros2 run` did before
    assert r.state() == "active"
    assert r.torque() == [True, True], r.driver.output()
    r.follow(0.4, -0.2)

    # deactivate (on_shutdown: hold): torque stays on, the goal is where the servo is
    assert r.transition(Transition.TRANSITION_DEACTIVATE)
    assert r.state() == "inactive"
    assert r.torque() == [True, True], r.driver.output()
    for i in r.cfg.ids:
        assert abs(r.register(i, "Goal Position") - r.register(i, "Present Position")) <= 2
    r.ignores_commands()

    assert r.transition(Transition.TRANSITION_ACTIVATE)
    r.follow(0.1, 0.1)
    # shutdown from active: finalized, port closed, servos held
    assert r.transition(Transition.TRANSITION_ACTIVE_SHUTDOWN)
    assert r.state() == "finalized"
    r.ros.wait_for(lambda: not r.port_open(), 5, "the port closed after shutdown")
    assert r.torque() == [True, True], r.driver.output()
    assert "driver_node: stopped (unconfigured); the port was closed already" in r.stop_driver()


def test_autostart_without_a_port_exits_1_naming_it(rig):
    r = rig("hold")
    r.start_driver(wait=False)
    r.ros.wait_for(lambda: not r.driver.alive(), 30, "driver_node without its port exiting")
    assert r.driver.proc.returncode == 1
    assert "driver_node: configure failed at" in r.driver.output()
    assert f"cannot open {r.link}" in r.driver.output()


def test_invalid_transitions_are_answered_false_and_the_node_drives_on(rig):
    """A transition the current state lacks is answered success false (the reason in the log);
    the node stays alive, in its state, still driving; a valid sequence then works."""
    r = rig("hold")
    r.start_bus()
    r.start_driver("-p", "autostart:=false")
    assert r.state() == "unconfigured"
    T = Transition
    for tid, label in ((T.TRANSITION_ACTIVATE, ""), (T.TRANSITION_DEACTIVATE, ""), (T.TRANSITION_CLEANUP, ""),
                       (T.TRANSITION_ACTIVE_SHUTDOWN, ""), (99, ""), (0, "activate"), (0, "no such transition")):
        assert not r.transition(tid, label), (tid, label)
        assert r.state() == "unconfigured" and r.driver.alive(), r.driver.output()
    assert "change_state: activate (3) refused: not available in state unconfigured; available: " \
           "configure (1), shutdown (5)" in r.driver.output()
    assert not r.port_open() and r.torque() == [False, False]

    assert r.transition(T.TRANSITION_CONFIGURE) and r.transition(T.TRANSITION_ACTIVATE), r.driver.output()
    r.follow(0.3, -0.2)
    # cleanup while active would close the port under a running loop: refused, the servos stay driven
    for tid, label in ((T.TRANSITION_CLEANUP, ""), (T.TRANSITION_CONFIGURE, ""), (T.TRANSITION_ACTIVATE, ""),
                       (T.TRANSITION_UNCONFIGURED_SHUTDOWN, ""), (0, "cleanup")):
        assert not r.transition(tid, label), (tid, label)
        assert r.state() == "active" and r.driver.alive(), r.driver.output()
    assert "change_state: cleanup (2) refused: not available in state active" in r.driver.output()
    assert r.port_open() and r.torque() == [True, True]
    r.follow(-0.1, 0.2)  # still driving

    assert r.transition(T.TRANSITION_DEACTIVATE) and r.transition(T.TRANSITION_CLEANUP)
    assert r.transition(T.TRANSITION_UNCONFIGURED_SHUTDOWN)
    assert r.state() == "finalized"
    for tid in (T.TRANSITION_UNCONFIGURED_SHUTDOWN, T.TRANSITION_INACTIVE_SHUTDOWN, T.TRANSITION_ACTIVE_SHUTDOWN):
        assert not r.transition(tid), tid  # a second shutdown
        assert r.state() == "finalized" and r.driver.alive(), r.driver.output()
    assert "Traceback" not in r.driver.output()
    assert "driver_node: stopped (unconfigured); the port was closed already" in r.stop_driver()


def test_estop_turns_every_torque_off_until_release_which_holds_where_the_servos_are(rig):
    r = rig("hold")  # hold on exit: the e-stop's torque off is its own doing
    r.start_bus()
    r.start_driver()
    seen = []
    r.ros.node.create_subscription(Bool, f"{NS}/estop", lambda m: seen.append(m.data), qos_profile("estop"))
    r.follow(0.5, -0.3)
    assert [r.register(i, "Bus Watchdog") for i in r.cfg.ids] == [25, 25]  # 0.5 s armed while active
    goal_current = round(250.0 * 0.01 / (4.1 / 2.3) / 2.69e-3)  # tension_limit_n x R^A / k_t, units
    assert [r.register(i, "Goal Current") for i in r.cfg.ids] == [goal_current] * 2

    answer = r.trigger("estop")
    assert answer.success and "e-stop engaged (~/estop called): ID 1 torque off; ID 2 torque off" in answer.message
    assert r.torque() == [False, False]
    r.ros.wait_for(lambda: seen and seen[-1] is True, 10, "estop true latched by the driver")
    goals = [r.register(i, "Goal Position") for i in r.cfg.ids]
    r.command(-0.5, 0.5)
    time.sleep(0.3)
    assert r.torque() == [False, False] and [r.register(i, "Goal Position") for i in r.cfg.ids] == goals
    r.ros.wait_for(lambda: any(st.name == "tentacle_driver: winch_1" and "e-stop engaged" in st.message
                               for a in r.diags[-3:] for st in a.status), 10, "the e-stop on /diagnostics")
    # activation is refused while it is engaged; a deactivate/activate cannot sneak torque back on
    assert r.transition(Transition.TRANSITION_DEACTIVATE)
    assert not r.transition(Transition.TRANSITION_ACTIVATE) and r.torque() == [False, False]
    assert r.state() == "inactive"
    assert "activate refused: e-stop engaged (~/estop called): call ~/release first" in r.driver.output()

    # the bands move the chain while it is off: release holds it where it is then
    with r.emu.lock:
        r.emu.servo(1).position += 300.0
    answer = r.trigger("release")
    assert answer.success and "torque stays off until the driver is active" in answer.message, answer.message
    r.ros.wait_for(lambda: seen[-1] is False, 10, "estop false published on release")
    assert r.transition(Transition.TRANSITION_ACTIVATE), r.driver.output()
    assert r.torque() == [True, True]
    for i in r.cfg.ids:
        assert abs(r.register(i, "Goal Position") - r.register(i, "Present Position")) <= 2
    r.follow(0.1, 0.1)

    # a button node's true on the topic does the same, active
    button = r.ros.node.create_publisher(Bool, f"{NS}/estop", qos_profile("estop"))
    button.publish(Bool(data=True))
    r.ros.wait_for(lambda: r.torque() == [False, False], 10, "torque off after estop true on the topic")
    answer = r.trigger("release")
    assert answer.success and "ID 1 holding" in answer.message and "ID 2 holding" in answer.message, answer.message
    assert r.torque() == [True, True]
    r.follow(0.2, -0.1)
    assert "Traceback" not in r.driver.output()


def test_an_unhomed_driver_waits_torque_off_and_activates_once_homed(rig, monkeypatch, tmp_path):
    monkeypatch.setenv("TENTAMORPH_HOME", str(tmp_path / "home"))
    r = rig("disable")
    r.start_bus()
    r.start_driver(require_homing=True)
    r.ros.wait_for(lambda: "not homed: no homing file" in r.driver.output(), 20, "the unhomed warning")
    assert r.state() == "inactive" and r.torque() == [False, False]
    assert "wind each tendon just taut by hand" in r.driver.output()
    assert not r.transition(Transition.TRANSITION_ACTIVATE) and r.state() == "inactive"

    # the lab turns each winch by hand until its tendon is just taut, then homes
    with r.emu.lock:
        taut = [r.emu.servo(i).position + d for i, d in zip(r.cfg.ids, (700.0, -450.0))]
        for i, t in zip(r.cfg.ids, taut):
            r.emu.servo(i).position = t
    answer = r.trigger("home")
    assert answer.success and answer.message.endswith("; activated"), answer.message
    homing = tmp_path / "home" / "driver" / "rig.homing.yaml"
    assert str(homing) in answer.message
    assert [w.zero_offset for w in driver_config.load_homed(r.cfg_path)[0].winches] == \
        pytest.approx(taut, abs=2)
    assert r.state() == "active" and r.torque() == [True, True]
    r.ros.wait_for(lambda: r.latest("winch_2") is not None and abs(r.latest("winch_1")) < 2e-3
                   and abs(r.latest("winch_2")) < 2e-3, 15, "θ_A = 0 where it was homed")
    r.follow(0.3, 0.2)


def test_a_killed_driver_leaves_the_servos_stopped_by_their_bus_watchdog(rig):
    r = rig("hold")
    r.start_bus()
    r.start_driver()
    r.follow(0.0, 0.0)
    far = 2.5  # rad: at 3 rad/s the move takes most of a second
    r.command(far, -far)
    r.ros.wait_for(lambda: r.register(1, "Moving") == 1, 5, "winch_1 moving")
    r.driver.proc.kill()
    r.driver.proc.wait(10)
    time.sleep(1.5)  # the watchdog is 0.5 s
    assert [r.register(i, "Bus Watchdog") for i in r.cfg.ids] == [-1, -1]
    stopped = [r.register(i, "Present Position") for i in r.cfg.ids]
    assert all(abs(r.register(i, "Goal Position") - p) <= 2 for i, p in zip(r.cfg.ids, stopped))
    far_ticks = ZEROS[0] + far * 4096 / (2 * 3.141592653589793)
    assert abs(stopped[0] - far_ticks) > 200, "winch_1 should have stopped short of its goal"
    time.sleep(0.5)
    assert [r.register(i, "Present Position") for i in r.cfg.ids] == stopped  # and stays stopped

    # the next driver clears the fired watchdog and drives again
    r.start_driver()
    r.follow(0.2, -0.2)
    assert [r.register(i, "Bus Watchdog") for i in r.cfg.ids] == [25, 25]


def test_servos_at_the_factory_baud_are_found_and_the_fix_named(rig):
    r = rig("disable")
    r.start_bus(baudrate=57600)  # new servos: 57,600 bps; the rig's config says 1 Mbps
    r.start_driver(wait=False)
    r.ros.wait_for(lambda: not r.driver.alive(), 60, "driver_node exiting on a bus it cannot hear")
    out = r.driver.output()
    assert r.driver.proc.returncode == 1, out
    assert "no servo answered at 1000000 bps; found id=1 at 57600 bps, id=2 at 57600 bps: run tentacle-driver " \
           f"set-baud --port {r.link} --id 1 --baud 1000000; tentacle-driver set-baud --port {r.link} --id 2" in out, out

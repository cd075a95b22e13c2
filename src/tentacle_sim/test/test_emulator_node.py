"""bus_emulator in its own process: the servo bus and the true chain each run in a child
process of the node, in every mode (the bus thread waits for no solver and for no rclpy call),
and both children stop with the node, silently.

The node runs in a session of its own, as a terminal's foreground job would: Ctrl-C there
is a SIGINT to its whole process group. The servos are spoken to with the real dynamixel-sdk
over the node's real pty.
"""
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from dynamixel_sdk import COMM_SUCCESS, PacketHandler, PortHandler

from tentacle_driver import control_table as ct
from tentacle_model import TendonDesign, solve

REPO = Path(__file__).resolve().parents[3]
CHAIN = REPO / "config/emulation/physical_chain.yaml"
DESIGN = REPO / "config/designs/paper_initial.yaml"  # the shipped driver config's design


def _stat(pid: int):
    """(state, ppid, start time) of a process from /proc, or None when there is none."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = text.rsplit(")", 1)[1].split()  # after "pid (comm)": field 3 is fields[0]
    return fields[0], int(fields[1]), fields[19]


class Proc:
    """A process known by PID and start time (a recycled PID is another process)."""

    def __init__(self, pid: int):
        self.pid = pid
        self.start = _stat(pid)[2]

    def stopped(self) -> bool:
        st = _stat(self.pid)
        return st is not None and st[2] == self.start and st[0] == "T"

    def gone(self) -> bool:
        st = _stat(self.pid)
        return st is None or st[2] != self.start or st[0] == "Z"  # a zombie has exited


def wait_for(condition, timeout, what):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.01)
    pytest.fail(f"timed out after {timeout} s waiting for {what}")


class Emulator:
    """``ros2 run tentacle_sim bus_emulator`` in a session (and process group) of its own."""

    def __init__(self, tmp_path: Path, *params: str):
        self.link = tmp_path / "bus"
        self.log_path = tmp_path / "bus_emulator.log"
        ros2 = shutil.which("ros2") or str(Path(sys.prefix) / "bin" / "ros2")
        with open(self.log_path, "wb") as log:
            self.proc = subprocess.Popen([ros2, "run", "tentacle_sim", "bus_emulator", "--ros-args",
                                          "-r", "__ns:=/emulator_node_test", "-p", f"link:={self.link}",
                                          *params], stdout=log, stderr=subprocess.STDOUT, cwd=REPO,
                                         start_new_session=True)
        self.child = None

    def output(self) -> str:
        return self.log_path.read_text(errors="replace")

    def wait_ready(self):
        """Waits for the node's start-up; returns its (chain, bus) child processes."""
        # its last line at start: the node spins from here on
        wait_for(lambda: "true_joint_states at" in self.output() or self.proc.poll() is not None, 30,
                 "the emulator's start-up")
        assert self.proc.poll() is None, self.output()
        self.children = [Proc(wait_for(lambda: self._child(module), 15, f"bus_emulator's child {module}"))
                         for module in ("tentacle_sim.chain_process", "tentacle_sim.bus_process")]
        return self.children

    def _child(self, module: str):
        for stat in Path("/proc").glob("[0-9]*/stat"):
            pid = int(stat.parent.name)
            st = _stat(pid)
            if st is None or st[1] != self.proc.pid:
                continue
            try:
                if module.encode() in Path(f"/proc/{pid}/cmdline").read_bytes():
                    return pid
            except OSError:
                continue
        return None

    children = ()

    def close(self):
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGCONT)
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        for proc in self.children:
            if not proc.gone():
                os.kill(proc.pid, signal.SIGCONT)
                os.kill(proc.pid, signal.SIGKILL)


@pytest.fixture
def emulator(tmp_path):
    made = []

    def make(*params):
        made.append(Emulator(tmp_path, *params))
        return made[-1]

    yield make
    for emu in made:
        emu.close()


def _attempts(op, n=5):
    """``op()`` -> (value, comm); the value of the first answered of ``n`` tries (a busy machine
    may miss one reply deadline of the test's own SDK), else None."""
    for _ in range(n):
        value, comm = op()
        if comm == COMM_SUCCESS:
            return value
    return None


def _open(link):
    port = PortHandler(str(link))
    assert port.openPort() and port.setBaudRate(1_000_000)
    return port, PacketHandler(2.0)


def test_the_bus_answers_while_the_node_is_stuck(emulator):
    """The node's interpreter stopped (as in an rclpy publish that blocks with the GIL held):
    the servos answer all the same."""
    emu = emulator()
    chain, bus = emu.wait_ready()
    port, ph = _open(emu.link)
    try:
        os.kill(emu.proc.pid, signal.SIGSTOP)
        try:
            wait_for(Proc(emu.proc.pid).stopped, 10, "the node stopped")
            for _ in range(20):
                assert _attempts(lambda: ph.ping(port, 1)[:2]) == 1020
                assert _attempts(lambda: ph.read1ByteTxRx(port, 2, 11)[:2]) == 3  # Operating Mode
        finally:
            os.kill(emu.proc.pid, signal.SIGCONT)
    finally:
        port.closePort()
    os.kill(emu.proc.pid, signal.SIGTERM)
    assert emu.proc.wait(20) == 0, emu.output()
    for proc in (chain, bus):
        wait_for(proc.gone, 15, f"bus_emulator's child {proc.pid} gone after SIGTERM")
    assert "Traceback" not in emu.output(), emu.output()


def test_ideal_chain_steps_in_a_child_and_the_bus_answers_while_it_is_stuck(emulator):
    emu = emulator()  # physical_chain '' (the default): the ideal model of the build
    child, bus = emu.wait_ready()
    port, ph = _open(emu.link)
    try:
        os.kill(child.pid, signal.SIGSTOP)  # a solve that never ends
        try:
            wait_for(child.stopped, 10, "the chain's child stopped")
            # the servos answer meanwhile: the bus thread waits for no solve
            assert _attempts(lambda: ph.ping(port, 2)[:2]) == 1020
            assert _attempts(lambda: (True, ph.write1ByteTxRx(port, 2, 64, 1)[0]))  # torque on
            assert _attempts(lambda: ph.read1ByteTxRx(port, 2, 64)[:2]) == 1
            assert _attempts(lambda: (True, ph.write4ByteTxRx(port, 2, 116, 2000)[0]))  # goal, ticks
            assert _attempts(lambda: ph.read4ByteTxRx(port, 2, 116)[:2]) == 2000
            def there():  # the profile moves it there; every read meanwhile is answered
                position = _attempts(lambda: ph.read4ByteTxRx(port, 2, 132)[:2])
                assert position is not None, "the bus stopped answering while the chain was stuck"
                return position == 2000
            wait_for(there, 30, "ID 2 at its goal while the chain's solve is stuck")
            assert child.stopped()  # all along (a stopped process stays so until SIGCONT)
        finally:
            os.kill(child.pid, signal.SIGCONT)
        # the ideal model of the build (the design itself): I = direction T R^A / k_t
        design = TendonDesign.from_yaml(DESIGN)
        theta = 2000 * 2 * math.pi / ct.TICKS_PER_REV
        spec = ct.model_spec("XM430-W350")
        tension = float(solve(design, [0.0, theta]).tension[1])
        assert tension > 1.0
        expected = tension * float(design.winch_radii[1]) / spec.torque_constant_nm_per_a / spec.current_unit_a

        def current():
            raw = _attempts(lambda: ph.read2ByteTxRx(port, 2, 126)[:2])
            raw = raw - (1 << 16) if raw is not None and raw & 0x8000 else raw
            return raw is not None and abs(raw - expected) <= 1.0
        wait_for(current, 15, f"Present Current of ID 2 at the ideal model's {expected:.1f} units")
    finally:
        port.closePort()

    emu.proc.kill()  # SIGKILL: no close() runs; the children must not outlive it
    emu.proc.wait()
    for proc in (child, bus):
        wait_for(proc.gone, 15, f"bus_emulator's child {proc.pid} gone after the node was killed")


@pytest.mark.parametrize("chain", ["", str(CHAIN)], ids=["ideal", "physical"])
def test_ctrl_c_stops_the_emulator_and_its_chain_child_silently(emulator, chain):
    emu = emulator("-p", f"physical_chain:={chain or repr('')}")
    children = emu.wait_ready()
    os.killpg(emu.proc.pid, signal.SIGINT)  # Ctrl-C: the whole foreground process group
    assert emu.proc.wait(20) == 0, emu.output()
    for proc in children:
        wait_for(proc.gone, 15, f"bus_emulator's child {proc.pid} gone after Ctrl-C")
    assert "Traceback" not in emu.output() and "KeyboardInterrupt" not in emu.output(), emu.output()
    assert not os.path.lexists(emu.link)

"""Fixtures for tests that run real ROS 2 nodes in real processes (every package uses these).

* Each pytest process (each pytest-xdist worker too) gets its own ROS_DOMAIN_ID and
  localhost-only discovery, so test runs and workers side by side never hear each other.
* ``launch(pkg, exe, *args)`` starts ``ros2 run pkg exe args...`` as a child process,
  logs its output to a file, and stops it (SIGINT, then SIGTERM, then SIGKILL) at teardown.
* ``ros`` is an rclpy node spinning in a background thread, with ``ros.wait_for`` to poll
  a condition with a timeout: tests wait for discovery and data, they never sleep and hope.

rclpy is imported lazily, so the pure-Python packages' tests do not need it.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent


def _isolate_this_process() -> None:
    """A ROS domain and a TENTAMORPH_HOME of this pytest process's own.

    Under pytest-xdist every worker is a process that inherits the controller's environment,
    so the controller picks a base domain (from its pid) and worker ``gwK`` takes base + K:
    the workers' nodes never hear each other, and runs side by side on one machine differ
    by their pids. Fast DDS needs a domain ID below 233 (its port formula); we use 1..200.
    Outputs (homing offsets, calibrations) of every node a test starts go to a scratch
    folder per worker, never into the user's ~/.ros/tentamorph (tentacle_model.paths).
    """
    import tempfile

    worker = os.environ.get("PYTEST_XDIST_WORKER")           # gw0, gw1, ... or unset
    if worker is None:
        os.environ.setdefault("TENTAMORPH_TEST_LOCKS", tempfile.mkdtemp(prefix="tentamorph_test_locks_"))
        os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
        os.environ.setdefault("TENTAMORPH_HOME", tempfile.mkdtemp(prefix="tentamorph_home_"))
        os.environ.setdefault("TENTAMORPH_TEST_DOMAIN_BASE", os.environ["ROS_DOMAIN_ID"])
    else:
        base = int(os.environ.get("TENTAMORPH_TEST_DOMAIN_BASE", 1 + os.getpid() % 100))
        os.environ["ROS_DOMAIN_ID"] = str(1 + (base - 1 + int(worker.lstrip("gw"))) % 200)
        os.environ["TENTAMORPH_HOME"] = tempfile.mkdtemp(prefix=f"tentamorph_home_{worker}_")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    # the nodes' transports, as the bring-up runner gives them (images over shared memory)
    os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(REPO / "src" / "tentacle_bringup" / "config" / "fastdds.xml"))


_isolate_this_process()


def pytest_configure(config):
    config.addinivalue_line("markers", "alone: the test needs the machine to itself (no other test runs "
                                       "meanwhile, in any worker); see the `machine` fixture")


@pytest.fixture(autouse=True)
def machine(request):
    """Tests share the machine, except one marked ``alone``, which waits for the others to
    finish and keeps new ones waiting until it is done (a readers-writer lock over the
    xdist workers: flock on two files of the controller's TENTAMORPH_TEST_LOCKS folder).

    The turnstile gives the waiting ``alone`` test precedence: without it the workers' shared
    locks, taken one after another, could keep it waiting for ever.
    """
    import fcntl

    folder = Path(os.environ["TENTAMORPH_TEST_LOCKS"])
    alone = request.node.get_closest_marker("alone") is not None
    with open(folder / "turnstile", "a") as turnstile, open(folder / "machine", "a") as shared:
        fcntl.flock(turnstile, fcntl.LOCK_EX)
        try:
            fcntl.flock(shared, fcntl.LOCK_EX if alone else fcntl.LOCK_SH)
        finally:
            if not alone:
                fcntl.flock(turnstile, fcntl.LOCK_UN)
        try:
            yield
        finally:
            fcntl.flock(shared, fcntl.LOCK_UN)
            if alone:
                fcntl.flock(turnstile, fcntl.LOCK_UN)


def ros2_executable() -> str:
    found = shutil.which("ros2") or str(Path(sys.prefix) / "bin" / "ros2")
    if not os.path.exists(found):
        raise RuntimeError("no ros2 command: run tools/setup.sh")
    return found


class NodeProcess:
    """A node started with ``ros2 run``; output goes to ``log_path``."""

    def __init__(self, package: str, executable: str, args, log_path: Path, env=None):
        self.command = [ros2_executable(), "run", package, executable, *map(str, args)]
        self.log_path = log_path
        self._log = open(log_path, "wb")
        self.proc = subprocess.Popen(self.command, stdout=self._log, stderr=subprocess.STDOUT,
                                     env={**os.environ, **(env or {})}, cwd=REPO)

    def output(self) -> str:
        if not self._log.closed:  # after stop() the file is complete and closed
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, sig=signal.SIGINT, timeout: float = 10.0) -> int:
        """Stop the node as a user would (Ctrl-C by default); escalate if it hangs."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.terminate()
                try:
                    self.proc.wait(5)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait()
        self._log.close()
        return self.proc.returncode


@pytest.fixture
def launch(tmp_path):
    started: list[NodeProcess] = []

    def start(package: str, executable: str, *args, env=None) -> NodeProcess:
        log = tmp_path / f"{executable}-{len(started)}.log"
        proc = NodeProcess(package, executable, args, log, env)
        started.append(proc)
        return proc

    yield start
    for proc in started:
        proc.stop()


class RosHarness:
    """An rclpy node spun in a background thread, for a test to talk to the graph."""

    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(f"test_harness_{os.getpid()}", context=self.context)
        # One thread: the test's callbacks only append a message, so a thread pool adds a hand-off
        # per message under the GIL and nothing a test needs.
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        try:
            self.executor.spin()
        except Exception as exc:  # kept: a test waiting on messages must say why none come
            self.spin_error = exc

    spin_error = None

    def wait_for(self, condition, timeout: float = 15.0, what: str = "condition", interval: float = 0.01):
        """Poll ``condition()`` until truthy; fail the test with ``what`` after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = condition()
            if value:
                return value
            if not self._thread.is_alive():
                pytest.fail(f"the test's executor stopped ({self.spin_error!r}) while waiting for {what}")
            time.sleep(interval)
        pytest.fail(f"timed out after {timeout} s waiting for {what}")

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()
        self._thread.join(timeout=5)


@pytest.fixture
def ros():
    harness = RosHarness()
    yield harness
    harness.close()


# --- fixtures several packages share --------------------------------------------------------
@pytest.fixture
def paper_design():
    """The paper's initial design (config/designs/paper_initial.yaml) as a TendonDesign."""
    from tentacle_model import TendonDesign

    return TendonDesign.from_yaml(REPO / "config" / "designs" / "paper_initial.yaml")


class SdkBus:
    """A BusEmulator and a dynamixel-sdk PortHandler/PacketHandler opened on its pty."""

    def __init__(self, emulator, host_baud: int):
        from dynamixel_sdk import PacketHandler, PortHandler

        self.emu = emulator
        self.port_path = emulator.open()
        self.port = PortHandler(self.port_path)
        assert self.port.openPort() and self.port.setBaudRate(host_baud)
        self.ph = PacketHandler(2.0)

    def close(self):
        if self.port.is_open:
            self.port.closePort()
        self.emu.close()


@pytest.fixture
def sdk_bus():
    """``make(ids=(1, 2), baudrate=1_000_000, host_baud=None, **emulator_kwargs)``: an emulated
    bus (tentacle_sim) on a real pty with the real dynamixel-sdk opened on it; closed at teardown."""
    from tentacle_sim.emulator import BusEmulator

    opened = []

    def make(ids=(1, 2), baudrate=1_000_000, host_baud=None, **kwargs):
        bus = SdkBus(BusEmulator(ids, baudrate=baudrate, **kwargs), host_baud or baudrate)
        opened.append(bus)
        return bus

    yield make
    for bus in opened:
        bus.close()


# --- policies that fail, for the fault tests of the policy node and the experiment ---------
FAILING_POLICY_KINDS = ("nan", "shape", "raise", "once")


def _failing_module(kind: str, inner):
    """A TorchScript policy that passes the loader's probe (its first call, a zero
    observation) and then fails: ``nan`` returns NaN, ``shape`` one action too many, ``raise``
    raises (torch.jit.Error) on every later call, ``once`` raises on its second call only (the
    first real one) and is ``inner`` otherwise."""
    import torch

    class Failing(torch.nn.Module):
        def __init__(self, code: int, inner):
            super().__init__()
            self.code, self.inner, self.calls = code, inner, 0

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            self.calls += 1
            out = self.inner(obs)
            if self.calls == 1 or (self.code == 3 and self.calls != 2):
                return out
            if self.code == 0:
                return out * float("nan")
            if self.code == 1:
                return torch.cat([out, out[:, :1]], dim=1)
            raise RuntimeError("failing policy: raised, as it was made to")

    return torch.jit.script(Failing(FAILING_POLICY_KINDS.index(kind), inner))


@pytest.fixture
def failing_policy(tmp_path):
    """``failing_policy(kind, base="e2_stage1_direct")`` -> the directory of a copy of policy
    ``base`` (same design and metadata, name ``failing_<kind>``) whose module fails as
    :func:`_failing_module` says."""
    def make(kind: str, base: str = "e2_stage1_direct") -> Path:
        import json

        import torch
        from tentacle_model.paths import POLICY_FILE, POLICY_WEIGHTS_FILE
        from tentacle_policy.artifact import resolve_policy

        src, out = resolve_policy(base), tmp_path / f"failing_{kind}"
        out.mkdir()
        meta = json.loads((src / POLICY_FILE).read_text())
        meta["name"] = f"failing_{kind}"
        (out / POLICY_FILE).write_text(json.dumps(meta))
        inner = torch.jit.load(str(src / POLICY_WEIGHTS_FILE), map_location="cpu")
        _failing_module(kind, inner).save(str(out / POLICY_WEIGHTS_FILE))
        return out
    return make

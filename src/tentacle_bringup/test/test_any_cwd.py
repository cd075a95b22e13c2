"""Every node and console script runs from any working directory (tentacle_model.paths).

Each test starts real processes (``ros2 run``, or the console script itself) with a fresh
``tempfile.TemporaryDirectory`` as the working directory, so nothing can be found through a
relative ``config/...`` of the repository: the shipped defaults must come from the share
directories (ament index). It checks that each node comes up (its topics on the graph, its
data), that each console script prints its help or does its default job, that outputs go
where paths.user_output_dir says ($TENTAMORPH_HOME, here a temporary one, or the working
directory's bags/), and that no file in a share directory was created or modified. Every
node is stopped by PID with SIGTERM and must be gone, with exit code 0.
"""
from __future__ import annotations

import hashlib
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from tentacle_bringup.runner import ros2_executable

PACKAGES = ("tentacle_model", "tentacle_ros", "tentacle_driver", "tentacle_vision", "tentacle_sim", "tentacle_policy",
            "tentacle_bringup", "tentacle_codesign")
NODES = {"sim_node", "bus_emulator", "driver_node", "joint_estimator", "render_publisher", "policy_node",
         "recorder"}


def share_snapshot() -> dict[str, tuple[int, str]]:
    """{path: (mtime ns, sha256)} of every file under our packages' share directories."""
    out = {}
    for pkg in PACKAGES:
        for root, _dirs, files in os.walk(Path(sys.prefix) / "share" / pkg):
            for name in files:
                path = os.path.join(root, name)
                out[path] = (os.stat(path).st_mtime_ns, hashlib.sha256(Path(path).read_bytes()).hexdigest())
    return out


def share_changes(before: dict, after: dict) -> list[str]:
    """Files created, deleted, or rewritten with other content. (A colcon build run meanwhile
    rewrites files with the same content: a new mtime alone is not a node writing there.)"""
    return sorted(p for p in set(before) | set(after)
                  if p not in before or p not in after or before[p][1] != after[p][1])


def live(pid: int) -> bool:
    """A process with this PID exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_bytes().rsplit(b")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != b"Z"


class Node:
    """``ros2 run PKG EXE ARGS`` in ``cwd``, its output in a log file; stopped by PID."""

    def __init__(self, cwd: Path, logs: Path, package: str, executable: str, *args: str):
        self.name = executable
        self.log_path = logs / f"{executable}.log"
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen([ros2_executable(), "run", package, executable, *args], cwd=cwd,
                                     stdout=self._log, stderr=subprocess.STDOUT)

    def output(self) -> str:
        return self.log_path.read_text(errors="replace")

    def stop(self) -> int | str:
        """SIGTERM to the node's PID (ros2 run execs, so it is the node); it must be gone.
        Returns the exit code, or what went wrong: never raises, so that a caller stopping
        several nodes stops every one of them before it fails."""
        pid = self.proc.pid
        if self.proc.poll() is None:
            os.kill(pid, signal.SIGTERM)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
                self._log.close()
                return f"ignored SIGTERM for 15 s (pid {pid}, killed)"
        self._log.close()
        return f"pid {pid} still there after SIGTERM" if live(pid) else self.proc.returncode


@pytest.fixture
def elsewhere(monkeypatch, tmp_path):
    """A fresh working directory outside the repository, a temporary TENTAMORPH_HOME (the
    started processes inherit it), and the share directories unchanged at the end."""
    before = share_snapshot()
    with tempfile.TemporaryDirectory(prefix="tentamorph_cwd_") as cwd:
        home = Path(cwd).parent / (Path(cwd).name + "_home")
        monkeypatch.setenv("TENTAMORPH_HOME", str(home))
        monkeypatch.chdir(tmp_path)  # this process too stays out of the repository
        try:
            yield Path(cwd), home
        finally:
            shutil.rmtree(home, ignore_errors=True)
    changed = share_changes(before, share_snapshot())
    assert not changed, f"files created or modified in share directories: {changed[:10]}"


def test_every_node_starts_from_another_directory(elsewhere, ros, tmp_path):
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger

    from tentacle_driver import config as driver_config
    from tentacle_interfaces.contract import qos_profile

    cwd, home = elsewhere
    assert not (cwd / "config").exists()
    shipped = driver_config.resolve(driver_config.DEFAULT_CONFIG)
    assert shipped.is_relative_to(Path(sys.prefix) / "share" / "tentacle_driver")
    # The driver gets a copy of the shipped config in the working directory, given relative
    # (rule step 2; its design still comes from the share), with the SDK's default latency
    # timer as the other driver tests: the shipped 4 ms (10 ms reply timeouts) is overrun by
    # a loaded two-core machine, and a driver whose start-up finds no servo exits.
    text = shipped.read_text()
    assert text.count("usb_latency_timer_ms: 4 ") == 1
    (cwd / "rig.yaml").write_text(text.replace("usb_latency_timer_ms: 4 ", "usb_latency_timer_ms: 16 "))
    # a homing file from an earlier ~/home: the driver applies it over its config
    homing = driver_config.save_homing(cwd / "rig.yaml", driver_config.load(shipped), [-512, -1024])
    assert homing == home / "driver" / "rig.homing.yaml"

    def run(pkg, exe, ns, *params):
        args = ["--ros-args", "-r", f"__ns:={ns}"] + [a for p in params for a in ("-p", p)]
        node = Node(cwd, tmp_path, pkg, exe, *args)
        nodes.append(node)
        return node

    nodes: list[Node] = []
    try:
        # every node with its defaults (only what a run must say: the emulator's link, the driver's
        # port); the driver first, alone, as its bus set-up is timed
        link = cwd / "bus"
        run("tentacle_sim", "bus_emulator", "/cwd_rig", f"link:={link}")
        ros.wait_for(link.exists, 30, "the emulator's pty link")
        driver = run("tentacle_driver", "driver_node", "/cwd_rig", f"port:={link}", "config:=rig.yaml")
        node = ros.node

        def alive():
            dead = [n.name for n in nodes if n.proc.poll() is not None]
            if dead:
                pytest.fail(f"exited: {dead}\n" + "\n".join(f"--- {n.name}:\n{n.output()}" for n in nodes
                                                            if n.name in dead))
            return True

        # the driver drives the emulated servos (at ticks 0) with the homing file's zero offsets
        states = []
        node.create_subscription(JointState, "/cwd_rig/winch_states", states.append, qos_profile("winch_states"))
        both = ["winch_1", "winch_2"]  # a cycle lists the servos read in it: on a loaded machine one may miss
        ros.wait_for(lambda: alive() and any(list(m.name) == both for m in states), 30, "winch_states from the driver")
        reading = next(m for m in reversed(states) if list(m.name) == both)
        expected = [512 * 2 * math.pi / 4096, 1024 * 2 * math.pi / 4096]  # rad: -(0 - zero_offset) ticks
        assert max(abs(a - b) for a, b in zip(reading.position, expected)) < 2e-3, reading.position
        assert f"zero offsets [-512, -1024] ticks from {homing}" in driver.output()

        run("tentacle_sim", "sim_node", "/cwd_sim")
        run("tentacle_sim", "render_publisher", "/cwd_cam")
        run("tentacle_vision", "joint_estimator", "/cwd_cam", "allow_emulated_calibration:=true")  # rendered frames
        run("tentacle_policy", "policy_node", "/cwd_pol")
        run("tentacle_policy", "recorder", "/cwd_pol")
        published = {  # topic -> the node that must advertise it
            "/cwd_sim/joint_states": "sim_node", "/cwd_rig/true_joint_states": "bus_emulator",
            "/cwd_rig/winch_states": "driver_node", "/cwd_cam/image_raw": "render_publisher",
            "/cwd_cam/joint_states": "joint_estimator", "/cwd_pol/winch_commands": "policy_node"}
        ros.wait_for(lambda: alive() and all(node.count_publishers(t) > 0 for t in published), 60,
                     f"every node advertising its topic ({published})")

        # ~/home writes the homing file again, not the shipped config
        client = node.create_client(Trigger, "/cwd_rig/driver_node/home")
        assert client.wait_for_service(timeout_sec=10)
        answers = []

        def homed_once():  # homing refuses while a servo's last read failed (load): ask again
            future = client.call_async(Trigger.Request())
            ros.wait_for(future.done, 10, "the homing service")
            answers.append(future.result().message)
            return future.result().success

        ros.wait_for(homed_once, 30, "a successful ~/home", interval=0.5)
        assert str(homing) in answers[-1], answers
        homed, found = driver_config.load_homed(cwd / "rig.yaml")
        assert found == homing and [w.zero_offset for w in homed.winches] == [0, 0]
        assert driver_config.load_homed(shipped)[1] is None and shipped.read_text() == text

        # the recorder's default output: bags/ of the working directory
        ros.wait_for(lambda: (cwd / "bags").is_dir() and any((cwd / "bags").iterdir()), 20,
                     "the recorder's bag in <cwd>/bags")
    finally:
        codes = {n.name: n.stop() for n in reversed(nodes)}
    assert set(codes) == NODES
    assert codes == dict.fromkeys(NODES, 0), "\n".join(f"--- {n.name}:\n{n.output()}" for n in nodes)


def console_scripts() -> list[tuple[str, Path]]:
    """(package, path) of every console script of our packages that is not a node."""
    return [(pkg, exe) for pkg in PACKAGES for exe in sorted((Path(sys.prefix) / "lib" / pkg).glob("*"))
            if exe.is_file() and os.access(exe, os.X_OK) and exe.name not in NODES]


def test_every_console_script_from_another_directory(elsewhere):
    cwd, home = elsewhere
    scripts = console_scripts()
    assert {"tentacle-model", "tentacle-vision-calibrate", "tentacle-experiment", "tentacle-codesign"} <= \
        {exe.name for _, exe in scripts}

    def run(*argv, timeout=120):
        return subprocess.run([str(a) for a in argv], cwd=cwd, capture_output=True, text=True, timeout=timeout)

    for pkg, exe in scripts:
        result = run(exe, "--help")
        assert result.returncode == 0 and "usage" in result.stdout.lower(), (pkg, exe.name, result.stderr)

    # default invocations: the shipped design, camera, tags and policies found through the share
    lib = Path(sys.prefix) / "lib"
    solved = run(lib / "tentacle_model" / "tentacle-model", "solve", "config/designs/paper_initial.yaml",
                 "--winch", "0.5", "0.5")
    assert solved.returncode == 0, solved.stderr
    rendered = run(lib / "tentacle_sim" / "tentacle-vision-render", "chain", "--angles", "0", "0", "0",
                   "--output", "straight.png")
    assert rendered.returncode == 0 and (cwd / "straight.png").is_file(), rendered.stderr
    calibrated = run(lib / "tentacle_vision" / "tentacle-vision-calibrate", "tags", "--image", "straight.png")
    assert calibrated.returncode == 0, calibrated.stderr
    assert (home / "vision" / "tag_calibration.yaml").is_file()  # outputs: $TENTAMORPH_HOME, not share
    built = run(lib / "tentacle_sim" / "emulation-build", "build", "--design", "config/designs/paper_initial.yaml",
                "--seed", "1", "--out", "build.yaml")
    assert built.returncode == 0 and (cwd / "build.yaml").is_file(), built.stderr
    dry = run(lib / "tentacle_bringup" / "tentacle-bringup", "emulated", "--dry-run")
    assert dry.returncode == 0 and "e2_stage1_rig" in dry.stdout, dry.stderr
    missing = run(lib / "tentacle_model" / "tentacle-model", "solve", "config/designs/no_such.yaml",
                  "--winch", "0", "0")
    assert missing.returncode == 2 and "tentacle_model share directory" in missing.stderr, missing.stderr
    assert sorted(p.name for p in cwd.iterdir()) == ["build.yaml", "straight.png"]

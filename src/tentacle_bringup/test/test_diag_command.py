"""`tentacle-diag`, the /diagnostics viewer, run as a real process against real publishers.

The test's own rclpy node (the `ros` harness) publishes DiagnosticArrays on /diagnostics as a
driver or an estimator would (the viewer is the thing under test; the graph's own statuses are
shown by test_rig_commands.py on the sim graph). Each run is `tentacle-diag` or `ros2 run
tentacle_bringup diag`, with stdout a file or a pipe (not a terminal: a block per refresh).
"""
from __future__ import annotations

import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from tentacle_bringup.runner import ros2_executable

BIN = Path(sys.prefix) / "bin"


def diag(*args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "tentacle-diag"), *args], capture_output=True, text=True, timeout=timeout)


def _status(name: str, level: int, message: str, values=()):
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    return DiagnosticStatus(level=bytes([level]), name=name, message=message, hardware_id="test",
                            values=[KeyValue(key=k, value=v) for k, v in values])


class Publisher:
    """Publishes an array of ``statuses()`` on /diagnostics every ``period`` s in a thread,
    stamped ``age_s`` s in the past (until stop())."""

    def __init__(self, ros, statuses, period: float = 0.2, age_s: float = 0.0):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.duration import Duration
        from tentacle_interfaces import contract

        self.ros, self.statuses, self.period = ros, statuses, period
        self.Array, self.back = DiagnosticArray, Duration(nanoseconds=int(age_s * 1e9))
        self.pub = ros.node.create_publisher(DiagnosticArray, "/diagnostics", contract.qos_profile("/diagnostics"))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.wait(self.period):
            msg = self.Array(status=self.statuses())
            msg.header.stamp = (self.ros.node.get_clock().now() - self.back).to_msg()
            self.pub.publish(msg)

    def stop(self):
        self._stop.set()
        self._thread.join(5)


@pytest.fixture
def publish(ros):
    started = []

    def start(statuses, **kwargs) -> Publisher:
        p = Publisher(ros, statuses, **kwargs)
        started.append(p)
        return p

    yield start
    for p in started:
        p.stop()


def test_once_prints_one_line_per_status_and_exits_1_on_an_error(publish):
    publish(lambda: [_status("rig: winch_1", 0, "ok", [("servo_id", "1"), ("temperature_c", "31")]),
                     _status("rig: winch_2", 2, "overload\nwinding further refused", [("servo_id", "2")])])
    publish(lambda: [_status("camera: tags", 1, "2 of 4 tags seen")], age_s=30.0)
    result = diag("--once", "--keys", "--period", "0.5")
    assert result.returncode == 1, result.stdout + result.stderr
    lines = result.stdout.splitlines()
    assert re.match(r"/diagnostics at \d\d:\d\d:\d\d: 3 status\(es\) \(", lines[0]), lines
    # sorted by name; the multi-line message on one line; the keys under their status
    assert lines[1] == lines[1].rstrip() and re.fullmatch(r"WARN   camera: tags: 2 of 4 tags seen  \((\d+\.\d) s\)",
                                                          lines[1]), lines
    assert 29.0 < float(re.search(r"\((\S+) s\)", lines[1]).group(1)) < 32.0, lines[1]  # age from the stamp
    assert re.fullmatch(r"OK     rig: winch_1: ok  \(0\.\d s\)", lines[2]), lines
    assert lines[3:5] == ["       servo_id = 1", "       temperature_c = 31"], lines
    assert re.fullmatch(r"ERROR  rig: winch_2: overload / winding further refused  \(0\.\d s\)", lines[5]), lines
    assert lines[6] == "       servo_id = 2", lines
    assert "tentacle-diag: 1 status(es) ERROR: rig: winch_2" in result.stderr
    assert "Traceback" not in result.stderr


def test_once_without_an_error_exits_0_and_shows_no_keys_unless_asked(publish):
    publish(lambda: [_status("rig: winch_1", 0, "ok", [("servo_id", "1")]), _status("policy", 1, "stale inputs")])
    result = subprocess.run([ros2_executable(), "run", "tentacle_bringup", "diag", "--once"], capture_output=True,
                            text=True, timeout=30)
    assert result.returncode == 0, result.stdout + result.stderr
    assert [line.split("  (")[0] for line in result.stdout.splitlines()[1:] if line] == [
        "WARN   policy: stale inputs", "OK     rig: winch_1: ok"], result.stdout


def test_live_view_prints_a_block_per_refresh_and_marks_a_silent_status_stale(ros, publish, launch):
    steady = publish(lambda: [_status("steady", 0, "alive")])
    once = publish(lambda: [_status("gone", 2, "about to leave")])
    view = launch("tentacle_bringup", "diag", "--period", "0.3", "--stale", "1")
    ros.wait_for(lambda: "ERROR  gone: about to leave" in view.output(), 20, "the status while it is sent")
    once.stop()  # "gone" is heard no more: STALE after 1 s, however bad it was
    ros.wait_for(lambda: re.search(r"^STALE  gone: about to leave", view.output(), re.M), 10, "gone shown STALE")
    ros.wait_for(lambda: view.output().count("\n\n") >= 3, 10, "more blocks")
    steady.stop()
    assert view.stop() == 0  # Ctrl-C ends the live view as a user leaves it: exit 0
    out = view.output()
    assert "\033[" not in out, "a screen clear written to a file"
    blocks = [b for b in out.split("\n\n") if b.startswith("/diagnostics at ")]
    assert len(blocks) >= 4, out
    last_seen = [b for b in blocks if "gone" in b][-1].splitlines()
    assert [line.split("  (")[0] for line in last_seen[1:]] == ["STALE  gone: about to leave", "OK     steady: alive"]
    assert "Traceback" not in out


def test_nothing_heard_and_bad_arguments_exit_with_a_message():
    result = diag("--once", "--timeout", "1")
    assert result.returncode == 1 and "Traceback" not in result.stderr, result.stderr
    assert result.stderr.strip() == ("tentacle-diag: nothing on /diagnostics within 1 s: is the graph running? "
                                     "tentacle-bringup rig (or sim, emulated)")
    for option, value in (("--period", "0"), ("--stale", "nan"), ("--timeout", "soon")):
        bad = diag(option, value)
        assert bad.returncode == 2, bad.stderr
        assert f"argument {option}: value: must be a finite number > 0 (s), got" in bad.stderr, bad.stderr


def test_sigterm_ends_the_viewer_without_a_traceback(launch, ros):
    view = launch("tentacle_bringup", "diag", "--period", "0.2")
    ros.wait_for(lambda: "no status yet" in view.output(), 20, "the first (empty) block")
    view.proc.send_signal(signal.SIGTERM)
    assert view.proc.wait(10) == 143
    assert "tentacle-diag: terminated" in view.output() and "Traceback" not in view.output()
    assert view.stop() == 143 and view.proc.poll() is not None

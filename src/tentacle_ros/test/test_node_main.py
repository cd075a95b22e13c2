"""tentacle_ros.node_main in real processes: a node that hangs on its way down is ended."""
import signal
import subprocess
import sys
import time

NODE = """
import sys, time
from rclpy.node import Node
from tentacle_ros.node_main import spin_node

class Slow(Node):
    def __init__(self):
        super().__init__("slow_%(mode)s")
        print("up", flush=True)

    def close(self):
        time.sleep(%(close_s)s)  # a recorder finishing a large bag: its own time, not counted

    def destroy_node(self):
        if "%(mode)s" == "hang":
            time.sleep(120)  # a middleware that does not let go
        super().destroy_node()

sys.exit(spin_node(Slow, "slow"))
"""


def _run(mode: str, close_s: float):
    proc = subprocess.Popen([sys.executable, "-c", NODE % {"mode": mode, "close_s": close_s}],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "up", proc.stderr.read()
        proc.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        out, err = proc.communicate(timeout=60)
        return proc.returncode, err, time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_a_node_that_hangs_after_sigterm_is_ended_with_its_stacks():
    code, err, _ = _run("hang", 0.0)
    assert code == 1, err
    assert "not stopped 10 s after SIGTERM" in err and "in destroy_node" in err, err


def test_a_long_close_is_not_cut_short():
    code, err, waited = _run("slow_close", 11.0)  # longer than STOP_GRACE_S, and not cut
    assert code == 0 and "not stopped" not in err and waited >= 11.0, (code, err)

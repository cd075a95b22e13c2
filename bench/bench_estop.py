"""Benchmark: e-stop latency of a running driver_node, end to end, on the emulated bus.

Three processes, as on the rig: the Protocol 2.0 bus emulator (two XM430s on a pty), ``ros2 run
tentacle_driver driver_node`` (active, 100 Hz loop) and this client, which calls
``~/estop`` and ``~/release`` (std_srvs/Trigger) in turn while the winches follow a sine.
The driver answers ``~/estop`` only after every servo's status packet acknowledged its
Torque Enable = 0, so the service round trip (request sent to answer received) bounds the
time from the request to torque off on the last servo. Printed: its median, p95 and max
over ``--trials``, and the share of trials whose answer said every servo was told.

Usage: .venv/bin/python bench/bench_estop.py [--trials 30]
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rclpy
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from tentacle_interfaces.contract import qos_profile

REPO = Path(__file__).resolve().parents[1]
EMULATOR = """
import os, sys
from tentacle_sim.emulator import BusEmulator
with BusEmulator((1, 2), baudrate=1_000_000) as emu:
    os.symlink(emu.port, sys.argv[1])
    print("ready", flush=True)
    sys.stdin.read()
"""


def call(node, client, timeout=5.0):
    t0 = time.monotonic()
    future = client.call_async(Trigger.Request())
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
    if not future.done():
        raise RuntimeError(f"{client.srv_name}: no answer in {timeout} s")
    return time.monotonic() - t0, future.result()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=30)
    args = ap.parse_args()
    rclpy.init()
    with tempfile.TemporaryDirectory() as tmp:
        link = os.path.join(tmp, "bus")
        emu = subprocess.Popen([sys.executable, "-c", EMULATOR, link], stdin=subprocess.PIPE,
                               stdout=subprocess.PIPE, text=True)
        driver = None
        try:
            assert emu.stdout.readline().strip() == "ready", "the emulator did not start"
            driver = subprocess.Popen([str(REPO / ".venv/bin/ros2"), "run", "tentacle_driver", "driver_node",
                                       "--ros-args", "-r", "__ns:=/tentacle", "-p", f"port:={link}",
                                       "-p", "require_homing:=false"], start_new_session=True,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            node = rclpy.create_node("bench_estop")
            estop = node.create_client(Trigger, "/tentacle/driver_node/estop")
            release = node.create_client(Trigger, "/tentacle/driver_node/release")
            commands = node.create_publisher(JointState, "/tentacle/winch_commands", qos_profile("winch_commands"))
            if not (estop.wait_for_service(timeout_sec=30) and release.wait_for_service(timeout_sec=10)):
                raise RuntimeError("driver_node did not offer ~/estop and ~/release")
            time.sleep(1.0)  # active by now (autostart)
            times, told = [], 0
            for k in range(args.trials):
                t_end = time.monotonic() + 0.4 + 0.2 * (k % 3)  # moving when the e-stop comes
                while time.monotonic() < t_end:
                    a = 0.5 * np.sin(3 * time.monotonic())
                    commands.publish(JointState(name=["winch_1", "winch_2"], position=[a, -a]))
                    rclpy.spin_once(node, timeout_sec=0.01)
                dt, answer = call(node, estop)
                times.append(dt)
                told += "ID 1 torque off; ID 2 torque off" in answer.message
                time.sleep(0.1)
                call(node, release)
            ms = np.array(times) * 1e3
            print(f"E-stop latency, driver_node active at 100 Hz, 2 emulated XM430 at 1 Mbps, {args.trials} trials")
            print("| service round trip median (ms) | p95 (ms) | max (ms) | every servo told |")
            print("|---|---|---|---|")
            print(f"| {np.median(ms):.1f} | {np.percentile(ms, 95):.1f} | {ms.max():.1f} | {told}/{args.trials} |")
        finally:
            if driver is not None:
                os.killpg(driver.pid, signal.SIGTERM)
                try:
                    driver.wait(15)
                except subprocess.TimeoutExpired:
                    os.killpg(driver.pid, signal.SIGKILL)
                    driver.wait()
            emu.stdin.close()
            emu.wait(10)
            rclpy.try_shutdown()


if __name__ == "__main__":
    main()

"""Benchmark: the driver's control loop on the emulated bus (two XM430s), real dynamixel-sdk.

The emulator runs in its own process on a pty (as the `bus_emulator` tool does), so it
does not share the driver's interpreter; the driver runs `DriverCore` in `ControlLoop`,
the same loop thread `driver_node` uses, at the config's 100 Hz. A second thread sends
commands at random times (every 2-12 ms). Measured, per baud rate:

* achieved loop rate and the period between cycle starts (median, p99, max);
* the bus time of a cycle (sync write + fast sync read);
* command-to-goal-write latency: from `set_command` (what the `winch_commands`
  callback calls) to the start of the SYNC_WRITE that carries it (commands superseded
  before a write are not counted).

Usage: .venv/bin/python bench/bench_driver.py [--seconds 10]
"""
from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from tentacle_driver import config as driver_config
from tentacle_driver.driver_core import ControlLoop, DriverCore
from tentacle_model.paths import DEFAULT_DRIVER

REPO = Path(__file__).resolve().parents[1]
EMULATOR = """
import os, sys, time
from tentacle_sim.emulator import BusEmulator
baud, link = int(sys.argv[1]), sys.argv[2]
with BusEmulator((1, 2), baudrate=baud) as emu:
    os.symlink(emu.port, link)
    print("ready", flush=True)
    sys.stdin.read()  # until the bench closes our stdin
"""


def percentile(values, q):
    return float(np.percentile(values, q)) * 1e3 if len(values) else float("nan")


def run(baud: int, seconds: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        link = os.path.join(tmp, "bus")
        emu = subprocess.Popen([sys.executable, "-c", EMULATOR, str(baud), link], stdin=subprocess.PIPE,
                               stdout=subprocess.PIPE, text=True)
        try:
            assert emu.stdout.readline().strip() == "ready"
            cfg = driver_config.load(REPO / DEFAULT_DRIVER)
            cfg = driver_config.dataclasses.replace(cfg, port=link, baudrate=baud, command_timeout=5.0)
            core = DriverCore(cfg, [[-6.0, 6.0], [-6.0, 6.0]], [0.01, 0.01])
            core.open()
            latencies, busy = [], []
            seen = [None]

            def on_cycle(readings, start):
                busy.append(time.monotonic() - start)
                t_cmd = core.last_write_command_time
                if t_cmd is not None and t_cmd != seen[0]:
                    seen[0] = t_cmd
                    latencies.append(core.last_write_time - t_cmd)

            loop = ControlLoop(core, on_cycle)
            stop = threading.Event()

            def commander():
                rng = random.Random(1)
                while not stop.is_set():
                    a = 0.5 * np.sin(time.monotonic())
                    core.set_command(["winch_1", "winch_2"], [a, -a])
                    time.sleep(rng.uniform(0.002, 0.012))

            sender = threading.Thread(target=commander, daemon=True)
            loop.start()
            sender.start()
            time.sleep(seconds)
            stop.set()
            loop.stop()
            fast = core.use_fast_read
            core.shutdown()
        finally:
            emu.stdin.close()
            emu.wait(5)
    starts = np.array(loop.starts[5:])  # skip the start-up cycles
    periods = np.diff(starts)
    return {
        "baud": baud, "read": "fast sync read" if fast else "sync read",
        "rate": (len(starts) - 1) / (starts[-1] - starts[0]),
        "p50": percentile(periods, 50), "p99": percentile(periods, 99), "max": float(periods.max()) * 1e3,
        "busy50": percentile(busy, 50), "busy99": percentile(busy, 99),
        "lat50": percentile(latencies, 50), "lat99": percentile(latencies, 99), "n": len(periods),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="per baud rate")
    args = parser.parse_args()
    rows = [run(baud, args.seconds) for baud in (1_000_000, 57_600)]
    print(f"Driver control loop, 2 emulated XM430-W350, target 100 Hz, {args.seconds:g} s per row "
          f"({os.cpu_count()} CPUs)\n")
    print("| baud | read | loop rate (Hz) | period median (ms) | period p99 (ms) | period max (ms) "
          "| bus time median / p99 (ms) | command -> goal write median / p99 (ms) | cycles |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['baud']:,} | {r['read']} | {r['rate']:.1f} | {r['p50']:.2f} | {r['p99']:.2f} | {r['max']:.2f} "
              f"| {r['busy50']:.2f} / {r['busy99']:.2f} | {r['lat50']:.2f} / {r['lat99']:.2f} | {r['n']} |")


if __name__ == "__main__":
    main()

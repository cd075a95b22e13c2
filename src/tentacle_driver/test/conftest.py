"""Fixtures: the rig's DriverCore on a port (the emulated bus on a pty, ``sdk_bus``, is the
root conftest's)."""
from pathlib import Path

import pytest

from tentacle_driver import config as driver_config
from tentacle_driver.driver_core import DriverCore

REPO = Path(__file__).resolve().parents[3]
LIMITS = [[-3.0, 3.0], [-2.0, 2.0]]  # rad, the winch limits the tests drive within
RADII = [0.01, 0.01]  # m, R^A of the rig's winches (config/designs/paper_initial.yaml)


@pytest.fixture
def rig_core():
    """``make(port, zeros, directions=(1, -1), **overrides)``: a DriverCore for the rig's config
    (config/driver/xm430_rig.yaml) on ``port``, with those zero offsets (ticks) and winding
    senses, its log lines kept in ``core.log_lines``; its port is closed at teardown."""
    made = []

    def make(port, zeros, directions=(1, -1), **overrides):
        cfg = driver_config.load(REPO / "config/driver/xm430_rig.yaml").with_zero_offsets(zeros)
        cfg = driver_config.dataclasses.replace(cfg, winches=tuple(
            driver_config.dataclasses.replace(w, direction=d) for w, d in zip(cfg.winches, directions)))
        overrides.setdefault("command_timeout", 5.0)  # the watchdog has its own test
        overrides.setdefault("usb_latency_timer_ms", 16.0)  # the SDK's default: 34 ms reply timeout
        cfg = driver_config.dataclasses.replace(cfg, port=str(port), **overrides)
        log = []
        core = DriverCore(cfg, LIMITS, RADII, log=lambda level, msg: log.append((level, msg)))
        core.log_lines = log
        made.append(core)
        return core

    yield make
    for core in made:
        if core.port is not None:
            core.port.closePort()

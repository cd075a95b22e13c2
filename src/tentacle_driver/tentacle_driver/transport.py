"""The SDK's port and packet handler as the driver uses them: measured round trips, and a
reply timeout set from them.

The SDK waits ``bytes × byte time + 2 × LATENCY_TIMER + 2`` ms for a status packet, with a
module constant of 16 ms. The driver's wait is instead

    bytes × byte time + reply wait,
    reply wait = max(floor, min(REPLY_WAIT_MAX_MS, RTT_MARGIN × p99))

with floor = 2 × latency timer + 2 ms (the U2D2's FTDI latency timer, read from sysfs at
configure, :func:`read_latency_timer_ms`; the config's ``usb_latency_timer_ms`` where the port
has none, e.g. a pty) and p99 the 99th percentile of the last :data:`RTT_WINDOW` measured round trips
(each transaction that got its status packet, from just before its instruction is written
to its status packet read; :data:`RTT_MIN_SAMPLES` needed, else the floor alone). On the rig
the round trips are a millisecond or two, so the floor rules; on a host busy enough to
stretch them (the emulated bus on a loaded machine), the wait grows with them instead of
calling a servo that answers late "not answering", up to :data:`REPLY_WAIT_MAX_MS` so that a
servo that is really gone costs a bounded wait per try.
"""
from __future__ import annotations

import collections
import os
import select
import time
from pathlib import Path

import numpy as np
from dynamixel_sdk import COMM_SUCCESS, PortHandler, Protocol2PacketHandler

RTT_WINDOW = 1000         # round trips the statistics cover (10 s of the 100 Hz cycle's reads)
RTT_MIN_SAMPLES = 20      # fewer than this: the floor alone
RTT_MARGIN = 2.0          # reply wait = this × the p99 round trip, when above the floor
REPLY_WAIT_MAX_MS = 50.0  # ms; the measured figure never raises the wait above this


def reply_floor_ms(latency_timer_ms: float) -> float:
    """The configured reply wait, ms: twice the U2D2's latency timer plus 2 ms (the SDK's rule)."""
    return 2.0 * latency_timer_ms + 2.0


SYSFS = "/sys"


def latency_timer_file(port_path: str, sysfs: str = SYSFS) -> Path:
    """Where Linux keeps the latency timer of the USB serial adapter behind ``port_path``
    (``/dev/u2d2`` or ``/dev/serial/by-id/...`` resolved to its ``ttyUSBn``)."""
    return Path(sysfs, "bus", "usb-serial", "devices", os.path.basename(os.path.realpath(port_path)),
                "latency_timer")


def read_latency_timer_ms(port_path: str, sysfs: str = SYSFS) -> int | None:
    """The FTDI latency timer of the port's adapter, ms (the kernel's default is 16), or None
    when the port has none (a pseudo-terminal, a native UART, not Linux)."""
    try:
        return int(latency_timer_file(port_path, sysfs).read_text().strip())
    except (OSError, ValueError):
        return None


def check_latency_timer(port_path: str, latency_ms: int, cycle_s: float, sysfs: str = SYSFS) -> None:
    """Raise ValueError naming the fix when a status packet may wait longer than a cycle.

    The adapter holds received bytes up to its latency timer before it sends them over USB,
    so each read of a cycle may wait 2 × latency + 2 ms (:func:`reply_floor_ms`); with the
    kernel's default of 16 ms that is 34 ms against the 10 ms of a 100 Hz cycle.
    """
    if reply_floor_ms(latency_ms) > cycle_s * 1e3:
        f = latency_timer_file(port_path, sysfs)
        raise ValueError(
            f"port {port_path}: its USB serial adapter's latency timer is {latency_ms} ms ({f}), so a status "
            f"packet may wait {reply_floor_ms(latency_ms):g} ms, longer than the {cycle_s * 1e3:g} ms control "
            f"cycle; install the udev rule config/udev/99-tentamorph-u2d2.rules (docs/real-rig.md), or for "
            f"this session: echo 1 | sudo tee {f}")


class RoundTrips:
    """The last :data:`RTT_WINDOW` transaction round trips (s) and the reply wait they give (ms).

    :meth:`add` and :meth:`update` belong to the thread that uses the bus; ``stats`` and
    ``wait_ms`` are replaced whole, so another thread (diagnostics) reads them as they are.
    """

    def __init__(self, floor_ms: float):
        self.floor_ms = float(floor_ms)
        self.wait_ms = self.floor_ms
        self.stats = None  # (p50, p99) ms of the round trips at the last update; None before any
        self._times = collections.deque(maxlen=RTT_WINDOW)
        self._added = 0

    def add(self, seconds: float) -> None:
        self._times.append(seconds)
        self._added += 1

    def update(self) -> float:
        """Recompute the statistics and the reply wait (module docstring); returns the wait, ms."""
        if self._added:
            self._added = 0
            p50, p99 = np.percentile(np.fromiter(self._times, float), (50, 99)) * 1e3
            self.stats = (float(p50), float(p99))
        measured = 0.0
        if self.stats is not None and len(self._times) >= RTT_MIN_SAMPLES:
            measured = min(REPLY_WAIT_MAX_MS, RTT_MARGIN * self.stats[1])
        self.wait_ms = max(self.floor_ms, measured)
        return self.wait_ms


class BusPort(PortHandler):
    """The SDK's port with the reply wait of :class:`RoundTrips` in place of its constant, and
    a read that sleeps until bytes come.

    The SDK polls ``readPort`` in a loop until its status packet is in or its timeout passed,
    and the port reads without blocking: the driver spun a core for every reply it waited
    for, which on a busy host is CPU taken from whoever must answer (the emulator's process).
    """

    def __init__(self, port_name: str, reply_wait_ms: float):
        super().__init__(port_name)
        self.reply_wait_ms = reply_wait_ms

    def setPacketTimeout(self, packet_length):  # noqa: N802 (SDK API)
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = self.tx_time_per_byte * packet_length + self.reply_wait_ms

    def readPort(self, length):  # noqa: N802 (SDK API)
        data = self.ser.read(length)
        if not data:
            left_ms = self.packet_timeout - self.getTimeSinceStart()  # 0 once the SDK saw it time out
            if left_ms > 0:
                select.select([self.ser.fd], [], [], left_ms / 1000.0)
                data = self.ser.read(length)
        return data


class TimedPacketHandler(Protocol2PacketHandler):
    """Protocol 2.0 with each answered unicast transaction's round trip added to ``round_trips``
    (ping, read, write: every SDK call that waits for one status packet goes through
    ``txRxPacket``; group reads are timed by the driver)."""

    def __init__(self, round_trips: RoundTrips):
        self.round_trips = round_trips

    def txRxPacket(self, port, txpacket):  # noqa: N802 (SDK API)
        start = time.monotonic()
        rxpacket, result, error = super().txRxPacket(port, txpacket)
        if result == COMM_SUCCESS and rxpacket:  # (broadcasts and ACTION get no status packet)
            self.round_trips.add(time.monotonic() - start)
        return rxpacket, result, error

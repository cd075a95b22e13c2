"""Find Dynamixel servos on a bus: at which baud rate, with which ID, model and firmware.

Plain functions over dynamixel-sdk's ``PortHandler`` / ``PacketHandler`` (Protocol 2.0), for
``tentacle-driver`` (:mod:`tentacle_driver.setup_cli`) and for the driver to explain a silent
bus (:func:`mismatch_hint`). A servo hears only at its own Baud Rate(8), so a scan sets the
port to each rate in turn; per rate one broadcast PING finds every ID, and only when its
replies came back garbled (two servos at one ID collide) are the IDs pinged one by one.
"""
from __future__ import annotations

import dataclasses
import os

from dynamixel_sdk import COMM_RX_CORRUPT, COMM_RX_TIMEOUT, COMM_SUCCESS, PacketHandler, PortHandler

from . import control_table as ct

DYNAMIXEL_BAUDS = tuple(ct.BAUD_RATES.values())  # bit/s, Baud Rate(8) values 0..7
LIKELY_FIRST = (57600, 1_000_000)  # factory rate, then the rig's: a servo's baud is looked for there first
ALL_IDS = range(253)  # every unicast ID, 0..252
CAUSES = ("servo power off (the U2D2 does not power the servos: check the 12 V supply)",
          "wiring (TTL 3-pin cable seated at both ends, daisy chain unbroken)",
          "the wrong port", "another program holding the port (a driver_node, DYNAMIXEL Wizard)")


class PortError(OSError):
    """The serial port cannot be opened (message names the port and the usual causes)."""


@dataclasses.dataclass(frozen=True)
class Servo:
    """One servo that answered: its ID, Model Number, firmware version and baud rate (bit/s)."""

    servo_id: int
    model_number: int
    firmware: int
    baudrate: int

    @property
    def model_name(self) -> str:
        """The model's name if this project knows it (e.g. ``XM430-W350``), else ''."""
        return next((m.name for m in ct.MODELS.values() if m.model_number == self.model_number), "")

    def line(self) -> str:
        text = f"id={self.servo_id} model={self.model_number} baud={self.baudrate} firmware={self.firmware}"
        return text + (f" ({self.model_name})" if self.model_name else "")


@dataclasses.dataclass
class Scan:
    """What a scan found and what it tried.

    Attributes:
        found: the servos, by baud rate then ID.
        tried: the baud rates the port was set to, bit/s.
        unsupported: the rates the port could not be set to (not scanned), bit/s.
        collisions: ``(baud, id)`` where garbled replies came: two servos share that ID.
    """

    found: list
    tried: list
    unsupported: list
    collisions: list

    def nothing_found(self, port_path: str, ids) -> str:
        """The line that says what was tried and why a bus may be silent."""
        bauds = ", ".join(str(b) for b in self.tried)
        skipped = f" (not settable on this port: {', '.join(map(str, self.unsupported))})" if self.unsupported else ""
        return (f"no servo answered on {port_path}: tried IDs {_span(ids)} at {bauds} bps{skipped}. "
                f"Usual causes: " + "; ".join(CAUSES) + ".")


def _span(ids) -> str:
    ids = sorted(ids)
    return f"{ids[0]}-{ids[-1]}" if len(ids) > 1 and ids[-1] - ids[0] + 1 == len(ids) else ",".join(map(str, ids))


def open_port(port_path: str) -> PortHandler:
    """The port opened (device, /dev/serial/by-id/... or any symlink such as a pty link);
    PortError naming it and the likely cause when it cannot be."""
    if not os.path.exists(port_path):
        why = "a dangling link" if os.path.islink(port_path) else "no such device"
        raise PortError(f"port: cannot open {port_path}: {why} (U2D2 plugged in? the udev rule installed? "
                        f"ls /dev/serial/by-id/)")
    port = PortHandler(port_path)
    try:
        if not port.openPort():
            raise PortError(f"port: cannot open {port_path}")
    except OSError as exc:  # serial.SerialException is an OSError
        raise PortError(f"port: cannot open {port_path}: {exc} (permission: is the user in group dialout?)") from None
    return port


def set_baud(port: PortHandler, baudrate: int) -> bool:
    """Set the host's rate; False when the port (or the SDK) cannot run at it."""
    try:
        return bool(port.setBaudRate(int(baudrate)))
    except OSError:
        return False


def ping(port: PortHandler, ph: PacketHandler, servo_id: int, baudrate: int, tries: int = 1):
    """(Servo or None, comm result) of a unicast PING at the port's present rate, asked up to
    ``tries`` times while its status packet is lost or garbled (a busy host, a noisy cable)."""
    for _ in range(tries):
        model, comm, _ = ph.ping(port, servo_id)
        if comm not in (COMM_RX_TIMEOUT, COMM_RX_CORRUPT):
            break
    if comm != COMM_SUCCESS:
        return None, comm
    firmware, comm2, _ = ph.read1ByteTxRx(port, servo_id, ct.address("Firmware Version"))
    return Servo(servo_id, model, firmware if comm2 == COMM_SUCCESS else -1, baudrate), comm


def scan(port: PortHandler, ph: PacketHandler, bauds=DYNAMIXEL_BAUDS, ids=ALL_IDS) -> Scan:
    """Every servo with an ID in ``ids`` at each rate of ``bauds`` (the port is left at the last)."""
    wanted = set(ids)
    result = Scan([], [], [], [])
    for baud in bauds:
        if not set_baud(port, baud):
            result.unsupported.append(baud)
            continue
        result.tried.append(baud)
        answers, comm = ph.broadcastPing(port)
        found = {i: Servo(i, m, fw, baud) for i, (m, fw) in answers.items() if i in wanted}
        if comm == COMM_RX_CORRUPT:  # garbled replies: ping each ID to find who collides
            found = {}
            for i in sorted(wanted):
                servo, c = ping(port, ph, i, baud)
                if servo is not None:
                    found[i] = servo
                elif c == COMM_RX_CORRUPT:
                    result.collisions.append((baud, i))
        result.found += [found[i] for i in sorted(found)]
    return result


def find_servos(port_path: str, bauds=DYNAMIXEL_BAUDS, ids=ALL_IDS) -> Scan:
    """:func:`scan` on a port of its own, opened and closed here (PortError if it cannot)."""
    port = open_port(port_path)
    try:
        return scan(port, PacketHandler(2.0), bauds, ids)
    finally:
        port.closePort()


def find_baud(port: PortHandler, ph: PacketHandler, servo_id: int, bauds=DYNAMIXEL_BAUDS):
    """The servo ``servo_id`` at whichever rate it answers (tried 57,600 and 1 M first), the
    port left at that rate; None when it answers at none."""
    order = [b for b in LIKELY_FIRST if b in bauds] + [b for b in bauds if b not in LIKELY_FIRST]
    for baud in order:
        if set_baud(port, baud):
            servo, _ = ping(port, ph, servo_id, baud, tries=2)
            if servo is not None:
                return servo
    return None


def mismatch_hint(port_path: str, baudrate: int, ids) -> str:
    """Why no servo answers at ``baudrate``, for the driver's error message: where they are
    if at another rate (with the command that fixes it), else the usual causes."""
    others = [b for b in DYNAMIXEL_BAUDS if b != baudrate]
    try:
        found = find_servos(port_path, others, ALL_IDS).found
    except PortError as exc:
        return str(exc)
    head = f"no servo answered at {baudrate} bps"
    if not found:
        return f"{head}, nor at any other rate. Usual causes: " + "; ".join(CAUSES) + "."
    where = ", ".join(f"id={s.servo_id} at {s.baudrate} bps" for s in found)
    fixes = "; ".join(f"tentacle-driver set-baud --port {port_path} --id {s.servo_id} --baud {baudrate}"
                      for s in found)
    wrong_ids = sorted(set(ids) - {s.servo_id for s in found})
    tail = f" (and IDs {wrong_ids} are expected: tentacle-driver set-id)" if wrong_ids else ""
    return f"{head}; found {where}: run {fixes}{tail}"

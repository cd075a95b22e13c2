"""``tentacle-driver``: set up the rig's servos (scan, ID, baud rate, torque, reboot, factory reset).

Each subcommand finds the servo's present baud rate itself, does one thing, reads back what
it changed, and exits 0 on success, 1 when the operation failed (the line says why) and 2 on
bad arguments. Also ``ros2 run tentacle_driver setup``.

    tentacle-driver scan --port P [--baud B ...] [--ids A-B]
    tentacle-driver set-id --port P --id A --new-id B
    tentacle-driver set-baud --port P --id N --baud B
    tentacle-driver torque --port P --id N on|off
    tentacle-driver reboot --port P --id N
    tentacle-driver factory-reset --port P --id N [--keep id|id-baud] --yes
"""
from __future__ import annotations

import argparse
import sys
import time

from dynamixel_sdk import COMM_RX_CORRUPT, COMM_RX_TIMEOUT, PacketHandler

from . import control_table as ct
from . import scan as bus

OK, FAILED, USAGE = 0, 1, 2
ACCESS_ERROR = 7            # status packet error number: a locked (EEPROM, torque on) or read-only item
BOOT_WAIT_S = 3.0           # longest wait for a servo to answer after REBOOT / FACTORY_RESET
FACTORY_BAUD, FACTORY_ID = 57600, 1
KEEP_OPTION = {None: 0xFF, "id": 0x01, "id-baud": 0x02}


class Failed(Exception):
    """An operation that did not succeed: exit 1 with this message."""


def _ids(text: str) -> range:
    first, dash, last = text.partition("-")
    try:
        lo, hi = int(first), int(last) if dash else int(first)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--ids: must be A-B or N (IDs 0..252), got {text!r}") from None
    if not 0 <= lo <= hi <= 252:
        raise argparse.ArgumentTypeError(f"--ids: must be 0 <= A <= B <= 252, got {text!r}")
    return range(lo, hi + 1)


def _servo_id(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= 252:
        raise argparse.ArgumentTypeError(f"must be a servo ID 0..252, got {text!r}")
    return value


def _baud(text: str) -> int:
    try:
        value = int(float(text))
    except ValueError:
        value = None
    if value not in bus.DYNAMIXEL_BAUDS:
        raise argparse.ArgumentTypeError(f"must be a Dynamixel baud rate {list(bus.DYNAMIXEL_BAUDS)} (bit/s), "
                                         f"got {text!r}")
    return value


def parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(prog="tentacle-driver", description=(
        "Set up Dynamixel Protocol 2.0 servos (XM430) on a serial port: each command finds the servo's "
        "baud rate itself. Exit status 0 done, 1 failed (the message says why), 2 bad arguments."))
    sub = top.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name, help_text):
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("--port", required=True, help="serial port: /dev/ttyUSB0, /dev/u2d2, /dev/serial/by-id/..., "
                                                     "or any link to one (a bus_emulator pty)")
        return p

    p = command("scan", "list every servo: each Dynamixel baud rate, every ID")
    p.add_argument("--baud", type=_baud, action="append", help="only this rate, bit/s (repeatable; default: all)")
    p.add_argument("--ids", type=_ids, default=bus.ALL_IDS, help="IDs A-B or N (default 0-252)")
    p = command("set-id", "give servo A the ID B (torque must be off: the EEPROM is locked while it is on)")
    p.add_argument("--id", type=_servo_id, required=True, help="its present ID")
    p.add_argument("--new-id", type=_servo_id, required=True, help="the ID it gets")
    p = command("set-baud", "set servo N's Baud Rate(8) (torque must be off)")
    p.add_argument("--id", type=_servo_id, required=True)
    p.add_argument("--baud", type=_baud, required=True, help="the new rate, bit/s")
    p = command("torque", "Torque Enable(64) on or off")
    p.add_argument("--id", type=_servo_id, required=True)
    p.add_argument("state", choices=("on", "off"))
    p = command("reboot", "REBOOT the servo (clears a hardware error; RAM back to its initial values)")
    p.add_argument("--id", type=_servo_id, required=True)
    p = command("factory-reset", "FACTORY_RESET the control table (needs --yes)")
    p.add_argument("--id", type=_servo_id, required=True)
    p.add_argument("--keep", choices=("id", "id-baud"), help="keep the ID (and the baud rate)")
    p.add_argument("--yes", action="store_true", help="really reset")
    return top


# A status packet lost or garbled on the wire (a busy host, a noisy cable): a read or a write of
# a value is asked again; a write that moves the servo elsewhere (ID, baud) and the reboot and
# reset instructions are instead checked by pinging the servo where it should now be.
LOST_REPLY = (COMM_RX_TIMEOUT, COMM_RX_CORRUPT)
ATTEMPTS = 3
MOVES_THE_SERVO = ("ID", "Baud Rate")


class Session:
    """The port and packet handler of one command; ``find`` locates a servo's baud rate."""

    def __init__(self, port_path: str):
        self.path = port_path
        self.port = bus.open_port(port_path)
        self.ph = PacketHandler(2.0)

    def close(self):
        self.port.closePort()

    def find(self, servo_id: int) -> bus.Servo:
        servo = bus.find_baud(self.port, self.ph, servo_id)
        if servo is None:
            bauds = ", ".join(map(str, bus.DYNAMIXEL_BAUDS))
            raise Failed(f"ID {servo_id}: no answer on {self.path} at any baud rate ({bauds} bps); "
                         f"run `tentacle-driver scan --port {self.path}` to see what is there. "
                         f"Usual causes: " + "; ".join(bus.CAUSES) + ".")
        return servo

    def answers(self, servo_id: int, baud: int) -> bus.Servo | None:
        if not bus.set_baud(self.port, baud):
            return None
        return bus.ping(self.port, self.ph, servo_id, baud, tries=3)[0]

    def write(self, servo_id: int, item: str, value: int, what: str):
        """Write one item; Failed naming the servo's error (EEPROM locked: say how to unlock)."""
        it = ct.BY_NAME[item]
        writer = {1: self.ph.write1ByteTxRx, 2: self.ph.write2ByteTxRx, 4: self.ph.write4ByteTxRx}[it.size]
        for _ in range(ATTEMPTS):
            comm, error = writer(self.port, servo_id, it.address, value & ((1 << 8 * it.size) - 1))
            if comm not in LOST_REPLY:
                break
            if item in MOVES_THE_SERVO:
                return  # it may have taken it and answered where we no longer listen: the caller verifies
        if comm != 0:
            raise Failed(f"ID {servo_id}: {what}: {self.ph.getTxRxResult(comm)}")
        if error & 0x7F == ACCESS_ERROR and it.area == ct.EEPROM:
            raise Failed(self.eeprom_locked(servo_id, item))
        if error & 0x7F:
            raise Failed(f"ID {servo_id}: {what}: refused by the servo: {self.ph.getRxPacketError(error)}")

    def read(self, servo_id: int, item: str) -> int:
        it = ct.BY_NAME[item]
        for _ in range(ATTEMPTS):
            data, comm, error = self.ph.readTxRx(self.port, servo_id, it.address, it.size)
            if comm not in LOST_REPLY:
                break
        if comm != 0 or error & 0x7F:
            raise Failed(f"ID {servo_id}: cannot read {item}({it.address}): "
                         f"{self.ph.getTxRxResult(comm) if comm else self.ph.getRxPacketError(error)}")
        return it.decode(bytes(data))

    def eeprom_locked(self, servo_id: int, item: str) -> str:
        return (f"ID {servo_id}: torque is on, and {item}({ct.address(item)}) is in the EEPROM, which the servo "
                f"locks while torque is on: run `tentacle-driver torque --port {self.path} --id {servo_id} off` first")

    def require_torque_off(self, servo_id: int, item: str):
        if self.read(servo_id, "Torque Enable"):
            raise Failed(self.eeprom_locked(servo_id, item))

    def wait_for(self, servo_id: int, baud: int) -> bus.Servo | None:
        deadline = time.monotonic() + BOOT_WAIT_S
        while time.monotonic() < deadline:
            servo = self.answers(servo_id, baud)
            if servo is not None:
                return servo
            time.sleep(0.05)
        return None


def cmd_scan(s: Session, args) -> int:
    result = bus.scan(s.port, s.ph, args.baud or bus.DYNAMIXEL_BAUDS, args.ids)
    for servo in result.found:
        print(servo.line())
    for baud, servo_id in result.collisions:
        print(f"id={servo_id} baud={baud}: garbled replies: two servos share this ID? "
              f"connect them one at a time and give each its own (tentacle-driver set-id)")
    if result.unsupported:
        print(f"not scanned: {', '.join(map(str, result.unsupported))} bps (this port cannot be set to it)",
              file=sys.stderr)
    if not result.found and not result.collisions:
        raise Failed(result.nothing_found(s.path, args.ids))
    return OK


def cmd_set_id(s: Session, args) -> int:
    servo = s.find(args.id)
    if args.new_id == args.id:
        print(f"ID {args.id} at {servo.baudrate} bps: already ID {args.new_id}, nothing to do")
        return OK
    other = s.answers(args.new_id, servo.baudrate)
    if other is not None:
        raise Failed(f"ID {args.new_id} already answers at {servo.baudrate} bps (model {other.model_number}): "
                     f"two servos at one ID collide; choose a free ID (tentacle-driver scan --port {s.path})")
    bus.set_baud(s.port, servo.baudrate)
    s.require_torque_off(args.id, "ID")
    s.write(args.id, "ID", args.new_id, "write ID(7)")
    if s.answers(args.new_id, servo.baudrate) is None:
        raise Failed(f"ID {args.id}: wrote ID {args.new_id}, but nothing answers as ID {args.new_id} "
                     f"at {servo.baudrate} bps")
    print(f"ID {args.id} -> {args.new_id} at {servo.baudrate} bps (verified: ID {args.new_id} answers)")
    return OK


def cmd_set_baud(s: Session, args) -> int:
    servo = s.find(args.id)
    if servo.baudrate == args.baud:
        print(f"ID {args.id}: already at {args.baud} bps, nothing to do")
        return OK
    if not bus.set_baud(s.port, args.baud):
        raise Failed(f"this port cannot be set to {args.baud} bps (dynamixel-sdk): the servo would be "
                     f"unreachable from here; choose another rate")
    bus.set_baud(s.port, servo.baudrate)
    s.require_torque_off(args.id, "Baud Rate")
    register = {v: k for k, v in ct.BAUD_RATES.items()}[args.baud]
    s.write(args.id, "Baud Rate", register, f"write Baud Rate(8) = {register}")
    if s.answers(args.id, args.baud) is None:
        raise Failed(f"ID {args.id}: wrote Baud Rate(8) = {register} ({args.baud} bps), "
                     f"but it does not answer at {args.baud} bps")
    print(f"ID {args.id}: {servo.baudrate} -> {args.baud} bps (Baud Rate(8) = {register}; verified: it answers)")
    return OK


def cmd_torque(s: Session, args) -> int:
    s.find(args.id)
    value = 1 if args.state == "on" else 0
    s.write(args.id, "Torque Enable", value, f"torque {args.state}")
    if s.read(args.id, "Torque Enable") != value:
        raise Failed(f"ID {args.id}: Torque Enable(64) reads {1 - value} after writing {value}")
    print(f"ID {args.id}: torque {args.state} (Torque Enable(64) = {value})")
    return OK


def cmd_reboot(s: Session, args) -> int:
    servo = s.find(args.id)
    comm, error = s.ph.reboot(s.port, args.id)
    if comm != 0 and comm not in LOST_REPLY:  # a lost status packet: the ping below tells
        raise Failed(f"ID {args.id}: reboot: {s.ph.getTxRxResult(comm)}")
    if s.wait_for(args.id, servo.baudrate) is None:
        raise Failed(f"ID {args.id}: rebooted, but silent for {BOOT_WAIT_S:g} s at {servo.baudrate} bps")
    print(f"ID {args.id}: rebooted, answers again at {servo.baudrate} bps "
          f"(Hardware Error Status(70) = {s.read(args.id, 'Hardware Error Status')})")
    return OK


def _kept(args) -> str:
    return {None: "nothing: the ID becomes 1 and the baud rate 57,600 bps",
            "id": f"the ID ({args.id}); the baud rate becomes 57,600 bps",
            "id-baud": f"the ID ({args.id}) and the baud rate"}[args.keep]


def refuse_factory_reset(args) -> int:
    """Without --yes: say what would be reset, touch nothing, exit 2."""
    print(f"tentacle-driver factory-reset: refused without --yes. It would reset every EEPROM and RAM item "
          f"of ID {args.id} (operating mode, limits, return delay, homing offset, ...) to the factory values, "
          f"keeping {_kept(args)}.", file=sys.stderr)
    return USAGE


def cmd_factory_reset(s: Session, args) -> int:
    after_id = args.id if args.keep else FACTORY_ID
    kept = _kept(args)
    servo = s.find(args.id)
    after_baud = servo.baudrate if args.keep == "id-baud" else FACTORY_BAUD
    if (after_id, after_baud) != (args.id, servo.baudrate) and s.answers(after_id, after_baud) is not None:
        raise Failed(f"another servo already answers as ID {after_id} at {after_baud} bps: after the reset the "
                     f"two would collide; disconnect it, or reset with --keep id")
    bus.set_baud(s.port, servo.baudrate)
    comm, error = s.ph.factoryReset(s.port, args.id, KEEP_OPTION[args.keep])
    if (comm != 0 and comm not in LOST_REPLY) or (comm == 0 and error & 0x7F):
        raise Failed(f"ID {args.id}: factory reset: "
                     f"{s.ph.getTxRxResult(comm) if comm else s.ph.getRxPacketError(error)}")
    if s.wait_for(after_id, after_baud) is None:
        raise Failed(f"ID {args.id}: reset, but nothing answers as ID {after_id} at {after_baud} bps")
    print(f"ID {args.id}: factory reset (kept {kept}); it is now ID {after_id} at {after_baud} bps")
    return OK


COMMANDS = {"scan": cmd_scan, "set-id": cmd_set_id, "set-baud": cmd_set_baud, "torque": cmd_torque,
            "reboot": cmd_reboot, "factory-reset": cmd_factory_reset}


def main(argv=None) -> int:
    args = parser().parse_args(argv)  # exits 2 on bad arguments, naming the one
    if args.command == "factory-reset" and not args.yes:
        return refuse_factory_reset(args)
    try:
        session = Session(args.port)
    except bus.PortError as exc:
        print(f"tentacle-driver {args.command}: {exc}", file=sys.stderr)
        return FAILED
    try:
        return COMMANDS[args.command](session, args)
    except Failed as exc:
        print(f"tentacle-driver {args.command}: {exc}", file=sys.stderr)
        return FAILED
    except OSError as exc:  # the port went away mid-command
        print(f"tentacle-driver {args.command}: port {args.port}: {exc}", file=sys.stderr)
        return FAILED
    finally:
        session.close()


if __name__ == "__main__":
    sys.exit(main())

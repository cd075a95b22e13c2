"""``tentacle-driver`` run as a real subprocess against the servo bus emulated in another
process (tentacle_sim.bus_process, a real pty reached through a symlink, as /dev/u2d2 is);
every register it changes read back with the ROBOTIS SDK from this process."""
import os
import subprocess
import sys
from pathlib import Path

import pytest
from dynamixel_sdk import COMM_RX_TIMEOUT, COMM_SUCCESS, PacketHandler, PortHandler

from tentacle_sim.bus_process import BusProcess

EXE = Path(sys.prefix) / "bin" / "tentacle-driver"


@pytest.fixture
def rig(tmp_path):
    """``make(ids, baudrate)`` -> the link to a bus process's pty; the process stopped at
    teardown (and checked gone)."""
    made = []

    def make(ids=(1, 2), baudrate=57600):
        bus = BusProcess(ids, "XM430-W350", baudrate, {}, 48, False, 0.05, 0)
        made.append(bus)
        link = tmp_path / f"u2d2-{len(made)}"
        os.symlink(bus.port, link)
        return str(link)

    yield make
    for bus in made:
        bus.close()
        assert bus.proc.poll() is not None, "the bus process is still running"


def cli(*args, timeout=60):
    env = {k: v for k, v in os.environ.items() if k != "_ROS_WHEELS_BOOTSTRAP_COMPLETE"}
    return subprocess.run([str(EXE), *map(str, args)], capture_output=True, text=True, timeout=timeout, env=env)


def read(port_path, baud, servo_id, address, size=1):
    """(value, comm) read with the SDK at ``baud``: the register as the servo has it."""
    port = PortHandler(port_path)
    assert port.openPort() and port.setBaudRate(baud)
    try:
        ph = PacketHandler(2.0)
        reader = {1: ph.read1ByteTxRx, 2: ph.read2ByteTxRx, 4: ph.read4ByteTxRx}[size]
        value, comm, _ = reader(port, servo_id, address)
        return value, comm
    finally:
        port.closePort()


def write(port_path, baud, servo_id, address, value):
    port = PortHandler(port_path)
    assert port.openPort() and port.setBaudRate(baud)
    try:
        assert PacketHandler(2.0).write1ByteTxRx(port, servo_id, address, value) == (COMM_SUCCESS, 0)
    finally:
        port.closePort()


def test_scan_finds_every_servo_at_its_own_baud_and_nothing_elsewhere(rig):
    port = rig((1, 2), 57600)
    write(port, 57600, 2, 8, 3)  # servo 2 to 1 Mbps: the two now hear different rates
    done = cli("scan", "--port", port)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == ["id=1 model=1020 baud=57600 firmware=48 (XM430-W350)",
                                        "id=2 model=1020 baud=1000000 firmware=48 (XM430-W350)"]
    assert "not scanned: 4500000" in done.stderr  # the SDK cannot set the port to 4.5 Mbps
    only = cli("scan", "--port", port, "--baud", "1000000", "--ids", "2-9")
    assert only.returncode == 0 and only.stdout.split("\n")[0].startswith("id=2 model=1020 baud=1000000")
    nothing = cli("scan", "--port", port, "--baud", "115200", "--baud", "9600")
    assert nothing.returncode == 1 and nothing.stdout == ""
    assert "no servo answered" in nothing.stderr and "IDs 0-252 at 115200, 9600 bps" in nothing.stderr
    assert "power" in nothing.stderr and "another program holding the port" in nothing.stderr
    # also as a ROS 2 executable
    env = {k: v for k, v in os.environ.items() if k != "_ROS_WHEELS_BOOTSTRAP_COMPLETE"}
    ros = subprocess.run([str(Path(sys.prefix) / "bin" / "ros2"), "run", "tentacle_driver", "setup", "scan",
                          "--port", port, "--baud", "57600"], capture_output=True, text=True, timeout=60, env=env)
    assert ros.returncode == 0 and ros.stdout.startswith("id=1 model=1020 baud=57600"), ros.stderr


def test_factory_fresh_servo_set_id_set_baud_torque_reboot_factory_reset(rig):
    port = rig((1,), 57600)  # a servo out of the box: ID 1 at 57,600 bps
    done = cli("set-id", "--port", port, "--id", "1", "--new-id", "2")
    assert done.returncode == 0 and "ID 1 -> 2 at 57600 bps (verified" in done.stdout, done.stderr
    assert read(port, 57600, 2, 7) == (2, COMM_SUCCESS) and read(port, 57600, 1, 7)[1] == COMM_RX_TIMEOUT

    assert cli("torque", "--port", port, "--id", "2", "on").returncode == 0
    assert read(port, 57600, 2, 64) == (1, COMM_SUCCESS)
    locked = cli("set-baud", "--port", port, "--id", "2", "--baud", "1000000")
    assert locked.returncode == 1
    assert "torque is on" in locked.stderr and f"tentacle-driver torque --port {port} --id 2 off" in locked.stderr
    assert read(port, 57600, 2, 8) == (1, COMM_SUCCESS)  # Baud Rate(8) untouched
    assert cli("torque", "--port", port, "--id", "2", "off").returncode == 0
    assert read(port, 57600, 2, 64) == (0, COMM_SUCCESS)

    done = cli("set-baud", "--port", port, "--id", "2", "--baud", "1000000")
    assert done.returncode == 0 and "57600 -> 1000000 bps" in done.stdout, done.stderr
    assert read(port, 1_000_000, 2, 8) == (3, COMM_SUCCESS) and read(port, 57600, 2, 8)[1] == COMM_RX_TIMEOUT

    write(port, 1_000_000, 2, 65, 1)  # LED on: RAM, which a reboot resets
    done = cli("reboot", "--port", port, "--id", "2")
    assert done.returncode == 0 and "answers again at 1000000 bps" in done.stdout, done.stderr
    assert read(port, 1_000_000, 2, 65) == (0, COMM_SUCCESS) and read(port, 1_000_000, 2, 7) == (2, COMM_SUCCESS)

    write(port, 1_000_000, 2, 9, 0)  # Return Delay Time 0 (factory: 250)
    refused = cli("factory-reset", "--port", port, "--id", "2")
    assert refused.returncode == 2 and "refused without --yes" in refused.stderr
    assert "the ID becomes 1 and the baud rate 57,600 bps" in refused.stderr
    assert read(port, 1_000_000, 2, 9) == (0, COMM_SUCCESS)  # nothing was reset
    kept = cli("factory-reset", "--port", port, "--id", "2", "--keep", "id-baud", "--yes")
    assert kept.returncode == 0, kept.stderr
    assert read(port, 1_000_000, 2, 9) == (250, COMM_SUCCESS)
    done = cli("factory-reset", "--port", port, "--id", "2", "--yes")
    assert done.returncode == 0 and "it is now ID 1 at 57600 bps" in done.stdout, done.stderr
    assert read(port, 57600, 1, 7) == (1, COMM_SUCCESS) and read(port, 57600, 1, 8) == (1, COMM_SUCCESS)
    assert read(port, 1_000_000, 2, 7)[1] == COMM_RX_TIMEOUT


def test_set_id_refuses_an_id_in_use_and_bad_arguments_exit_2(rig, tmp_path):
    port = rig((1, 2), 1_000_000)
    taken = cli("set-id", "--port", port, "--id", "1", "--new-id", "2")
    assert taken.returncode == 1 and "ID 2 already answers at 1000000 bps" in taken.stderr
    assert read(port, 1_000_000, 1, 7) == (1, COMM_SUCCESS)
    missing = cli("torque", "--port", port, "--id", "7", "on")
    assert missing.returncode == 1 and "ID 7: no answer" in missing.stderr and "scan" in missing.stderr
    gone = cli("scan", "--port", tmp_path / "no-such-u2d2")
    assert gone.returncode == 1 and "cannot open" in gone.stderr and "no such device" in gone.stderr
    for args, field in ((("set-baud", "--port", port, "--id", "1", "--baud", "12345"), "--baud"),
                        (("set-id", "--port", port, "--id", "300", "--new-id", "2"), "--id"),
                        (("scan", "--port", port, "--ids", "5-2"), "--ids"),
                        (("torque", "--port", port, "--id", "1", "maybe"), "state")):
        bad = cli(*args)
        assert bad.returncode == 2 and field in bad.stderr, (args, bad.stderr)


def test_mismatch_hint_says_where_the_servos_are_and_the_set_baud_that_fixes_it(rig):
    from tentacle_driver.scan import mismatch_hint

    port = rig((1,), 57600)
    hint = mismatch_hint(port, 1_000_000, [1, 2])
    assert hint == (f"no servo answered at 1000000 bps; found id=1 at 57600 bps: run tentacle-driver set-baud "
                    f"--port {port} --id 1 --baud 1000000 (and IDs [2] are expected: tentacle-driver set-id)")
    assert mismatch_hint(port, 57600, [1]).startswith("no servo answered at 57600 bps, nor at any other rate")

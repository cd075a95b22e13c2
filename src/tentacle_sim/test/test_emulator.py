"""The bus emulator spoken to by the real dynamixel-sdk over a real pseudo-terminal."""
import math
import time

import pytest
from dynamixel_sdk import COMM_RX_CORRUPT, COMM_RX_TIMEOUT, COMM_SUCCESS, GroupBulkRead, GroupSyncRead, GroupSyncWrite

from tentacle_driver import control_table as ct
from tentacle_sim import protocol as p
from tentacle_sim.tendon_load import TendonLoad


def test_ping_reports_model_and_firmware(sdk_bus):
    bus = sdk_bus(firmware_version=46)
    assert bus.ph.ping(bus.port, 1) == (1020, COMM_SUCCESS, 0)
    assert bus.ph.ping(bus.port, 9)[1] == COMM_RX_TIMEOUT
    found, comm = bus.ph.broadcastPing(bus.port)
    assert comm == COMM_SUCCESS and found == {1: [1020, 46], 2: [1020, 46]}


def test_control_table_rules(sdk_bus):
    bus = sdk_bus()
    ph, port = bus.ph, bus.port
    assert ph.write1ByteTxRx(port, 1, 11, 4) == (COMM_SUCCESS, 0)          # EEPROM, torque off
    assert ph.read1ByteTxRx(port, 1, 11) == (4, COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, 11, 3) == (COMM_SUCCESS, p.ERR_ACCESS)  # EEPROM locked
    assert ph.read1ByteTxRx(port, 1, 11)[0] == 4
    assert ph.write2ByteTxRx(port, 1, 126, 5) == (COMM_SUCCESS, p.ERR_ACCESS)  # read-only
    assert ph.write1ByteTxRx(port, 1, 66, 1) == (COMM_SUCCESS, p.ERR_ACCESS)   # reserved
    assert ph.write1ByteTxRx(port, 1, 68, 3) == (COMM_SUCCESS, p.ERR_DATA_RANGE)
    assert ph.write2ByteTxRx(port, 1, 116, 10) == (COMM_SUCCESS, p.ERR_DATA_LENGTH)  # half an item
    assert ph.write4ByteTxRx(port, 1, 116, 2_000_000) == (COMM_SUCCESS, p.ERR_DATA_RANGE)
    assert ph.write2ByteTxRx(port, 1, 102, 1500) == (COMM_SUCCESS, p.ERR_DATA_RANGE)
    assert ph.write2ByteTxRx(port, 2, 38, 500) == (COMM_SUCCESS, 0)
    assert ph.write2ByteTxRx(port, 2, 102, 600) == (COMM_SUCCESS, p.ERR_DATA_LIMIT)  # above Current Limit
    assert ph.readTxRx(port, 1, 660, 5)[1:] == (COMM_SUCCESS, p.ERR_ACCESS)  # past the table
    data, comm, err = ph.readTxRx(port, 1, 0, 147)  # a whole block, reserved bytes read 0
    assert comm == COMM_SUCCESS and err == 0 and data[0] | data[1] << 8 == 1020 and data[66] == 0


def test_reg_write_action_and_indirect(sdk_bus):
    bus = sdk_bus()
    ph, port = bus.ph, bus.port
    # the SDK does not wait for ACTION's status packet (the e-manual shows one): read it here
    assert ph.action(port, 1) == COMM_SUCCESS
    time.sleep(0.02)
    (status,) = p.PacketParser().feed(bytes(port.readPort(64)))
    assert status.packet_id == 1 and status.error == p.ERR_INSTRUCTION  # ACTION without REG_WRITE
    assert ph.regWriteTxRx(port, 1, 65, 1, [1]) == (COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 1, 69)[0] == 1 and ph.read1ByteTxRx(port, 1, 65)[0] == 0
    assert ph.action(port, 1) == COMM_SUCCESS
    time.sleep(0.02)
    (status,) = p.PacketParser().feed(bytes(port.readPort(64)))
    assert status.error == 0
    assert ph.read1ByteTxRx(port, 1, 65)[0] == 1 and ph.read1ByteTxRx(port, 1, 69)[0] == 0
    # Indirect Address 1..4 -> Present Position bytes: Indirect Data 1..4 reads it
    with bus.emu.lock:
        bus.emu.servos[1].position = 777.0
    assert ph.writeTxRx(port, 1, 168, 8, list(b"".join(a.to_bytes(2, "little") for a in range(132, 136))))[0] == 0
    assert ph.read4ByteTxRx(port, 1, 224) == (777, COMM_SUCCESS, 0)


def test_stuffed_status_and_instruction(sdk_bus):
    """-131073 ticks is FF FF FD FF on the wire: both directions must stuff it."""
    bus = sdk_bus()
    ph, port = bus.ph, bus.port
    assert ph.write1ByteTxRx(port, 1, 11, 4)[1] == 0 and ph.write1ByteTxRx(port, 1, 64, 1)[1] == 0
    assert ph.write4ByteTxRx(port, 1, 116, -131073 & 0xFFFFFFFF) == (COMM_SUCCESS, 0)
    assert bus.emu.servo(1).goal == -131073
    with bus.emu.lock:
        bus.emu.servos[1].position = -131073.0
    value, comm, _ = ph.read4ByteTxRx(port, 1, 132)
    assert comm == COMM_SUCCESS and value - (1 << 32) == -131073
    group = GroupSyncRead(port, ph, 132, 4)
    group.addParam(1), group.addParam(2)
    assert group.txRxPacket() == COMM_SUCCESS and group.getData(1, 132, 4) - (1 << 32) == -131073


@pytest.mark.parametrize("firmware, fast_ok", [(48, True), (44, False)])
def test_group_reads_and_writes(sdk_bus, firmware, fast_ok):
    bus = sdk_bus(ids=(1, 2, 3), positions={1: 10, 2: 2000, 3: 4000}, firmware_version=firmware)
    ph, port = bus.ph, bus.port
    group = GroupSyncRead(port, ph, 132, 4)
    for i in (3, 1, 2):
        group.addParam(i)
    assert group.txRxPacket() == COMM_SUCCESS
    assert [group.getData(i, 132, 4) for i in (1, 2, 3)] == [10, 2000, 4000]
    assert (group.fastSyncRead() == COMM_SUCCESS) == fast_ok
    if fast_ok:
        assert [group.getData(i, 132, 4) for i in (1, 2, 3)] == [10, 2000, 4000]
    bulk = GroupBulkRead(port, ph)
    bulk.addParam(1, 132, 4), bulk.addParam(2, 0, 2)
    assert bulk.txRxPacket() == COMM_SUCCESS
    assert bulk.getData(1, 132, 4) == 10 and bulk.getData(2, 0, 2) == 1020
    for i in (1, 2, 3):
        assert ph.write1ByteTxRx(port, i, 64, 1)[1] == 0
    write = GroupSyncWrite(port, ph, 116, 4)
    for i in (1, 2, 3):
        write.addParam(i, list((100 * i).to_bytes(4, "little")))
    assert write.txPacket() == COMM_SUCCESS
    time.sleep(0.01)
    assert [bus.emu.servo(i).goal for i in (1, 2, 3)] == [100, 200, 300]


def test_wire_time_and_return_delay(sdk_bus):
    bus = sdk_bus(baudrate=57600)
    ph, port = bus.ph, bus.port
    t = time.perf_counter()
    data, comm, _ = ph.readTxRx(port, 1, 0, 100)  # 14 bytes out, 111 back: 21.7 ms on the wire
    assert comm == COMM_SUCCESS and len(data) == 100
    assert time.perf_counter() - t >= 125 * 10 / 57600
    bus.emu.command("late 1 0.02")  # plus 500 us Return Delay Time (factory value)
    t = time.perf_counter()
    assert ph.ping(port, 1)[1] == COMM_SUCCESS
    assert time.perf_counter() - t >= 0.02 + 500e-6 + 24 * 10 / 57600


def test_baud_mismatch_is_silence(sdk_bus):
    bus = sdk_bus(baudrate=1_000_000, host_baud=57600)
    assert bus.ph.ping(bus.port, 1)[1] == COMM_RX_TIMEOUT
    bus.port.setBaudRate(1_000_000)
    assert bus.ph.ping(bus.port, 1)[1] == COMM_SUCCESS


def test_status_return_level(sdk_bus):
    bus = sdk_bus()
    ph, port = bus.ph, bus.port
    assert ph.write1ByteTxRx(port, 1, 68, 1) == (COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, 65, 1)[0] == COMM_RX_TIMEOUT  # writes unanswered now
    assert ph.read1ByteTxRx(port, 1, 65) == (1, COMM_SUCCESS, 0)


def test_motion_follows_profile(sdk_bus):
    bus = sdk_bus(ids=(1,))
    ph, port = bus.ph, bus.port
    assert ph.write1ByteTxRx(port, 1, 11, 4)[1] == 0
    assert ph.write4ByteTxRx(port, 1, 112, 200)[1] == 0    # 45.8 rpm = 3126 ticks/s
    assert ph.write4ByteTxRx(port, 1, 108, 0)[1] == 0
    assert ph.write1ByteTxRx(port, 1, 64, 1)[1] == 0
    assert ph.write4ByteTxRx(port, 1, 116, 6000)[1] == 0
    time.sleep(0.5)
    velocity, comm, _ = ph.read4ByteTxRx(port, 1, 128)
    position = ph.read4ByteTxRx(port, 1, 132)[0]
    assert comm == COMM_SUCCESS and velocity == 200 and 1000 < position < 6000
    assert ph.read1ByteTxRx(port, 1, 122)[0] == 1  # Moving
    time.sleep(2.0)
    assert ph.read4ByteTxRx(port, 1, 132)[0] == 6000 and ph.read4ByteTxRx(port, 1, 128)[0] == 0


def test_reboot_clears_hardware_error_and_turn_count(sdk_bus):
    bus = sdk_bus(positions={1: 6000.0}, boot_time_s=0.1)
    ph, port = bus.ph, bus.port
    assert ph.read4ByteTxRx(port, 1, 132)[0] == 6000 - 4096  # power-up: within one turn
    assert ph.write1ByteTxRx(port, 1, 11, 4)[1] == 0 and ph.write1ByteTxRx(port, 1, 64, 1)[1] == 0
    bus.emu.command("hardware_error 1 0x20")
    value, comm, error = ph.read1ByteTxRx(port, 1, 70)
    assert (value, comm, error) == (0x20, COMM_SUCCESS, p.ALERT)
    assert ph.read1ByteTxRx(port, 1, 64)[0] == 0  # shut down
    assert ph.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS, p.ALERT | p.ERR_RESULT_FAIL)
    assert ph.reboot(port, 1) == (COMM_SUCCESS, p.ALERT)
    assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT  # booting
    time.sleep(0.12)
    assert ph.read1ByteTxRx(port, 1, 70) == (0, COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 1, 11)[0] == 4  # EEPROM kept, RAM reset
    assert ph.read4ByteTxRx(port, 1, 132)[0] == 6000 - 4096


def test_factory_reset_and_clear(sdk_bus):
    bus = sdk_bus(ids=(3,), baudrate=1_000_000, boot_time_s=0.0)
    ph, port = bus.ph, bus.port
    assert ph.write1ByteTxRx(port, 3, 9, 0)[1] == 0
    assert ph.factoryReset(port, 3, 0x02) == (COMM_SUCCESS, 0)   # all but ID and baud
    assert ph.read1ByteTxRx(port, 3, 9)[0] == 250
    assert ph.factoryReset(port, 3, 0x07) == (COMM_SUCCESS, p.ERR_DATA_RANGE)
    assert ph.clearMultiTurn(port, 3) == (COMM_SUCCESS, 0)


def test_faults_offline_and_corruption(sdk_bus):
    bus = sdk_bus()
    ph, port = bus.ph, bus.port
    bus.emu.command("offline 2")
    assert ph.ping(port, 2)[1] == COMM_RX_TIMEOUT and ph.ping(port, 1)[1] == COMM_SUCCESS
    group = GroupSyncRead(port, ph, 132, 4)
    group.addParam(1), group.addParam(2)
    assert group.fastSyncRead() == COMM_RX_CORRUPT  # announced two servos, one answered
    bus.emu.command("online 2")
    assert group.fastSyncRead() == COMM_SUCCESS
    bus.emu.command("corrupt_next 1")
    assert ph.ping(port, 1)[1] in (COMM_RX_CORRUPT, COMM_RX_TIMEOUT)
    assert ph.ping(port, 1)[1] == COMM_SUCCESS and bus.emu.stats["corrupted"] == 1
    with pytest.raises(ValueError, match="unknown verb 'explode'"):
        bus.emu.command("explode 1")
    with pytest.raises(ValueError, match="no servo 9"):
        bus.emu.command("offline 9")
    with pytest.raises(ValueError, match="SECONDS must be a float"):
        bus.emu.command("late 1 soon")


def test_crc_error_status(sdk_bus):
    bus = sdk_bus()
    packet = bytearray(p.instruction_packet(1, p.PING))
    packet[-1] ^= 0xFF
    bus.port.writePort(bytes(packet))
    time.sleep(0.05)
    (status,) = p.PacketParser().feed(bytes(bus.port.readPort(64)))
    assert status.packet_id == 1 and status.error == p.ERR_CRC


def test_tendon_load_currents(sdk_bus):
    from tentacle_model import TendonDesign, solve
    design = TendonDesign.from_yaml("config/designs/paper_initial.yaml")
    load = TendonLoad(design, [1, 2], [100, -50], [1, -1])
    bus = sdk_bus(positions={1: 100, 2: -50}, load_model=load)
    ph, port = bus.ph, bus.port
    for i in (1, 2):
        assert ph.write1ByteTxRx(port, i, 11, 4)[1] == 0 and ph.write1ByteTxRx(port, i, 64, 1)[1] == 0
    with bus.emu.lock:  # wind winch 1 by 0.1 rad, winch 2 by 3 rad (direction -1): tendon 2 taut
        bus.emu.servos[1].position = bus.emu.servos[1].goal = 100 + 0.1 * 4096 / (2 * math.pi)
        bus.emu.servos[2].position = bus.emu.servos[2].goal = -50 - 3.0 * 4096 / (2 * math.pi)
    tension = solve(design, [0.1, 3.0]).tension
    assert tension[0] == pytest.approx(0.0, abs=1e-9) and tension[1] > 1.0
    kt = ct.model_spec("XM430-W350").torque_constant_nm_per_a
    for i, direction in ((1, 1), (2, -1)):
        raw, comm, _ = ph.read2ByteTxRx(port, i, 126)
        raw = raw - (1 << 16) if raw & 0x8000 else raw
        expected = direction * tension[i - 1] * 0.01 / kt / 2.69e-3
        assert comm == COMM_SUCCESS and raw == pytest.approx(expected, abs=1.0)
    assert raw < -5  # tendon 2 is taut and its servo winds with negative ticks

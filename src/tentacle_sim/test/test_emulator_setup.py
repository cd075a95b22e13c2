"""The emulator as an XM430 where set-up and safety touch it: ID and baud writes, shared IDs,
unknown host rates, the Bus Watchdog and current-based position control (mode 5). The real
dynamixel-sdk over the emulator's real pty; every register read back with the SDK."""
import termios
import time

from dynamixel_sdk import COMM_RX_TIMEOUT, COMM_SUCCESS

from tentacle_sim import protocol as p


def signed(value: int, bits: int) -> int:
    return value - (1 << bits) if value & (1 << (bits - 1)) else value


def test_id_write_is_answered_by_the_old_id_then_the_bus_knows_the_new_one(sdk_bus):
    bus = sdk_bus(ids=(1, 2))
    ph, port = bus.ph, bus.port
    # the SDK accepts only a status packet from the ID it wrote to: this one came from ID 1
    assert ph.write1ByteTxRx(port, 1, 7, 5) == (COMM_SUCCESS, 0)
    assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT
    assert ph.ping(port, 5)[:2] == (1020, COMM_SUCCESS)
    assert ph.read1ByteTxRx(port, 5, 7) == (5, COMM_SUCCESS, 0)
    assert sorted(bus.emu.servos) == [2, 5] and bus.emu.servo(5) is bus.emu.units[0]
    assert ph.write1ByteTxRx(port, 5, 64, 1) == (COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 5, 7, 9) == (COMM_SUCCESS, p.ERR_ACCESS)  # EEPROM locked, torque on
    assert ph.read1ByteTxRx(port, 5, 7)[0] == 5


def test_two_servos_at_one_id_both_act_and_their_replies_collide(sdk_bus):
    bus = sdk_bus(ids=(1, 1), positions={1: 100.0}, seed=3)
    with bus.emu.lock:
        bus.emu.units[1].position = 2900.0  # differing Present Position: differing replies
    ph, port = bus.ph, bus.port
    for _ in range(5):
        value, comm, _ = ph.read4ByteTxRx(port, 1, 132)
        assert comm != COMM_SUCCESS, f"read a valid {value} from two servos answering at once"
    ph.write1ByteTxRx(port, 1, 65, 1)  # LED on: both hear it and act, whatever the host read back
    time.sleep(0.01)
    assert [s.get("LED") for s in bus.emu.units] == [1, 1]
    assert bus.emu.stats["collisions"] >= 6


def test_collide_is_a_wired_and_of_the_bit_streams():
    a = p.status_packet(1, 0, bytes((0xFC, 0x03, 48)))
    b = p.status_packet(1, 0, bytes((0x10, 0x03, 48)))
    assert p.collide([(0.0, a)], 57600) == a
    assert p.collide([(0.0, a), (0.3 / 57600, a)], 57600) == a       # same bytes, a third of a bit apart
    assert p.collide([(0.0, a), (0.7 / 57600, a)], 57600) != a       # more than half a bit: garbled
    (event,) = p.PacketParser().feed(p.collide([(0.0, a), (0.1 / 57600, b)], 57600))
    assert isinstance(event, p.CrcMismatch)                          # one differing byte: the CRC fails


def test_baud_write_is_answered_at_the_old_rate_then_heard_only_at_the_new(sdk_bus):
    bus = sdk_bus(ids=(1,), baudrate=57600)
    ph, port = bus.ph, bus.port
    assert ph.write1ByteTxRx(port, 1, 8, 3) == (COMM_SUCCESS, 0)  # reply at 57,600
    assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT
    assert port.setBaudRate(1_000_000)
    assert ph.read1ByteTxRx(port, 1, 8) == (3, COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, 8, 9) == (COMM_SUCCESS, p.ERR_DATA_RANGE)


def test_a_host_rate_the_emulator_cannot_identify_is_heard_by_nobody(sdk_bus):
    bus = sdk_bus(ids=(1,), baudrate=57600)
    ph, port = bus.ph, bus.port
    assert ph.ping(port, 1)[1] == COMM_SUCCESS
    port.ser.baudrate = 57000  # a custom rate (termios2 BOTHER): no standard speed to compare
    assert termios.tcgetattr(port.ser.fd)[5] not in (termios.B57600,)
    assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT
    assert port.setBaudRate(19200)  # a standard rate, but not the servo's
    assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT


def test_bus_watchdog_stops_a_silent_bus_and_locks_the_goals_until_cleared(sdk_bus):
    bus = sdk_bus(ids=(1,))
    ph, port = bus.ph, bus.port
    assert ph.write1ByteTxRx(port, 1, 11, 4)[1] == 0
    assert ph.write1ByteTxRx(port, 1, 98, 5)[1] == 0       # 100 ms, but torque is off: not watching
    time.sleep(0.2)
    assert ph.read1ByteTxRx(port, 1, 98)[0] == 5
    assert ph.write4ByteTxRx(port, 1, 112, 100)[1] == 0    # a slow profile: 1563 ticks/s
    assert ph.write1ByteTxRx(port, 1, 64, 1)[1] == 0
    assert ph.write4ByteTxRx(port, 1, 116, 100_000)[1] == 0
    for _ in range(8):                                      # packets every 50 ms keep it quiet
        time.sleep(0.05)
        assert ph.read1ByteTxRx(port, 1, 98) == (5, COMM_SUCCESS, 0)
    moving = ph.read4ByteTxRx(port, 1, 132)[0]
    assert moving > 300
    time.sleep(0.4)                                         # silence: 400 ms > 100 ms
    assert ph.read1ByteTxRx(port, 1, 98) == (0xFF, COMM_SUCCESS, 0)  # -1: Bus Watchdog Error
    stopped = ph.read4ByteTxRx(port, 1, 132)[0]
    assert moving < stopped < moving + 0.1 * 1563 + 50      # stopped within its 100 ms
    assert signed(ph.read4ByteTxRx(port, 1, 116)[0], 32) == stopped  # holding where it stopped
    time.sleep(0.2)
    assert ph.read4ByteTxRx(port, 1, 132)[0] == stopped and ph.read1ByteTxRx(port, 1, 64)[0] == 1
    for address, size in ((116, 4), (104, 4), (102, 2), (100, 2)):  # every goal is read-only now
        write = {2: ph.write2ByteTxRx, 4: ph.write4ByteTxRx}[size]
        assert write(port, 1, address, 0) == (COMM_SUCCESS, p.ERR_DATA_RANGE), address
    assert ph.write1ByteTxRx(port, 1, 98, 10) == (COMM_SUCCESS, p.ERR_DATA_RANGE)  # only 0 clears it
    assert ph.write1ByteTxRx(port, 1, 98, 0) == (COMM_SUCCESS, 0)
    assert ph.write4ByteTxRx(port, 1, 116, stopped + 500) == (COMM_SUCCESS, 0)
    time.sleep(0.6)
    assert ph.read4ByteTxRx(port, 1, 132)[0] == stopped + 500  # no watchdog: silence is fine


class Spring:
    """A tendon as a linear spring on each shaft: slack below ``slack_ticks``, then
    ``amps_per_tick`` more motor current per tick wound (A, in the servo's own sense)."""

    def __init__(self, slack_ticks: float, amps_per_tick: float):
        self.slack, self.gain = slack_ticks, amps_per_tick

    def currents(self, shaft_ticks):
        return {i: self.gain * max(0.0, t - self.slack) for i, t in shaft_ticks.items()}


def test_mode_5_stalls_where_the_load_reaches_goal_current_and_is_back_driven_above(sdk_bus):
    bus = sdk_bus(ids=(1, 2), load_model=Spring(100.0, 1e-3))  # 1 mA a tick past 100 ticks
    ph, port = bus.ph, bus.port
    for i, mode in ((1, 5), (2, 4)):
        assert ph.write1ByteTxRx(port, i, 11, mode)[1] == 0
        assert ph.write4ByteTxRx(port, i, 112, 200)[1] == 0
    assert ph.write2ByteTxRx(port, 1, 102, 200)[1] == 0   # 200 x 2.69 mA = 0.538 A: stall at ~638 ticks
    for i in (1, 2):
        assert ph.write1ByteTxRx(port, i, 64, 1)[1] == 0
        assert ph.write4ByteTxRx(port, i, 116, 3000)[1] == 0
    time.sleep(1.5)
    stall = ph.read4ByteTxRx(port, 1, 132)[0]
    current = signed(ph.read2ByteTxRx(port, 1, 126)[0], 16)
    assert 600 < stall < 680 and 190 <= current <= 200, (stall, current)
    assert ph.read4ByteTxRx(port, 2, 132)[0] == 3000     # mode 4: no cap, it winds to its goal
    assert signed(ph.read2ByteTxRx(port, 2, 126)[0], 16) > 1000
    assert ph.write2ByteTxRx(port, 1, 102, 100)[1] == 0   # a lower cap: the tendon unwinds it
    time.sleep(3.0)  # back-driven at the motor's speed-torque slope: a 0.7 s time constant here
    back = ph.read4ByteTxRx(port, 1, 132)[0]
    assert 355 < back < 390, back                         # 100 + 0.269 A / 1 mA
    assert signed(ph.read2ByteTxRx(port, 1, 126)[0], 16) <= 100
    assert ph.read1ByteTxRx(port, 1, 70)[0] == 0          # capped below stall: no overload error

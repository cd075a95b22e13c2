"""The driver core (plain Python over the real dynamixel-sdk) against the emulator on a pty."""
import math
import time
from pathlib import Path

import pytest

from tentacle_driver import config as driver_config
from tentacle_driver import control_table as ct
from tentacle_driver.driver_core import ERROR, OK, WARN, DriverError
from tentacle_sim.emulator import BusEmulator
from tentacle_model.commands import CommandError
from tentacle_sim.tendon_load import TendonLoad

REPO = Path(__file__).resolve().parents[3]
NAMES = ["winch_1", "winch_2"]
TICKS_PER_RAD = 4096 / (2 * math.pi)


@pytest.fixture
def rig(rig_core):
    opened = []

    def make(zeros=(1000, 6000), directions=(1, -1), baudrate=1_000_000, emulator=None, **overrides):
        emu = emulator or BusEmulator((1, 2), baudrate=baudrate, positions=dict(zip((1, 2), zeros)))
        opened.append(emu)
        return rig_core(emu.open(), zeros, directions, baudrate=baudrate, **overrides), emu

    yield make
    for emu in opened:
        emu.close()


class LossyBus(BusEmulator):
    """An emulator that loses the status packets ``lose(packet)`` picks: the servo executes the
    instruction, its reply never reaches the host ("There is no status packet!"), as noise on
    the bus does. ``lose`` runs on the bus thread."""

    lose = None

    def _execute(self, pk, host_baud, now):
        replies = super()._execute(pk, host_baud, now)
        if replies and self.lose is not None and self.lose(pk):
            self.stats["lost"] += 1
            return []
        return replies


def cycles(core, n, period=0.002):
    """``n`` control cycles; returns each one's readings."""
    every = []
    for _ in range(n):
        every.append(core.cycle())
        time.sleep(period)
    return every


def counters(core, key):
    return [int(d["values"][key]) for d in core.diagnostics()]


def run(core, seconds, period=0.005):
    end = time.monotonic() + seconds
    readings = []
    while time.monotonic() < end:
        readings = core.cycle()
        time.sleep(period)
    return readings


def test_set_up_configures_the_servos(rig):
    core, emu = rig()
    core.open()
    cfg = core.config
    for i in (1, 2):
        s = emu.servo(i)
        assert s.get("Operating Mode") == ct.CURRENT_BASED_POSITION_MODE and s.torque_on
        assert s.get("Return Delay Time") == cfg.return_delay_time_us // 2
        assert s.get("Profile Velocity") == round(ct.rad_s_to_velocity_units(cfg.profile_velocity))
        assert s.get("Profile Acceleration") == round(ct.rad_s2_to_acceleration_units(cfg.profile_acceleration))
        assert s.get("Current Limit") == round(cfg.current_limit / 2.69e-3)
    assert core.use_fast_read
    readings = core.cycle()
    # winch 2 starts at 6000 ticks: it powers up at 6000 - 4096 and the turn is recovered
    assert [r.name for r in readings] == NAMES
    assert [r.position for r in readings] == pytest.approx([0.0, 0.0], abs=1e-9)


def test_wrong_model_is_fatal(rig):
    core, emu = rig(model="XM430-W210")
    with pytest.raises(DriverError, match="servo ID 1: model number 1020, but the config says XM430-W210"):
        core.open()


def test_control_cycle_and_conversions(rig):
    core, emu = rig()
    core.open()
    emu.history.clear()
    assert core.set_command(["winch_2", "winch_1"], [-0.5, 1.2]) == ""
    readings = run(core, 1.2)
    assert emu.servo(1).goal == round(1000 + 1.2 * TICKS_PER_RAD)
    # direction -1; the emulator's goal is in the true multi-turn frame: the turn was recovered
    assert emu.servo(2).goal == round(6000 + 0.5 * TICKS_PER_RAD)
    assert [r.position for r in readings] == pytest.approx([1.2, -0.5], abs=2e-3)
    # one SYNC_WRITE then one FAST_SYNC_READ a cycle (a READ per servo only after a lost reply)
    names = [h[1] for h in emu.history if h[1] != "READ"]
    assert len(names) > 100 and names == ["SYNC_WRITE", "FAST_SYNC_READ"] * (len(names) // 2)
    # while moving: velocity in rad/s with the direction applied
    core.set_command(NAMES, [1.2, 0.5])
    readings = run(core, 0.15)
    assert readings[1].velocity == pytest.approx(core.config.profile_velocity, rel=0.02)
    assert readings[0].velocity == 0.0


def test_plain_sync_read_on_old_firmware(rig):
    emu = BusEmulator((1, 2), positions={1: 1000, 2: 6000}, firmware_version=44)
    core, emu = rig(emulator=emu)
    core.open()
    assert not core.use_fast_read
    emu.history.clear()
    assert len(core.cycle()) == 2
    assert [h[1] for h in emu.history] == ["SYNC_WRITE", "SYNC_READ"]


def test_clamp_and_reject(rig):
    core, emu = rig()
    core.open()
    warning = core.set_command(NAMES, [5.0, -9.0])
    assert "winch_1 +5.000 -> +3.000 rad" in warning and "winch_2 -9.000 -> -2.000 rad" in warning
    run(core, 0.05)
    assert emu.servo(1).goal == round(1000 + 3.0 * TICKS_PER_RAD)
    for bad, message in (([1.0, math.nan], "not finite"), ([1.0], "must match")):
        with pytest.raises(CommandError, match=message):
            core.set_command(NAMES[:len(bad)] if len(bad) == 2 else NAMES, bad)
    run(core, 0.05)
    assert emu.servo(1).goal == round(1000 + 3.0 * TICKS_PER_RAD)  # the rejected ones did nothing
    assert "last_rejected_command" in core.diagnostics()[0]["values"]


def test_watchdog_holds_position(rig):
    core, emu = rig(command_timeout=0.2)
    core.open()
    core.set_command(NAMES, [3.0, 0.0])  # 3 rad at 3 rad/s: still moving when commands stop
    run(core, 0.4)
    held = emu.servo(1).goal
    assert core.watchdog_active and held < round(1000 + 3.0 * TICKS_PER_RAD) - 100
    assert core.diagnostics()[0]["level"] == WARN and "watchdog" in core.diagnostics()[0]["message"]
    run(core, 0.4)
    assert emu.servo(1).goal == held and emu.servo(1).position == held  # stopped there
    core.set_command(NAMES, [0.5, 0.0])
    run(core, 0.05)
    assert not core.watchdog_active and emu.servo(1).goal == round(1000 + 0.5 * TICKS_PER_RAD)


def test_overload_stops_winding_that_way(rig):
    from tentacle_model import TendonDesign
    design = TendonDesign.from_yaml(REPO / "config/designs/paper_initial.yaml")
    load = TendonLoad(design, [1, 2], [1000, 6000], [1, -1])
    emu = BusEmulator((1, 2), positions={1: 1000, 2: 6000}, load_model=load)
    # tendon 1 reaches ~0.015 A (9 N x 0.01 m / 1.78 N m/A / ...) near 1 rad: set the limit low
    core, emu = rig(emulator=emu, overload_current=0.03)
    core.open()
    core.set_command(NAMES, [3.0, 0.0])
    readings = run(core, 1.5)
    stop = readings[0].position
    assert core.servos[0].overload == 1 and 0.5 < stop < 2.9
    assert abs(readings[0].current) > 0.03 * 0.8
    assert any("tendon overload" in msg for _, msg in core.log_lines)
    assert core.diagnostics()[0]["level"] == WARN and "overload" in core.diagnostics()[0]["message"]
    run(core, 0.3)
    assert core.servos[0].position <= stop + 0.01  # refused to wind further
    core.set_command(NAMES, [0.2, 0.0])            # unwinding relieves it and is allowed
    readings = run(core, 1.0)
    assert readings[0].position == pytest.approx(0.2, abs=0.01) and core.servos[0].overload == 0


def test_hardware_error_reported_other_servo_carries_on_reboot_recovers(rig):
    core, emu = rig()
    core.open()
    core.set_command(NAMES, [0.5, 0.5])
    run(core, 0.4)
    emu.command("hardware_error 1 0x20")
    core.set_command(NAMES, [0.5, -0.5])
    readings = run(core, 0.6)
    diag = core.diagnostics()
    assert diag[0]["level"] == ERROR and "overload error" in diag[0]["message"]
    assert diag[0]["hardware_id"] == "dynamixel ID 1" and diag[0]["values"]["hardware_error_status"] == "0x20"
    assert diag[1]["level"] == OK and readings[1].position == pytest.approx(-0.5, abs=2e-3)
    assert "ID 1 rebooted" in core.reboot_faulted()
    readings = run(core, 0.5)
    assert core.servos[0].online and not core.servos[0].hardware_error
    assert core.diagnostics()[0]["level"] == OK
    # the reboot lost the turn count (1000 + 0.5 rad) but the position is continuous
    assert readings[0].position == pytest.approx(0.5, abs=2e-3)


def test_servo_drops_off_and_comes_back(rig):
    core, emu = rig(offline_after_failures=2, reconnect_period=0.2)
    core.open()
    core.set_command(NAMES, [0.3, 0.3])
    run(core, 0.3)
    emu.command("offline 2")
    core.set_command(NAMES, [0.6, 0.3])
    readings = run(core, 0.5)
    assert [r.name for r in readings] == ["winch_1"] and readings[0].position == pytest.approx(0.6, abs=2e-3)
    diag = core.diagnostics()[1]
    assert diag["level"] == ERROR and "not answering" in diag["message"] and diag["hardware_id"] == "dynamixel ID 2"
    emu.command("online 2")
    readings = run(core, 0.5)
    assert [r.name for r in readings] == NAMES and core.diagnostics()[1]["level"] == OK
    assert readings[1].position == pytest.approx(0.3, abs=2e-3)


def test_corrupted_and_late_replies(rig):
    core, emu = rig(offline_after_failures=3)
    core.open()
    emu.command("corrupt_next 1")
    readings = core.cycle()  # the fast read is corrupted; single reads fill in
    assert [r.name for r in readings] == NAMES and all(s.online for s in core.servos)
    # 10 %: a servo then misses a cycle (fast read and its single read both hit) with p = 0.01,
    # and three cycles in a row (offline) about once in 10^6; at 30 % that was once in ~5 runs
    # counted in corrupted replies, not seconds: a busy machine runs fewer cycles in a given time
    emu.command("corrupt 0.1")
    end = time.monotonic() + 20.0
    while emu.stats["corrupted"] < 20 and time.monotonic() < end:
        core.cycle()
        assert all(s.online for s in core.servos), "a servo went offline at 10 % corrupted replies"
        time.sleep(0.002)
    emu.command("corrupt 0")
    assert emu.stats["corrupted"] >= 20, f"only {emu.stats['corrupted']} replies corrupted in 20 s"
    emu.command("late 2 0.001")  # within the reply timeout: no harm
    assert [r.name for r in run(core, 0.1)] == NAMES
    # beyond the longest reply timeout (REPLY_WAIT_MAX_MS, 50 ms, whatever the round trips
    # measured so far): each group read waits for ID 2 and misses. (Its retries may take up
    # the late reply of the try before: a reply that comes is an answer.)
    emu.command("late 2 0.08")
    before = counters(core, "missed_reads")
    cycles(core, 5)
    assert counters(core, "missed_reads")[1] - before[1] >= 5
    assert float(core.diagnostics()[1]["values"]["reply_timeout_ms"]) <= 50.0


def test_shutdown_policies(rig):
    for policy, torque in (("hold", True), ("disable", False)):
        core, emu = rig(on_shutdown=policy)
        core.open()
        core.set_command(NAMES, [0.4, 0.0])
        run(core, 0.1)
        core.shutdown()
        assert emu.servo(1).torque_on == torque
        if torque:  # it stops near where it was (the profile's stopping distance), short of 0.4 rad
            time.sleep(0.4)
            assert emu.servo(1).position == emu.servo(1).goal < 1000 + 0.4 * TICKS_PER_RAD - 50


def test_homing_records_zero_offsets(rig, tmp_path):
    core, emu = rig()
    core.open()
    core.set_command(NAMES, [0.7, -0.2])
    run(core, 0.6)
    zeros = core.home()
    assert zeros == [round(1000 + 0.7 * TICKS_PER_RAD), round(6000 + 0.2 * TICKS_PER_RAD)]
    readings = run(core, 0.1)
    assert [r.position for r in readings] == pytest.approx([0.0, 0.0], abs=2e-3)
    path = tmp_path / "rig.yaml"
    path.write_text((REPO / "config/driver/xm430_rig.yaml").read_text())
    driver_config.save_zero_offsets(path, zeros)
    assert [w.zero_offset for w in driver_config.load(path).winches] == zeros
    emu.command("offline 1")
    run(core, 0.2)
    with pytest.raises(DriverError, match="homing needs every servo"):
        core.home()


def test_at_57600_baud(rig):
    core, emu = rig(baudrate=57600)
    core.open()
    core.set_command(NAMES, [0.1, 0.1])
    readings = run(core, 0.4, period=0.0)
    assert [r.position for r in readings] == pytest.approx([0.1, 0.1], abs=2e-3)


def test_set_up_retries_each_transaction_whose_status_packet_is_lost(rig):
    emu = LossyBus((1, 2), positions={1: 1000, 2: 6000})
    count = [0]

    def every_second(_packet):  # of the first 200 status packets
        count[0] += 1
        return count[0] <= 200 and count[0] % 2 == 0
    emu.lose = every_second
    core, emu = rig(emulator=emu)
    core.configure()  # (raises when no servo could be set up)
    assert all(s.online for s in core.servos), [s.problem for s in core.servos]
    assert emu.stats["lost"] >= 20  # every transaction of the set-up had its reply lost once
    cfg = core.config
    for i in (1, 2):
        s = emu.servo(i)
        assert s.get("Operating Mode") == ct.CURRENT_BASED_POSITION_MODE and not s.torque_on
        assert s.get("Return Delay Time") == cfg.return_delay_time_us // 2
        assert s.get("Profile Acceleration") == round(ct.rad_s2_to_acceleration_units(cfg.profile_acceleration))
        assert s.get("Indirect Address 1") == ct.address("Hardware Error Status")
    core.enable()
    assert [emu.servo(i).torque_on for i in (1, 2)] == [True, True]
    assert [r.name for r in core.cycle()] == NAMES


def test_a_missed_read_is_retried_in_the_cycle_and_counted(rig):
    emu = LossyBus((1, 2), positions={1: 1000, 2: 6000})
    core, emu = rig(emulator=emu, offline_after_failures=1)  # one unanswered cycle: offline
    core.open()
    reads, missed, recovered = (counters(core, k) for k in ("reads", "missed_reads", "retries_recovered"))
    start = len(emu.history)
    first = set()

    def group_and_first_read(packet):  # every group read's reply lost, and each servo's next READ's
        if packet.name == "FAST_SYNC_READ":
            first.clear()
            return True
        if packet.name == "READ" and packet.packet_id not in first:
            first.add(packet.packet_id)
            return True
        return False
    emu.lose = group_and_first_read
    for readings in cycles(core, 20):
        assert [r.name for r in readings] == NAMES, core.diagnostics()
    assert all(s.online and not s.failures for s in core.servos)
    assert all(d["level"] == OK for d in core.diagnostics())
    sent = list(emu.history)[start:]
    for k, i in enumerate((1, 2)):
        attempts = sum(1 for _, name, pid in sent if name == "FAST_SYNC_READ" or (name == "READ" and pid == i))
        assert counters(core, "reads")[k] - reads[k] == attempts >= 60
        assert counters(core, "retries_recovered")[k] - recovered[k] == 20
        # each read either missed or brought the servo (the group reads never did)
        assert (counters(core, "missed_reads")[k] - missed[k]) + 20 == attempts


def test_reply_timeout_follows_the_measured_round_trips(rig):
    core, emu = rig(usb_latency_timer_ms=4.0)  # the rig's: 2 x 4 + 2 = 10 ms, the floor
    core.open()

    def timeout_rule():  # max(floor, min(cap, 2 x p99)), ms
        values = core.diagnostics()[1]["values"]
        p99, timeout = float(values["rtt_p99_ms"]), float(values["reply_timeout_ms"])
        return timeout == pytest.approx(max(10.0, min(50.0, 2 * p99)), abs=0.06)
    assert timeout_rule()
    emu.command("late 2 0.008")  # within the floor: the group reads take >= 8 ms from now on
    cycles(core, 80)
    values = core.diagnostics()[1]["values"]
    assert float(values["rtt_p99_ms"]) >= 8.0 and float(values["rtt_p50_ms"]) > 0
    assert float(values["reply_timeout_ms"]) >= 16.0 and timeout_rule()
    # 12 ms: beyond the floor, which would miss every group read, but within twice the p99
    emu.command("late 2 0.012")
    reads, missed = counters(core, "reads"), counters(core, "missed_reads")
    for readings in cycles(core, 100):
        assert core.servos[1].online, core.diagnostics()[1]["message"]
    new_reads = counters(core, "reads")[1] - reads[1]
    assert counters(core, "missed_reads")[1] - missed[1] < new_reads / 2
    assert float(core.diagnostics()[1]["values"]["reply_timeout_ms"]) >= 24.0 and timeout_rule()

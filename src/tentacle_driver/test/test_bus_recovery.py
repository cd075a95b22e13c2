"""The bus going away and coming back (U2D2 unplugged and plugged in, hub reset, emulator restarted).

In process: the driver core against emulators on a pty behind a symlink (as a restarted
``bus_emulator`` re-creates its ``link``), the pty vanishing at chosen moments. In real
processes: ``driver_node`` with ``bus_emulator`` killed (SIGKILL) and restarted on the same
link at random moments of the driver's cycle.

A restarted emulator is a power-cycled bus: factory RAM (position mode, no profile, Return
Delay Time 500 µs, torque off) and the servos at their zero offsets (θ_A = 0).
"""
import math
import os
import random
import re
import termios
import threading
import time
from pathlib import Path

import pytest

from tentacle_driver import config as driver_config
from tentacle_driver import control_table as ct
from tentacle_driver.driver_core import ERROR, OK, ControlLoop
from tentacle_sim.emulator import BusEmulator

REPO = Path(__file__).resolve().parents[3]
NAMES = ["winch_1", "winch_2"]
ZEROS = (1000, 6000)
TICKS_PER_RAD = 4096 / (2 * math.pi)
BACK_WITHIN_S = 2.0  # both servos read and commanded again within this of the bus answering
MEANWHILE_FRESH_S = 8.0  # the graph's watchdog (s): a command sent before a restart is fresh after it


class VanishingEmulator(BusEmulator):
    """An emulator whose pty vanishes (master and slave closed) when the host sends ``die_on``.

    The host is then waiting for the reply: the pty goes away mid-transaction, as when the
    emulator is killed, or the U2D2 unplugged, while the driver reads.
    """

    die_on = None

    def _execute(self, pk, host_baud, now):
        if self.die_on is not None and pk.name == self.die_on:
            self.vanish()
            raise OSError("pty gone")  # ends the emulator's thread
        return super()._execute(pk, host_baud, now)

    def vanish(self):
        self._stop.set()
        for fd in (self._master, self._slave):
            if fd is not None:
                os.close(fd)
        self._master = self._slave = None


class LinkedBus:
    """Emulators started one after another behind one symlink (the driver's ``port``)."""

    def __init__(self, link: Path):
        self.link = link
        self.emu = None
        self.all = []

    def start(self, emulator=None) -> BusEmulator:
        emu = emulator or VanishingEmulator((1, 2), positions=dict(zip((1, 2), ZEROS)))
        port = emu.open()
        tmp = self.link.with_name(self.link.name + ".new")
        if os.path.lexists(tmp):
            os.unlink(tmp)
        os.symlink(port, tmp)
        os.replace(tmp, self.link)  # as the emulator node: the link now leads to the new pty
        self.emu = emu
        self.all.append(emu)
        return emu

    def kill(self):
        """The bus goes away: the pty is closed (the host's open port is hung up)."""
        self.emu.close()  # (after its thread ended: a closed fd number may be reused at once)

    def close(self):
        for emu in self.all:
            emu.close()


def kill_seed(default: int) -> int:
    """The seed of a test's random kill moments: fixed, so a failure replays; another one is
    tried with TENTAMORPH_KILL_SEED=N (the seed is printed with the timings)."""
    return int(os.environ.get("TENTAMORPH_KILL_SEED", default))


@pytest.fixture
def linked(tmp_path, rig_core):
    made = []

    def make(first=None, **overrides):
        bus = LinkedBus(tmp_path / "bus")
        bus.start(first)
        made.append(bus)
        # rig_core's long watchdog: a command from before the loss would still be followed,
        # were it not refused
        return rig_core(bus.link, ZEROS, **overrides), bus

    yield make
    for bus in made:
        bus.close()


def run(core, seconds, period=0.005):
    end = time.monotonic() + seconds
    every = []
    while time.monotonic() < end:
        every.append(core.cycle())
        time.sleep(period)
    return every


def run_until_both(core, timeout, period=0.005):
    """Cycle until one cycle reads both servos; returns (seconds it took, every cycle's readings)."""
    start = time.monotonic()
    every = []
    while time.monotonic() - start < timeout:
        readings = core.cycle()
        every.append(readings)
        if [r.name for r in readings] == NAMES:
            return time.monotonic() - start, every
        time.sleep(period)
    pytest.fail(f"the servos were not read again within {timeout} s: "
                f"{[d['message'] for d in core.diagnostics()]}")


def logged(core, text):
    return [msg for _, msg in core.log_lines if text in msg]


def assert_set_up_again(core, emu):
    """Every RAM item of the set-up is written again on a (power-cycled) servo."""
    cfg = core.config
    for i in (1, 2):
        s = emu.servo(i)
        assert s.get("Operating Mode") == ct.CURRENT_BASED_POSITION_MODE and s.torque_on
        assert s.get("Return Delay Time") == cfg.return_delay_time_us // 2
        assert s.get("Profile Velocity") == round(ct.rad_s_to_velocity_units(cfg.profile_velocity))
        assert s.get("Profile Acceleration") == round(ct.rad_s2_to_acceleration_units(cfg.profile_acceleration))
        assert s.get("Current Limit") == round(cfg.current_limit / 2.69e-3)
        assert s.get("Indirect Address 1") == ct.address("Hardware Error Status")


def test_pty_vanishes_mid_read_then_the_bus_returns_power_cycled(linked):
    core, bus = linked()
    core.open()
    core.set_command(NAMES, [0.4, -0.3])
    readings = run(core, 0.6)[-1]
    assert [r.position for r in readings] == pytest.approx([0.4, -0.3], abs=2e-3)

    # the pty vanishes while the driver waits for the fast read's reply
    bus.emu.die_on = "FAST_SYNC_READ"
    assert core.cycle() == []
    assert core.port_problem and not any(s.online for s in core.servos)
    assert re.search("read failed|readiness to read", core.port_problem), core.port_problem
    diag = core.diagnostics()
    assert all(d["level"] == ERROR and d["message"].startswith("port lost at ") for d in diag)
    assert diag[0]["values"]["port"].startswith("lost") and diag[0]["values"]["port_lost_at"] != "-"

    # the way down: no stale winch_states, the link leads nowhere, commands are taken but not written
    core.set_command(NAMES, [1.5, 1.0])
    assert not any(run(core, 0.6))
    # the link leads to the closed pty's number: nothing there, or, where other programs open
    # ptys (another test beside this one), already someone else's pty, which is never opened
    assert re.search("cannot open|waiting for the path to be re-made", core.diagnostics()[0]["message"])
    core.set_command(NAMES, [1.5, 1.0])  # fresh (well within the watchdog) when the bus returns

    emu = bus.start()  # factory RAM, servos at their zero offsets
    took, every = run_until_both(core, BACK_WITHIN_S)
    print(f"\nin process, pty gone mid-read: both servos read again {took * 1000:.0f} ms after the bus returned")
    assert_set_up_again(core, emu)
    # the first goal is the present position, not the command that came meanwhile
    for i in (1, 2):
        assert emu.servo(i).goal == emu.servo(i).position == ZEROS[i - 1]
    readings = run(core, 0.4)[-1]
    assert [r.position for r in readings] == pytest.approx([0.0, 0.0], abs=2e-3)
    assert emu.servo(1).goal == ZEROS[0] and emu.servo(2).goal == ZEROS[1]

    diag = core.diagnostics()
    for d in diag:
        v = d["values"]
        assert d["level"] == OK and v["port"] == "open" and v["recoveries"] == "1" and v["port_losses"] == "1"
        assert v["port_lost_at"] == v["lost_at"] < v["port_reopened_at"] <= v["back_at"]
        assert "until a new winch_commands" in v["goal"]
    assert logged(core, "port lost at") and logged(core, "reopened at") and len(logged(core, "back at")) == 2

    # a new command is followed again (torque on, extended mode, profile)
    core.set_command(NAMES, [0.5, -0.2])
    readings = run(core, 0.7)[-1]
    assert [r.position for r in readings] == pytest.approx([0.5, -0.2], abs=2e-3)
    assert core.diagnostics()[0]["values"]["goal"] == "winch_commands"


def test_bus_killed_between_cycles_is_a_port_loss(linked):
    """The next packet's clearPort (tcflush) on the hung-up tty raises termios.error, not an OSError."""
    core, bus = linked()
    core.open()
    run(core, 0.1)
    bus.kill()
    assert core.cycle() == []
    assert core.port_problem, [d["message"] for d in core.diagnostics()]
    print(f"\nbus killed between cycles: {core.port_problem}")
    bus.start()
    took, _ = run_until_both(core, BACK_WITHIN_S)
    print(f"\nin process, pty gone between cycles ({core.diagnostics()[0]['values']['port_lost_at']}): "
          f"both servos read again {took * 1000:.0f} ms after the bus returned")
    assert_set_up_again(core, bus.emu)


def test_termios_error_mid_transaction_reopens_the_port(linked):
    """A termios.error (not an OSError) is a port error: reopened, not left to fail every cycle."""
    core, bus = linked()
    core.open()
    run(core, 0.1)
    ser = core.port.ser
    real_flush = ser.reset_input_buffer
    calls = []

    def failing_flush():
        calls.append(1)
        raise termios.error(5, "Input/output error")

    ser.reset_input_buffer = failing_flush
    assert core.cycle() == []  # the SDK was inside txPacket (port marked busy) when it raised
    assert calls and core.port_problem == "port error: termios: [Errno 5] Input/output error"
    ser.reset_input_buffer = real_flush
    took, _ = run_until_both(core, BACK_WITHIN_S)
    assert core.port is not None and core.port.ser is not ser  # a new port handler on the same path
    assert core.port.is_using is False and len(logged(core, "back at")) == 2


def test_busy_flag_left_by_an_interrupted_transaction_is_cleared(linked):
    """dynamixel-sdk sets is_using for a transaction; one cut short by an exception leaves it set."""
    core, bus = linked()
    core.open()
    core.port.is_using = True
    for _ in range(5):
        assert [r.name for r in core.cycle()] == NAMES
    assert all(s.online for s in core.servos) and not core.port_problem


def test_link_re_made_while_the_servos_are_silent(linked):
    """The old pty still open but silent, the link re-made to a new one: reopened by path."""
    core, bus = linked(offline_after_failures=1)
    core.open()
    old = bus.emu
    old.command("offline 1")
    old.command("offline 2")
    run(core, 0.1)
    assert not any(s.online for s in core.servos) and not core.port_problem
    emu = bus.start()  # the old emulator lives on, silent
    took, _ = run_until_both(core, core.config.reconnect_period + BACK_WITHIN_S)
    assert logged(core, "was re-made: it now leads to") and logged(core, "reopened at")
    assert_set_up_again(core, emu)
    old.close()


def test_homing_while_holding_after_the_return(linked):
    """The hold after a return is a position, not an angle: homing (a new zero) does not move it."""
    core, bus = linked()
    core.open()
    run(core, 0.1)
    bus.kill()
    core.cycle()
    emu = bus.start(VanishingEmulator((1, 2), positions={1: 1500, 2: 6500}))  # came back elsewhere
    run_until_both(core, BACK_WITHIN_S)
    assert core.home() == [1500, 6500]
    readings = run(core, 0.3)[-1]
    assert [r.position for r in readings] == pytest.approx([0.0, 0.0], abs=2e-3)
    assert emu.servo(1).goal == 1500 and emu.servo(2).goal == 6500


def test_stale_link_to_a_reused_pty_number_is_not_opened(linked):
    """A killed emulator leaves its link; the pty's number is soon another program's.

    The driver must not open (and drive) whatever now has that number: it waits for the
    link to be re-made.
    """
    core, bus = linked()
    core.open()
    run(core, 0.1)
    target = os.path.realpath(bus.link)
    bus.kill()
    assert core.cycle() == [] and core.port_problem  # lost: the driver closed its end too
    strangers = []
    try:
        while len(strangers) < 20:  # the lowest free number is taken first
            strangers.append(os.openpty())
            if os.ttyname(strangers[-1][1]) == target:
                break
        else:
            pytest.skip(f"{target} was taken by another process meanwhile")
        master = strangers[-1][0]
        os.set_blocking(master, False)
        run(core, 0.6)  # reopening is tried every 0.25 s
        with pytest.raises(BlockingIOError):
            os.read(master, 1024)  # not one byte written to the stranger's pty
        assert "waiting for the path to be re-made" in core.diagnostics()[0]["message"]
        assert core.port_problem and not logged(core, "reopened at")
    finally:
        for fds in strangers:
            for fd in fds:
                os.close(fd)
    emu = bus.start()
    run_until_both(core, BACK_WITHIN_S)
    assert_set_up_again(core, emu)


def test_recovers_from_kills_at_random_moments_of_the_running_loop(linked):
    """The control loop in its thread; the pty closed at random times, mid-transaction or not."""
    core, bus = linked()
    core.open()
    cycles = []
    got_both = threading.Event()

    def on_cycle(readings, t):
        names = [r.name for r in readings]
        cycles.append((time.monotonic(), names))
        if names == NAMES:
            got_both.set()

    loop = ControlLoop(core, on_cycle)
    loop.start()
    seed = kill_seed(11)
    rng = random.Random(seed)
    times = []
    try:
        for k in range(8):
            got_both.clear()
            assert got_both.wait(BACK_WITHIN_S + 1), f"seed {seed}: not running before kill {k}"
            time.sleep(rng.uniform(0.0, 0.2))
            bus.kill()
            t_kill = time.monotonic()
            time.sleep(rng.uniform(0.05, 0.6))
            lost = [c for c in cycles if c[0] > t_kill + 0.05 and c[1]]
            assert not lost, f"seed {seed}: states published while the bus was gone: {lost[:3]}"
            got_both.clear()
            n = len(cycles)
            bus.start()
            t_back = time.monotonic()
            assert got_both.wait(BACK_WITHIN_S), f"seed {seed}: kill {k}: not back within {BACK_WITHIN_S} s"
            first = next(c for c in cycles[n:] if c[1] == NAMES)
            times.append(first[0] - t_back)
    finally:
        loop.stop()
    print(f"\nin process, loop thread, seed {seed}: back after " + ", ".join(f"{t * 1000:.0f}" for t in times) + " ms")
    assert loop.error is None, repr(loop.error)
    assert max(times) < BACK_WITHIN_S and core.port_losses == 8


# -- real processes: driver_node, and bus_emulator killed (SIGKILL) and restarted --------------

NS = "/tentacle"


def _stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class Graph:
    """``driver_node`` on the link of a ``bus_emulator`` that is killed and restarted."""

    def __init__(self, launch, ros, tmp_path, emulator_args=(), latency_ms=None):
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from tentacle_interfaces.contract import qos_profile

        self.JointState = JointState
        self.launch, self.ros = launch, ros
        self.cfg = tmp_path / "rig.yaml"
        text = (REPO / "config/driver/xm430_rig.yaml").read_text()
        if latency_ms is not None:
            text, n = re.subn(r"^usb_latency_timer_ms: *\S+", f"usb_latency_timer_ms: {latency_ms}", text, flags=re.M)
            assert n == 1
        # A command sent while the bus is gone must still be fresh when it returns (the driver
        # must hold anyway): a watchdog long enough for the emulator's restart, so the test stops
        # sending before the restart and no command of its own can be delivered after the return
        # (on a busy machine DDS hands a command over a few hundred ms late).
        text, n = re.subn(r"^command_timeout_s: *\S+", f"command_timeout_s: {MEANWHILE_FRESH_S}", text, flags=re.M)
        assert n == 1
        self.cfg.write_text(text)
        driver_config.save_zero_offsets(self.cfg, [300, 5000])
        self.link = tmp_path / "bus"
        self.emulator_args = list(emulator_args)
        self.states, self.diags = [], []  # (receive time, message)
        node = ros.node
        node.create_subscription(JointState, f"{NS}/winch_states", lambda m: self.states.append((time.monotonic(), m)),
                                 qos_profile("winch_states"))
        node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: self.diags.append((time.monotonic(), m)),
                                 qos_profile("/diagnostics"))
        self.commands = node.create_publisher(JointState, f"{NS}/winch_commands", qos_profile("winch_commands"))
        emulator = self.start_emulator()
        ros.wait_for(lambda: "bus_emulator: port" in emulator.output(), 30, "the emulator's port line")
        self.driver = launch("tentacle_driver", "driver_node", "--ros-args", "-r", f"__ns:={NS}",
                             "-p", f"config:={self.cfg}", "-p", f"port:={self.link}", "-p", "require_homing:=false")
        ros.wait_for(lambda: self.both_since(0), 30, "winch_states naming both servos")
        ros.wait_for(lambda: self.commands.get_subscription_count() > 0, 15, "driver subscribing winch_commands")
        self.recoveries = 0

    def start_emulator(self):
        self.emulator = self.launch("tentacle_sim", "bus_emulator", "--ros-args", "-r", f"__ns:={NS}",
                                    "-p", f"config:={self.cfg}", "-p", f"link:={self.link}", *self.emulator_args)
        return self.emulator

    def both_since(self, n):
        return next(((t, m) for t, m in self.states[n:] if list(m.name) == NAMES), None)

    def command(self, position):
        self.commands.publish(self.JointState(name=NAMES, position=list(position)))

    def statuses_since(self, since):
        """(stamp, {winch: DiagnosticStatus}) of the latest driver diagnostics received after ``since``."""
        for t, arr in reversed(self.diags):
            if t < since:
                return None
            found = {st.name.rsplit(" ", 1)[-1]: st for st in arr.status if st.name.startswith("tentacle_driver: ")}
            if set(found) == set(NAMES):
                return arr.header.stamp, found
        return None

    def kill_and_restart(self, rng, meanwhile, target):
        """SIGKILL the emulator at a random moment and restart it; checks the way down and back.

        Returns the seconds from the new emulator's port line to the first winch_states
        naming both servos.
        """
        from diagnostic_msgs.msg import DiagnosticStatus

        ros = self.ros
        time.sleep(rng.uniform(0.0, 0.5))  # a random moment of the driver's 10 ms cycle
        n_kill = len(self.states)
        self.emulator.proc.kill()  # kill -9: the pty vanishes with whatever was on it
        self.emulator.proc.wait()
        t_kill = time.monotonic()

        # the way down: ERROR at once, no winch_states after it, a command meanwhile taken but not written
        def port_lost():
            got = self.statuses_since(t_kill)
            if got and all(st.level == DiagnosticStatus.ERROR and st.message.startswith("port lost at ")
                           for st in got[1].values()):
                return got
        stamp_down = _stamp_ns(ros.wait_for(port_lost, 10, "diagnostics ERROR: port lost")[0])
        end = time.monotonic() + rng.uniform(0.1, 1.0)
        while time.monotonic() < end:
            self.command(meanwhile)
            time.sleep(0.02)
        t_last_command = time.monotonic()  # fresh for MEANWHILE_FRESH_S: still fresh when the bus answers
        emulator = self.start_emulator()
        n_restart = len(self.states)
        deadline = time.monotonic() + 30
        while "bus_emulator: port" not in emulator.output():
            assert time.monotonic() < deadline, "the restarted emulator printed no port line"
            time.sleep(0.002)
        t_port = time.monotonic()
        stale = [m for _, m in self.states[n_kill:n_restart] if _stamp_ns(m.header.stamp) > stamp_down]
        assert not stale, f"winch_states published while the bus was gone: {stale[:2]}"

        t_back, first = ros.wait_for(lambda: self.both_since(n_restart), 10, "both servos back")
        took = t_back - t_port
        assert t_back - t_last_command < MEANWHILE_FRESH_S, "the command of meanwhile went stale: the hold is untested"
        # the first goals are the present positions (θ_A = 0, the restarted servos' zero
        # offsets), not the command that came meanwhile: nothing moves until a new one
        ros.wait_for(lambda: time.monotonic() > t_back + 0.6, 5, "0.6 s of holding")
        after = [m for _, m in self.states[n_restart:] if list(m.name) == NAMES]
        worst = max(abs(p) for m in after for p in m.position)
        assert worst < 0.02, f"moved {worst:.3f} rad after the bus returned, toward the old command {meanwhile}"
        self.recoveries += 1

        def recovered():
            got = self.statuses_since(t_port)
            if not got or any(st.level == DiagnosticStatus.ERROR for st in got[1].values()):
                return None
            return got
        for st in ros.wait_for(recovered, 10, "diagnostics: servos back")[1].values():
            v = {kv.key: kv.value for kv in st.values}
            # (>=: a servo may also have missed reads on its own under load and come back)
            assert v["port"] == "open" and int(v["recoveries"]) >= self.recoveries, v
            assert v["port_lost_at"] <= v["lost_at"] < v["port_reopened_at"] <= v["back_at"], v

        def reached():  # commanded again: torque on, extended mode, profile
            self.command(target)
            time.sleep(0.05)
            m = self.states[-1][1]
            return list(m.name) == NAMES and max(abs(p - q) for p, q in zip(m.position, target)) < 2e-3
        ros.wait_for(reached, 10, f"the winches following {target} after the restart")
        return took


def _report(capsys, text):
    with capsys.disabled():
        print(text, flush=True)


def test_driver_node_recovers_from_emulator_killed_and_restarted(launch, ros, tmp_path, capsys):
    graph = Graph(launch, ros, tmp_path)
    seed = kill_seed(12)
    rng = random.Random(seed)
    times = []
    for k in range(5):
        times.append(graph.kill_and_restart(rng, meanwhile=(1.0, -0.8), target=(0.3 * (-1) ** k, 0.2)))
    _report(capsys, f"\nemulator kill -9 / restart x5 (seed {seed}): both servos back "
                    + ", ".join(f"{t * 1000:.0f}" for t in times) + " ms after the emulator's port line")
    assert max(times) < BACK_WITHIN_S, times
    assert graph.driver.alive()
    out = graph.driver.output()
    assert out.count(f"port {graph.link} reopened at") == 5 and out.count(": back at ") >= 10


def test_driver_node_recovers_when_the_pty_vanishes_mid_read(launch, ros, tmp_path, capsys):
    """Late replies keep the driver waiting in its read most of each cycle when the emulator is killed."""
    graph = Graph(launch, ros, tmp_path, latency_ms=16,  # reply timeout 34 ms
                  emulator_args=["-p", "faults:=['late 1 0.012', 'late 2 0.012']"])
    seed = kill_seed(13)
    rng = random.Random(seed)
    times = [graph.kill_and_restart(rng, meanwhile=(-0.7, 0.9), target=(0.2, -0.2 * (-1) ** k)) for k in range(3)]
    reasons = re.findall(r"port lost at \S+: port error: ([^;]*);", graph.driver.output())
    _report(capsys, f"\nemulator kill -9 mid-read x3 (seed {seed}): both servos back "
                    + ", ".join(f"{t * 1000:.0f}" for t in times) + f" ms after the port line; errors seen: {reasons}")
    assert len(reasons) == 3 and any(re.search("read failed|readiness to read", r) for r in reasons), reasons
    assert max(times) < BACK_WITHIN_S, times
    assert graph.driver.alive()

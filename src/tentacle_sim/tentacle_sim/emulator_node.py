"""``ros2 run tentacle_sim bus_emulator``: the rig's servo bus on a pseudo-terminal.

Prints ``bus_emulator: port <path>`` once the pty is open; point the driver at it
(``--ros-args -p port:=<path>``, or at ``link``). Settings are ROS parameters
(``--ros-args -p name:=value``):

    config (string): driver YAML whose servo IDs, model, baud rate, zero offsets,
        directions and design are emulated (default ``config/driver/xm430_rig.yaml``; the
        driver's homing file is not applied: the emulated servos are the hardware). Every file
        parameter: a relative path from the working directory, then from the share directory
        that ships it (:func:`tentacle_model.paths.resolve_input`).
    baudrate (int): the servos' baud rate, overrides the config's (0 keeps it).
    firmware_version (int): below 45 the servos have no Fast Sync Read (default 48).
    load_model (bool): present current from the true chain's tendon tensions (default true).
    link (string): also make this path a symlink to the pty ('' for none).
    boot_time_s (double): silence after REBOOT (default 0.05 s).
    faults (string[]): fault commands applied at start, e.g. ``['late 2 0.002']``.
    seed (int): for the corruption faults and ``initial_angles: random``.
    initial_angles (string): ``config`` (default): each shaft starts at its config zero
        offset, the winch at θ_A = 0 with its tendon just taut; ``random``: an unhomed rig,
        each winch's θ_A = 0 at a seeded random angle in 0..4095 ticks, which the driver's
        config does not know until it is homed, and its shaft unwound (tendon slack) by
        100..1023 ticks from there, as assembled. With ``-p baudrate:=57600`` this is a
        factory-fresh rig (servos at 57,600 bps, the IDs as configured).
    design_file (string): design YAML, overrides the driver config's ``design`` ('' keeps it).
    build_file (string): design YAML of the true build (e.g. written by ``emulation-build``);
        '' = the design itself. Same M and N as the design.
    physical_chain (string): non-idealities YAML (``config/emulation/physical_chain.yaml``):
        the servos' load and the true joint angles come from a
        :class:`~tentacle_sim.physical_chain.PhysicalChain` of the build; '' = the ideal
        model (``tentacle_model.solve`` of the build).
    truth_rate_hz (double): how often the true chain is stepped from the servos' present
        shaft angles and ``true_joint_states`` published, Hz (default 100, in (0, 1000]).

Topics: ``true_joint_states`` (contract topic, sensor_msgs/JointState, joint_1..joint_N, rad,
stamped with the time the shaft angles were read) at ``truth_rate_hz``: the physical chain's
joint angles, or the ideal model's of the build without one. The servos' Present Current
follows the chain's winch torques (updated at the same rate). The node is only the ROS side:
the servo bus runs in a child process (:mod:`tentacle_sim.bus_process`), the chain, ideal or
physical, in another (:mod:`tentacle_sim.chain_process`, one step behind the servos at most),
so that neither a solver nor an rclpy call ever delays a servo's reply; both stop with the
node (:mod:`tentacle_sim.child`). Emulation only: no product node uses it.

Faults on command: publish a fault command (std_msgs/String) to ``~/fault``, e.g.
``offline 2``, ``online 2``, ``hardware_error 1 0x20``, ``late 2 0.005``, ``corrupt 0.1``,
``corrupt_next 3``, ``turn 1 2048`` (see :data:`tentacle_sim.emulator.FAULT_COMMANDS`), and
``taut 1``: a person's hand turning winch 1 (torque off) until its tendon is just taut, as
when homing (the true zero, to within about 10 ticks). ``tentacle-emulator-fault 'taut 1'``
publishes one from a shell.
The servos start with the winches at θ_A = 0 unless ``initial_angles`` is ``random``.
"""
from __future__ import annotations

import os
import random
import sys

from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from tentacle_model import DesignError, TendonDesign
from tentacle_interfaces.contract import qos_profile
from tentacle_model.names import joint_names
from tentacle_model.paths import EMULATION, resolve_input
from tentacle_ros.node_main import spin_node
from tentacle_ros.params import declare

from tentacle_driver import config as driver_config
from tentacle_driver import control_table as ct
from .bus_process import BusProcess
from .chain_process import ChainProcess
from .physical_chain import NonIdealities
from .tendon_load import ChainLoad


def _design(param: str, path: str) -> TendonDesign:
    try:
        return TendonDesign.from_yaml(path)
    except (OSError, DesignError) as exc:
        raise ValueError(f"{param}: cannot use {path}: {exc}") from None


class BusEmulatorNode(Node):
    def __init__(self):
        super().__init__("bus_emulator")
        config = declare(self, "config", driver_config.DEFAULT_CONFIG, (
            "driver YAML whose servo IDs, model, baud rate, zero offsets, directions and design are emulated"))
        cfg = driver_config.load(driver_config.resolve(config))
        baudrate = declare(self, "baudrate", 0, "the servos' baud rate, overrides the config's (0 keeps it)",
                           unit="bit/s", minimum=0, maximum=10_500_000) or cfg.baudrate
        firmware = declare(self, "firmware_version", 48, "reported firmware version; below 45 no Fast Sync Read",
                           minimum=0, maximum=255)
        use_load = declare(self, "load_model", True, "present current from the design's tendon tensions")
        self.link = declare(self, "link", "", "also make this path a symlink to the pty ('' for none)")
        boot = declare(self, "boot_time_s", 0.05, "silence after REBOOT", unit="s", minimum=0.0, maximum=60.0)
        faults = declare(self, "faults", [""], "fault commands applied at start, e.g. 'late 2 0.002' ('' = none)",
                         item_type=str)
        seed = declare(self, "seed", 0, "seed of the corruption faults and of random initial_angles", minimum=0)
        initial_angles = declare(self, "initial_angles", "config", (
            "where each winch's tendon is just taut, the shaft's start: 'config' (the config's zero offsets) "
            "or 'random' (unhomed: a seeded angle in one turn)"))
        design_file = declare(self, "design_file", "", "design YAML, overrides the config's design ('' keeps it)")
        build_file = declare(self, "build_file", "", "design YAML of the true build ('' = the design itself)")
        chain_file = declare(self, "physical_chain", "", (
            "non-idealities YAML of the physical chain ('' = the ideal model of the build)"))
        truth_rate = declare(self, "truth_rate_hz", 100.0, "rate of the true chain's steps and true_joint_states",
                             unit="Hz", positive=True, maximum=1000.0)
        # every file found from any directory (tentacle_model.paths). The servos are the config's
        # alone: the driver's homing file is its knowledge of the hardware, not the hardware.
        design_path = str(driver_config.resolve_design(design_file or cfg.design,
                                                       "design_file" if design_file else "design"))
        build_file = str(driver_config.resolve_design(build_file, "build_file")) if build_file else ""
        chain_file = str(resolve_input(chain_file, *EMULATION, field="physical_chain")) if chain_file else ""
        zeros = {w.servo_id: w.zero_offset for w in cfg.winches}
        starts = dict(zeros)
        self._hand = random.Random(seed + 1)  # the lab's hand feeling for "just taut" (fault 'taut ID')
        if initial_angles == "random":
            # unhomed winches: each tendon is just taut at a shaft angle nobody measured yet, and
            # as assembled it is slack, unwound by up to a quarter turn from there
            rng = random.Random(seed)
            zeros = {i: rng.randrange(ct.TICKS_PER_REV) for i in zeros}
            senses = {w.servo_id: w.direction for w in cfg.winches}
            starts = {i: zeros[i] - senses[i] * rng.randrange(100, ct.TICKS_PER_REV // 4) for i in zeros}
        elif initial_angles != "config":
            raise ValueError(f"initial_angles: must be 'config' or 'random', got {initial_angles!r}")
        self._zeros = zeros
        design = _design("design_file" if design_file else "design", design_path)
        build = _design("build_file", build_file) if build_file else design
        if (build.num_winches, build.num_joints) != (design.num_winches, design.num_joints):
            raise ValueError(f"build_file: {build_file} has M={build.num_winches}, N={build.num_joints}; "
                             f"the design has M={design.num_winches}, N={design.num_joints}")
        if design.num_winches != cfg.num_winches:
            raise ValueError(f"design: {design.num_winches} winches, but the config has {cfg.num_winches} servos")
        args = (cfg.ids, [zeros[i] for i in cfg.ids], [w.direction for w in cfg.winches], cfg.model)
        # a real servo answers in microseconds whatever its load or the host does: the chain
        # (ideal or physical) and the bus each run in a process of their own, so that neither a
        # solver nor rclpy (whose publish holds the GIL while the middleware blocks) ever shares
        # an interpreter with the bus thread, whose replies are timed to the wire
        self.truth = ChainLoad(build, *args)  # winch angles and currents of the chain's torques
        self.follow_goals = False
        if chain_file:
            nonideal = NonIdealities.from_yaml(chain_file)  # NonIdealityError is a ValueError
            self.follow_goals = not nonideal.profile_lag.enabled
        self.chain = ChainProcess(build_file or design_path, chain_file, build.num_joints, build.num_winches)
        self.use_load = use_load
        self.bus = BusProcess(cfg.ids, cfg.model, baudrate, starts, firmware, use_load, boot, seed)
        for text in faults:
            if text.strip():
                self.bus.command(text)
        port = self.bus.port
        if self.link:
            if os.path.islink(self.link):
                os.unlink(self.link)
            os.symlink(port, self.link)
        print(f"bus_emulator: port {port}" + (f" (link {self.link})" if self.link else ""), flush=True)
        self.get_logger().info(f"servos {cfg.ids} ({cfg.model}) at {baudrate} bit/s on {port}, "
                               f"shafts at {[starts[i] for i in cfg.ids]} ticks ({initial_angles})")
        self.create_subscription(String, "~/fault", self.on_fault, 10)
        self.names = joint_names(build.num_joints)
        self.truth_pub = self.create_publisher(JointState, "true_joint_states", qos_profile("true_joint_states"))
        self.truth_rate = truth_rate
        self.create_timer(1.0 / truth_rate, self.on_truth)
        what = f"physical chain {chain_file}" if chain_file else "the ideal model"
        self.get_logger().info(f"true chain: {what}, build {build_file or 'as designed'}, "
                               f"true_joint_states at {truth_rate:g} Hz")

    def _shaft_ticks(self):
        """(stamp, {id: shaft angle, ticks}): the servos advanced to now, asked at the stamp."""
        stamp = self.get_clock().now()
        return stamp, self.bus.shaft_ticks(goals=self.follow_goals)

    def on_truth(self):
        stamp, ticks = self._shaft_ticks()
        solved = self.chain.poll(timeout=0.5 / self.truth_rate)
        self.chain.submit(stamp.nanoseconds, self.truth.winch_angles(ticks))
        if solved is None:
            return  # still solving (a large jump), or the child is being restarted
        stamp_ns, angles, torque = solved
        self.truth.set_torque(torque)
        if self.use_load:
            self.bus.set_currents(self.truth.currents(None))
        stamp = Time(nanoseconds=stamp_ns)
        msg = JointState()
        msg.header.stamp = stamp.to_msg()
        msg.name = self.names
        msg.position = [float(x) for x in angles]
        try:
            self.truth_pub.publish(msg)
        except Exception:
            if self.context.ok():
                raise

    def on_fault(self, msg: String):
        try:
            done = self.bus.command(self._by_hand(msg.data))
        except ValueError as exc:
            self.get_logger().error(str(exc))
            return
        self.get_logger().info(f"fault: {done}")

    def _by_hand(self, text: str) -> str:
        """``taut ID``: what a person does when homing, turning the horn (torque off) until the
        tendon is just taut, to within a feel of about 10 ticks (0.9°): a ``turn`` to the true zero."""
        words = text.split()
        if not words or words[0] != "taut":
            return text
        if len(words) != 2 or not words[1].isdigit() or int(words[1]) not in self._zeros:
            raise ValueError(f"fault command {text!r}: taut takes one servo ID of {sorted(self._zeros)}")
        ticks = self._zeros[int(words[1])] + round(self._hand.gauss(0.0, 10.0))
        return f"turn {words[1]} {ticks}"

    def close(self):
        self.chain.close()
        self.bus.close()
        if self.link and os.path.islink(self.link):
            os.unlink(self.link)


def main(args=None):
    return spin_node(BusEmulatorNode, "bus_emulator", (ValueError, driver_config.ConfigError), args)


if __name__ == "__main__":
    sys.exit(main())

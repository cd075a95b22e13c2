"""``ros2 run tentacle_driver driver_node``: the winch servos on the ROS graph, a lifecycle node.

Subscribes ``winch_commands`` and publishes ``winch_states`` (contract names, types and
QoS) and ``/diagnostics``; the bus work runs in :class:`~tentacle_driver.driver_core.ControlLoop`.
It also publishes the design it drives, once at start, on the latched contract topic
``design`` (tentacle_interfaces/TendonDesign, named after the design file's stem), so the
rig's graph has a design publisher as the sim's has.

Parameters:
    config (string): driver YAML, default ``config/driver/xm430_rig.yaml`` (a relative path
        from the working directory, then from the tentacle_driver share); the zero offsets of
        its homing file, if any, apply on top (:mod:`tentacle_driver.config`).
    port (string): serial port, overrides the file's ``port`` ('' keeps it).
    baudrate (int): overrides the file's ``baudrate`` (0 keeps it).
    diagnostics_period_s (double): how often ``/diagnostics`` is published, s.
    design_file (string): design YAML, overrides the file's ``design`` ('' keeps it): its
        winch limits are the driver's clamp, and it is what ``design`` publishes.
    autostart (bool): configure and activate in the constructor (default true), so that
        ``ros2 run`` drives at once; if either fails the node exits with code 1 saying why.
        Unhomed (below), it configures and waits: it activates once ``~/home`` succeeds.
    require_homing (bool): activate only when this config has a homing file (default true):
        zero offsets that were measured on this rig, not the config's placeholders. The
        emulated rig sets it false (its servos sit at the config's zero offsets).
    All are read-only (read once, when the node is constructed).

Lifecycle (rclpy LifecycleNode: ``~/change_state``, ``~/get_state``, ``~/transition_event``):

    unconfigured  port closed.
    configure     opens the port, pings every servo, checks its model and writes its set-up
                  with torque off (:meth:`DriverCore.configure`) -> inactive.
    inactive      port open, torque off (or as deactivate left it), winch_commands ignored,
                  no winch_states; ~/home and ~/reboot refuse.
    activate      each servo holds where it is now, torque on, its Bus Watchdog armed, the
                  control loop runs -> active. Refused while unhomed or e-stopped (it stays
                  inactive, saying why).
    deactivate    loop stopped, servos left per the config's ``on_shutdown`` (disable, the
                  default: torque off, the extension bands relax the chain; hold: torque on
                  at the present position, Bus Watchdog off) -> inactive.
    cleanup       port closed -> unconfigured (homing's new zero offsets are kept).
    shutdown      from any state: loop stopped, servos left per ``on_shutdown``, port closed.

A transition that fails (the port cannot be opened or is lost, no servo answers, a servo of
another model) goes to error processing: loop stopped, servos left per ``on_shutdown`` where
the port still works, port closed, an error logged and shown on ``/diagnostics`` (status
``driver_node: lifecycle``, ERROR, until a configure succeeds), then unconfigured, so a
later configure can recover. While active, a lost port or a silent servo is recovered in
place by the control loop (README: bus lost and back): that is not a transition. A
transition the current state lacks (activate while unconfigured, cleanup while active, a
second shutdown) is answered ``success: false`` with a warning naming it, and changes nothing.

Publishers are plain ones, not lifecycle publishers: ``winch_states`` is published only by
the control loop, which runs only while active; ``/diagnostics`` must go out in every state
(it carries the error of error processing); the latched ``design`` is the node's
configuration, known from its construction.

Services (std_srvs/srv/Trigger): ``~/home`` records the present positions as the zero
offsets (θ_A = 0: tendons just taut, chain straight) and writes them to the config's
homing file (``$TENTAMORPH_HOME/driver/<config stem>.homing.yaml``, never the config
itself); it works inactive (torque off: the winches are turned by hand) or active.
``~/reboot`` reboots every servo with a hardware error or not answering, which then comes
back through the reconnect logic (active only).

E-stop: ``~/estop`` (Trigger), or ``true`` on the latched ``estop`` topic (std_msgs/Bool,
from a button node or a GUI), writes torque off to every servo (on the control loop's next
cycle boundary: within one period plus a write per servo) and keeps it off in every state,
across cleanup and configure, until ``~/release``: active, each servo then holds where it is
now. The driver publishes ``estop`` true when it engages and false on release, so the policy
node (which aborts its episode) and any GUI see one state.

Servo-side safety, which holds when this process does not: current-based position control
(Operating Mode 5) with Goal Current = ``tension_limit_n`` × R^A / k_t caps the tendon
tension at a stall (the software overload rule stops winding below it); the Bus Watchdog
(``bus_watchdog_s``) stops a servo the driver has not spoken to for that long (a killed
driver, a hung host); a watchdog that fired while the driver lives is cleared and the
servo held where it stopped.
"""
from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from tentacle_interfaces.msg import TendonDesign as TendonDesignMsg
from tentacle_model import DesignError, TendonDesign
from tentacle_interfaces.contract import qos_profile
from tentacle_model.commands import CommandError
from tentacle_ros.node_main import spin_node
from tentacle_ros.params import ParameterError, declare
from tentacle_ros.convert import design_to_msg

from . import config as driver_config
from .driver_core import ControlLoop, DriverCore, DriverError

_TRANSITIONS = {1: "configure", 2: "cleanup", 3: "activate", 4: "deactivate", 5: "shutdown", 6: "shutdown",
                7: "shutdown"}  # lifecycle_msgs/msg/Transition ids a client may request
_LEVELS = {0: DiagnosticStatus.OK, 1: DiagnosticStatus.WARN, 2: DiagnosticStatus.ERROR}


class DriverNode(LifecycleNode):
    def __init__(self):
        super().__init__("driver_node")
        self._answer_every_change_state()
        self.config_path = driver_config.resolve(declare(self, "config", driver_config.DEFAULT_CONFIG, (
            "driver YAML: port, baud rate, servo IDs, zero offsets, safety; relative: working "
            "directory, then the tentacle_driver share; its homing file's zero offsets apply on top")))
        port = declare(self, "port", "", "serial port (device or link), overrides the config's ('' keeps it)")
        baudrate = declare(self, "baudrate", 0, "bus baud rate, overrides the config's (0 keeps it)",
                           unit="bit/s", minimum=0, maximum=10_500_000)
        period = declare(self, "diagnostics_period_s", 1.0, "period of /diagnostics", unit="s",
                         positive=True, maximum=3600.0)
        design_file = declare(self, "design_file", "", (
            "design YAML, overrides the config's design ('' keeps it): its winch limits are the "
            "clamp, and it is what the design topic publishes"))
        autostart = declare(self, "autostart", True, (
            "configure and activate at construction (false: stay unconfigured until a lifecycle "
            "change_state); an unhomed driver that requires homing activates once ~/home succeeds"))
        require_homing = declare(self, "require_homing", True, (
            "activate only with a homing file for this config (zero offsets measured on this rig); "
            "false trusts the config's zero offsets (the emulated rig, whose servos sit at them)"))
        cfg, homed = driver_config.load_homed(self.config_path)
        if homed:
            self.get_logger().info(f"zero offsets {[w.zero_offset for w in cfg.winches]} ticks from {homed}")
        self.homed = homed is not None or not require_homing
        cfg = cfg.with_overrides(port=port, baudrate=baudrate)
        driver_config._check(cfg)
        design_path = driver_config.resolve_design(design_file or cfg.design,
                                                   "design_file" if design_file else "design")
        try:
            design = TendonDesign.from_yaml(design_path)
        except (OSError, DesignError) as exc:
            where = "design_file" if design_file else "design"
            raise DriverError(f"{where}: cannot use {design_path}: {exc}") from None
        if design.num_winches != cfg.num_winches:
            raise DriverError(f"winches: the config has {cfg.num_winches} servos but the design "
                              f"{design_path} has {design.num_winches} winches")
        for radius in design.winch_radii:  # a tension cap the servo cannot hold is refused now
            driver_config.goal_current_a(cfg, float(radius))
        self.cfg, self.limits, self.winch_radii = cfg, design.winch_limits, design.winch_radii
        self.estop = ""  # why the e-stop is engaged ('' when it is not): also across cleanup/configure
        self._activate_when_homed = False
        self.core: DriverCore | None = None   # exists from configure to cleanup (port open)
        self.loop: ControlLoop | None = None  # runs while active
        self._error = ""                      # why the last transition failed, until a configure succeeds
        self.states_pub = self.create_publisher(JointState, "winch_states", qos_profile("winch_states"))
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", qos_profile("/diagnostics"))
        self.design_pub = self.create_publisher(TendonDesignMsg, "design", qos_profile("design"))
        self.design_pub.publish(design_to_msg(design, Path(design_path).stem))
        self.create_subscription(JointState, "winch_commands", self.on_command, qos_profile("winch_commands"))
        self.create_service(Trigger, "~/home", self.on_home)
        self.create_service(Trigger, "~/reboot", self.on_reboot)
        self.estop_pub = self.create_publisher(Bool, "estop", qos_profile("estop"))
        self.create_subscription(Bool, "estop", self.on_estop_topic, qos_profile("estop"))
        self.create_service(Trigger, "~/estop", self.on_estop)
        self.create_service(Trigger, "~/release", self.on_release)
        self._levels = None
        self._diag_lock = threading.Lock()
        self.create_timer(period, self.publish_diagnostics)
        if not autostart:
            self.get_logger().info(f"unconfigured: waiting for a configure ({self.get_fully_qualified_name()}"
                                   "/change_state)")
            return
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            raise DriverError(self._error)  # a driver that cannot start exits 1, saying why
        if not self.homed:
            self.get_logger().warning(self._unhomed_text() + "; it activates once ~/home succeeds")
            self._activate_when_homed = True
            return
        if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            raise DriverError(self._error)

    # -- lifecycle ---------------------------------------------------------------------------
    def _answer_every_change_state(self):
        """A transition the current state lacks is answered ``success: false``, with a warning.

        rclpy's own handler raises RCLError out of the executor for it (activate while
        unconfigured, cleanup while active, a second shutdown): the node would die unanswered,
        and with ``on_shutdown: hold`` leave its servos torqued with no driver.
        """
        service = self._service_change_state
        handle = service.callback

        def on_change_state(request, response):
            machine = self._state_machine
            _, state = machine.current_state
            available = {tid: label for tid, label, *_ in machine.available_transitions}
            wanted = request.transition
            # rclpy looks a transition up by its label when one is given, else by its id
            known = wanted.label in available.values() if wanted.label else wanted.id in available
            what = repr(wanted.label) if wanted.label else f"{_TRANSITIONS.get(wanted.id, 'unknown')} ({wanted.id})"
            if known:
                try:
                    return handle(request, response)
                except _rclpy.RCLError as exc:
                    why = f"rclpy: {exc}"
            else:
                why = f"not available in state {state}"
            response.success = False
            self.get_logger().warning(
                f"change_state: {what} refused: {why}; available: "
                + (", ".join(f"{label} ({tid})" for tid, label in sorted(available.items())) or "none"))
            return response

        service.callback = on_change_state

    def on_configure(self, state) -> TransitionCallbackReturn:
        return self._transition("configure", self._configure)

    def on_activate(self, state) -> TransitionCallbackReturn:
        # not homed, or e-stopped: refused, and it stays inactive (no error processing: nothing failed)
        refusal = self._unhomed_text() if not self.homed else \
            f"e-stop engaged ({self.estop}): call ~/release first" if self.estop else ""
        if refusal:
            self.get_logger().warning(f"activate refused: {refusal}")
            return TransitionCallbackReturn.FAILURE
        return self._transition("activate", self._activate)

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        return self._transition("deactivate", self._deactivate)

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        return self._transition("cleanup", self._cleanup)

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        return self._transition("shutdown", self._release)

    def on_error(self, state) -> TransitionCallbackReturn:
        """Error processing: stop, leave the servos per on_shutdown, close the port -> unconfigured."""
        self._release()
        self.get_logger().error(f"error processing: {self._error}; port closed, unconfigured "
                                "(a configure tries again)")
        self.publish_diagnostics()
        return TransitionCallbackReturn.SUCCESS

    def _transition(self, what: str, step) -> TransitionCallbackReturn:
        try:
            step()
        except Exception as exc:  # rclpy turns it into ERROR without a word: say why
            why = str(exc) if isinstance(exc, DriverError) else repr(exc)
            self._error = f"{what} failed at {time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}: {why}"
            self.get_logger().error(self._error)
            return TransitionCallbackReturn.ERROR
        self.publish_diagnostics()
        return TransitionCallbackReturn.SUCCESS

    def _configure(self):
        core = DriverCore(self.cfg, self.limits, self.winch_radii, log=self._log)
        core.estop_reason = self.estop  # an e-stop outlives a cleanup: torque stays off
        core.configure()
        self.core, self._error = core, ""
        self.get_logger().info(f"configured: {self.cfg.ids} on {self.cfg.port}, torque off")

    def _unhomed_text(self) -> str:
        return (f"not homed: no homing file {driver_config.homing_file(self.config_path)}; with torque off, "
                "wind each tendon just taut by hand (chain straight), then call ~/home (tentacle-rig home); "
                "require_homing:=false trusts the config's zero offsets")

    def _activate(self):
        self.core.enable()
        self.loop = ControlLoop(self.core, self.on_cycle)
        self.loop.start()
        cfg = self.cfg
        self.get_logger().info(f"driving {cfg.ids} on {cfg.port} at {cfg.baudrate} bit/s, "
                               f"{cfg.rate_hz:g} Hz, {'fast ' if self.core.use_fast_read else ''}sync read")

    def _deactivate(self):
        self.loop.stop()
        self.loop = None
        self.core.park()
        self.get_logger().info(f"inactive: servos left per on_shutdown = {self.cfg.on_shutdown}; "
                               "winch_commands ignored")

    def _cleanup(self):
        self.cfg = self.core.config  # homing's zero offsets carry over to the next configure
        self.core.close()
        self.core = None
        self.get_logger().info("unconfigured: port closed")

    def _release(self):
        """From any state: stop the loop, leave the servos per on_shutdown, close the port."""
        if self.loop is not None:
            self.loop.stop()
            self.loop = None
        if self.core is not None:
            self.cfg = self.core.config
            self.core.shutdown()
            self.core = None

    def _state(self) -> str:
        return "unconfigured" if self.core is None else "inactive" if self.loop is None else "active"

    def _log(self, level: str, message: str):
        # one call site per severity: rclpy refuses a call site whose severity changes
        if not self.context.ok():
            return
        if level == "error":
            self.get_logger().error(message)
        elif level == "warn":
            self.get_logger().warning(message)
        else:
            self.get_logger().info(message)

    def on_command(self, msg: JointState):
        if self.loop is None:  # not active: a command kept now would move the servos on activation
            self.get_logger().warning(f"winch_commands ignored: the driver is {self._state()}",
                                      throttle_duration_sec=1.0)
            return
        try:
            warning = self.core.set_command(msg.name, msg.position)
        except CommandError as exc:
            self.get_logger().warning(f"rejected: {exc}", throttle_duration_sec=1.0)
            return
        if warning:
            self.get_logger().warning(warning, throttle_duration_sec=1.0)

    def on_cycle(self, readings, _now):
        try:
            self._publish_states(readings)
        except Exception:
            if self.context.ok():
                raise
            # shutting down (Ctrl-C invalidates the context first): the loop stops next

    def _publish_states(self, readings):
        if readings:
            msg = JointState()
            msg.header.stamp = self.get_clock().now().to_msg()
            msg.name = [r.name for r in readings]
            msg.position = [r.position for r in readings]
            msg.velocity = [r.velocity for r in readings]
            msg.effort = [r.effort for r in readings]
            self.states_pub.publish(msg)
        levels = [d["level"] for d in self.core.diagnostics()]
        if levels != self._levels:  # a change of health is published at once
            self.publish_diagnostics()

    def publish_diagnostics(self):
        with self._diag_lock:
            statuses = self.core.diagnostics() if self.core is not None else []
            self._levels = [d["level"] for d in statuses]
            msg = DiagnosticArray()
            msg.header.stamp = self.get_clock().now().to_msg()
            msg.status.append(self._lifecycle_status())
            for d in statuses:
                msg.status.append(DiagnosticStatus(
                    level=_LEVELS[d["level"]], name=d["name"], message=d["message"],
                    hardware_id=d["hardware_id"],
                    values=[KeyValue(key=k, value=v) for k, v in d["values"].items()]))
            self.diag_pub.publish(msg)

    def _lifecycle_status(self) -> DiagnosticStatus:
        state = self._state()
        level = DiagnosticStatus.ERROR if self._error else DiagnosticStatus.OK if state == "active" \
            else DiagnosticStatus.WARN
        message = {"active": "active: driving the servos",
                   "inactive": "inactive: port open, servos left per on_shutdown, commands ignored",
                   "unconfigured": "unconfigured: port closed"}[state]
        return DiagnosticStatus(
            level=level, name=f"{self.get_name()}: lifecycle", hardware_id=self.cfg.port,
            message=f"{message}; {self._error}" if self._error else message,
            values=[KeyValue(key="state", value=state), KeyValue(key="last_error", value=self._error or "none")])

    def _refuse_unless_active(self, service: str, response) -> bool:
        if self.loop is not None:
            return False
        response.success = False
        response.message = f"{service} needs the driver active; it is {self._state()}"
        self.get_logger().warning(response.message)
        return True

    def _on_bus(self, fn, timeout: float = 5.0):
        """``fn()`` on the thread that owns the bus: the control loop's while active, this one else."""
        return self.loop.call(fn, timeout) if self.loop is not None else fn()

    def on_home(self, _request, response):
        if self.core is None:
            response.success, response.message = False, "~/home needs the port open; the driver is unconfigured"
            self.get_logger().warning(response.message)
            return response
        try:
            zeros = self._on_bus(self.core.home)
            written = driver_config.save_homing(self.config_path, self.core.config, zeros)
        except (DriverError, driver_config.ConfigError, OSError, TimeoutError) as exc:
            response.success, response.message = False, f"homing failed: {exc}"
            self.get_logger().error(response.message)
            return response
        self.homed = True
        response.success = True
        response.message = f"zero offsets {zeros} ticks written to {written}"
        self.get_logger().info(response.message)
        if self._activate_when_homed and self.loop is None:
            self._activate_when_homed = False
            ok = self.trigger_activate() == TransitionCallbackReturn.SUCCESS
            response.message += "; activated" if ok else \
                f"; not activated: {self._error or f'e-stop engaged ({self.estop})'}"
            response.success = ok
        return response

    def _engage_estop(self, reason: str) -> str:
        self.estop = reason
        if self.core is None:
            message = f"e-stop engaged ({reason}); the driver is unconfigured: the port is closed"
        else:
            message = self._on_bus(lambda: self.core.engage_estop(reason), timeout=1.0)
        self.estop_pub.publish(Bool(data=True))
        self.publish_diagnostics()
        return message

    def on_estop(self, _request, response):
        try:
            response.message = self._engage_estop("~/estop called")
            response.success = True
        except TimeoutError:  # the loop is stuck: its Bus Watchdog stops the servos anyway
            response.success = False
            response.message = (f"e-stop: the control loop did not answer within 1 s; the servos' Bus Watchdog "
                                f"stops them after {self.cfg.bus_watchdog:g} s")
        self.get_logger().warning(response.message)
        return response

    def on_estop_topic(self, msg: Bool):
        if msg.data and not self.estop:  # our own true comes back here too: engaged already
            try:
                self._engage_estop("estop topic true")
            except TimeoutError:
                self.get_logger().error("e-stop (topic): the control loop did not answer within 1 s")

    def on_release(self, _request, response):
        if not self.estop:
            response.success, response.message = True, "no e-stop engaged"
            return response
        try:
            response.message = self._on_bus(lambda: self.core.release_estop(self.loop is not None)) \
                if self.core is not None else "e-stop released; the driver is unconfigured"
        except TimeoutError as exc:
            response.success, response.message = False, f"release failed: {exc}"
            return response
        self.estop = ""
        self.estop_pub.publish(Bool(data=False))
        self.publish_diagnostics()
        response.success = True
        self.get_logger().info(response.message)
        return response

    def on_reboot(self, _request, response):
        if self._refuse_unless_active("~/reboot", response):
            return response
        try:
            response.message = self.loop.call(self.core.reboot_faulted)
            response.success = True
        except TimeoutError as exc:
            response.success, response.message = False, f"reboot failed: {exc}"
        self.get_logger().info(response.message)
        return response

    def close(self):
        state = self._state()
        self._release()
        left = "the port was closed already" if state == "unconfigured" else \
            f"servos left per on_shutdown = {self.cfg.on_shutdown}"
        print(f"driver_node: stopped ({state}); {left}", flush=True)


def main(args=None):
    return spin_node(DriverNode, "driver_node", (DriverError, driver_config.ConfigError, ParameterError), args)


if __name__ == "__main__":
    sys.exit(main())

"""``tentacle-emulator-fault COMMAND`` (``ros2 run tentacle_sim fault``): one fault command to a
running bus emulator's ``~/fault`` topic, from a shell (the wheel-only set-up has no ``ros2
topic pub``).

The commands are :data:`tentacle_sim.emulator.FAULT_COMMANDS` plus ``taut ID`` (a hand turning
winch ID, torque off, until its tendon is just taut: the emulated rig's half of homing), e.g.
``tentacle-emulator-fault 'taut 1'``. The emulator logs what it did, or why not. Exit 0 once
the command was delivered to the emulator's subscription, 1 when no emulator listens within
``--timeout``.
"""
from __future__ import annotations

import argparse
import sys
import time

from tentacle_interfaces.contract import NAMESPACE


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tentacle-emulator-fault", description=__doc__.splitlines()[0])
    ap.add_argument("command", help="e.g. 'taut 1', 'offline 2', 'late 2 0.005'")
    ap.add_argument("--namespace", default=NAMESPACE)
    ap.add_argument("--node", default="bus_emulator")
    ap.add_argument("--timeout", type=float, default=10.0, help="s to wait for the emulator")
    args = ap.parse_args(argv)
    if not args.command.split():
        ap.error("command: must not be empty")

    import rclpy
    from std_msgs.msg import String

    topic = f"{args.namespace.rstrip('/')}/{args.node}/fault"
    rclpy.init()
    try:
        node = rclpy.create_node("emulator_fault_cli")
        pub = node.create_publisher(String, topic, 10)
        deadline = time.monotonic() + args.timeout
        while pub.get_subscription_count() == 0:
            if time.monotonic() > deadline:
                print(f"tentacle-emulator-fault: nobody subscribes {topic} within {args.timeout:g} s "
                      "(is the emulator running? ros2 run tentacle_sim bus_emulator)", file=sys.stderr)
                return 1
            rclpy.spin_once(node, timeout_sec=0.05)
        pub.publish(String(data=args.command))
        # reliable delivery needs the writer alive until the reader acknowledged
        if not pub.wait_for_all_acked(rclpy.duration.Duration(seconds=args.timeout)):
            print(f"tentacle-emulator-fault: {topic} did not acknowledge within {args.timeout:g} s", file=sys.stderr)
            return 1
        print(f"sent {args.command!r} to {topic}")
        return 0
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())

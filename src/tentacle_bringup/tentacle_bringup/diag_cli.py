"""``tentacle-diag`` (also ``ros2 run tentacle_bringup diag``): a live view of ``/diagnostics``.

Keeps the latest status of each name heard on ``/diagnostics`` (diagnostic_msgs/DiagnosticArray)
and prints one line per status, sorted by name::

    LEVEL  NAME: MESSAGE  (AGE s)

AGE is the time since the stamp of the array that carried it (since it was heard, when the
publisher left the stamp 0). A status not heard again for ``--stale`` s shows as STALE, whatever
its level was. The view is printed every ``--period`` s, over the last one when stdout is a
terminal, as a new block otherwise (a log or a pipe). ``--keys`` adds each status's key/values.

``--once`` waits for the first array (at most ``--timeout`` s), listens one ``--period`` more
(each publisher sends about once a second), prints the view once and exits 1 if a status is
ERROR (or nothing came), 0 otherwise: a check for scripts. Bad arguments exit 2, Ctrl-C ends the
live view with 0.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass

from tentacle_interfaces import contract

from .ros_cli import EXIT_FAILED, START_A_GRAPH, CliError, CliNode, run_command, seconds_arg

PROG = "tentacle-diag"
DIAGNOSTICS_TOPIC = contract.TOPICS["/diagnostics"].name
LEVEL_NAMES = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}  # diagnostic_msgs/DiagnosticStatus levels
ERROR, STALE = 2, 3
CLEAR_SCREEN = "\033[H\033[2J"


@dataclass
class Heard:
    """The latest status of one name: the message, its array's stamp (s, ROS time; 0 unset) and
    when it was heard (s, this process's monotonic clock)."""

    status: object
    stamp_s: float
    heard_at: float


class DiagnosticsView:
    """The latest status per name, and the lines that show them."""

    def __init__(self, stale_s: float):
        self.stale_s = stale_s
        self.latest: dict[str, Heard] = {}
        self.arrays = 0

    def take(self, msg) -> None:
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        now = time.monotonic()
        for status in msg.status:
            self.latest[status.name] = Heard(status, stamp, now)
        self.arrays += 1

    def level(self, heard: Heard, now: float) -> int:
        return STALE if now - heard.heard_at > self.stale_s else _level(heard.status)

    def lines(self, ros_now_s: float, keys: bool = False) -> list[str]:
        """One line per status (``keys``: then its key/values, indented); ``ros_now_s``: the
        present ROS time, s, that the ages are counted to."""
        now = time.monotonic()
        out = []
        for name in sorted(self.latest):
            heard = self.latest[name]
            level = self.level(heard, now)
            age = ros_now_s - heard.stamp_s if heard.stamp_s > 0 else now - heard.heard_at
            out.append(f"{LEVEL_NAMES.get(level, f'L{level}'):<5}  {_one_line(name)}: "
                       f"{_one_line(heard.status.message) or '(no message)'}  ({age:.1f} s)")
            if keys:
                out += [f"       {_one_line(kv.key)} = {_one_line(kv.value)}" for kv in heard.status.values]
        return out

    def errors(self) -> list[str]:
        now = time.monotonic()
        return [name for name, heard in self.latest.items() if self.level(heard, now) == ERROR]


def _level(status) -> int:
    # the message's `byte level` arrives in Python as bytes of length 1
    level = status.level
    return level[0] if isinstance(level, (bytes, bytearray)) else int(level)


def _one_line(text: str) -> str:
    # a multi-line message would break the one-line-per-status view
    return " / ".join(part.strip() for part in text.splitlines() if part.strip())


# --- arguments -------------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="Show the latest status of every name on /diagnostics.")
    p.add_argument("--period", type=seconds_arg, default=1.0, metavar="S",
                   help="refresh the view every S s (default 1)")
    p.add_argument("--stale", type=seconds_arg, default=5.0, metavar="S",
                   help="a status not heard again for S s shows as STALE (default 5)")
    p.add_argument("--once", action="store_true",
                   help="print the view once and exit: 1 if a status is ERROR or nothing came, else 0")
    p.add_argument("--timeout", type=seconds_arg, default=10.0, metavar="S",
                   help="with --once: s to wait for the first array (default 10)")
    p.add_argument("--keys", action="store_true", help="also print each status's key/values")
    p.add_argument("--topic", default=DIAGNOSTICS_TOPIC, help=f"the topic (default {DIAGNOSTICS_TOPIC})")
    return p


# --- the command -----------------------------------------------------------------------------
def _ros_now_s(ros: CliNode) -> float:
    return ros.node.get_clock().now().nanoseconds * 1e-9


def _header(view: DiagnosticsView, topic: str) -> str:
    counts: dict[str, int] = {}
    now = time.monotonic()
    for heard in view.latest.values():
        level = LEVEL_NAMES.get(view.level(heard, now), "other")
        counts[level] = counts.get(level, 0) + 1
    summary = ", ".join(f"{n} {level}" for level, n in counts.items()) or "no status yet"
    return f"{topic} at {time.strftime('%H:%M:%S')}: {len(view.latest)} status(es) ({summary})"


def _print_view(ros: CliNode, view: DiagnosticsView, args, clear: bool) -> None:
    text = "\n".join([_header(view, args.topic), *view.lines(_ros_now_s(ros), args.keys)])
    sys.stdout.write((CLEAR_SCREEN if clear else "") + text + "\n" + ("" if clear else "\n"))
    sys.stdout.flush()


def _run(args) -> int:
    from diagnostic_msgs.msg import DiagnosticArray

    view = DiagnosticsView(args.stale)
    with CliNode("tentacle_diag") as ros:
        qos = contract.qos_profile(DIAGNOSTICS_TOPIC)
        ros.node.create_subscription(DiagnosticArray, args.topic, view.take, qos)
        if args.once:
            if not ros.spin_until(lambda: view.arrays > 0, args.timeout):
                raise CliError(f"nothing on {args.topic} within {args.timeout:g} s: {START_A_GRAPH}")
            ros.spin_for(args.period)  # the other publishers' arrays of this second
            _print_view(ros, view, args, clear=False)
            errors = view.errors()
            if errors:
                print(f"{PROG}: {len(errors)} status(es) ERROR: {', '.join(sorted(errors))}", file=sys.stderr)
            return EXIT_FAILED if errors else 0
        clear = sys.stdout.isatty()
        while True:
            _print_view(ros, view, args, clear)
            ros.spin_for(args.period)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    code = run_command(PROG, lambda: _run(args))
    # Ctrl-C is how the live view is left: a normal end
    return 0 if code == 130 and not args.once else code


if __name__ == "__main__":
    sys.exit(main())

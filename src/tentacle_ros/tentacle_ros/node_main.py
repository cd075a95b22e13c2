"""The one ``main()`` of every node in this workspace: init, spin, stop cleanly.

Ctrl-C (SIGINT) and SIGTERM end the node with exit code 0 (one that has not stopped
:data:`STOP_GRACE_S` after the signal, its ``close()`` not counted, is ended with exit code 1
and its threads' stacks on stderr); a configuration error (one of
``config_errors``, e.g. a bad parameter) is printed as one line naming it and gives exit
code 1. A node's optional ``close()`` runs before it is destroyed (to park motors, close
ports and files). Imports rclpy: only node modules use this.

Also the nodes' last line of defence before publishing a state: :func:`all_finite` and
:class:`DropLog` (a message holding NaN or inf is not sent; an error says so).
"""
from __future__ import annotations

import faulthandler
import math
import os
import signal
import sys
import threading
import time

import rclpy
import rclpy.executors
from rclpy.executors import ExternalShutdownException


def all_finite(*sequences) -> bool:
    """True when every number of every sequence is finite (no NaN, no ±inf)."""
    return all(math.isfinite(v) for seq in sequences for v in seq)


class DropLog:
    """Counts the messages a topic did not publish, for an error at most once per ``period`` s
    per topic (rclpy's own throttle is per call site, so it would hide a second topic)."""

    def __init__(self, logger, period: float = 1.0, clock=time.monotonic):
        self.logger, self.period, self.clock = logger, period, clock
        self.dropped: dict[str, int] = {}
        self._logged: dict[str, float] = {}

    def drop(self, topic: str, why: str) -> None:
        self.dropped[topic] = self.dropped.get(topic, 0) + 1
        now = self.clock()
        if now - self._logged.get(topic, -math.inf) >= self.period:
            self._logged[topic] = now
            self.logger.error(f"{topic}: not published, {why} ({self.dropped[topic]} dropped so far)")


STOP_GRACE_S = 10.0  # s a node may take to stop after a signal, its own close() not counted
SPIN_SLICE_S = 0.2  # s: the longest one wait of the executor lasts, so a stop is seen within it


class _StopSignals(list):
    """The stop signals this process received, in order; ``armed``: a SIGINT raises
    KeyboardInterrupt (not while the node is being made: see :func:`spin_node`); ``closing``:
    the node's close() is running (the stop watchdog waits for it)."""

    armed = False
    closing = False
    watchdog: threading.Thread | None = None

    def append(self, signum) -> None:
        super().append(signum)
        if self.watchdog is None:
            self.watchdog = threading.Thread(target=self._watch, name="stop-watchdog", daemon=True)
            self.watchdog.start()

    def _watch(self) -> None:
        """A node that has not stopped STOP_GRACE_S after the signal (its close() excepted: a
        recorder finishing a large bag takes what it takes) is ended here, its threads' stacks
        printed first: a stop that hangs (a spin that missed the shutdown, a middleware that
        does not let go) must end the process and say where it hung, not leave it running."""
        deadline = time.monotonic() + STOP_GRACE_S
        while time.monotonic() < deadline or self.closing:
            time.sleep(0.1)
        print(f"node_main: not stopped {STOP_GRACE_S:g} s after {signal.Signals(self[0]).name}; the stacks of its "
              "threads follow, then it exits 1", file=sys.stderr, flush=True)
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        os._exit(1)


def _note_stop_signals() -> _StopSignals:
    """The stop signals this process receives, as they arrive (the list fills).

    Installed before ``rclpy.init``, whose handlers call the ones they find: a SIGINT still
    raises KeyboardInterrupt once armed, a SIGTERM still only shuts the context down. A
    signal can land while rclpy is inside a C call (taking a message), which then fails with
    an unrelated error (pybind11's "Unable to convert call argument") before the context
    reads as shut down: with this list such an error is known to be part of the stop.
    """
    seen = _StopSignals()

    def on_interrupt(signum, frame):
        seen.append(signum)
        if seen.armed:
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, on_interrupt)
    signal.signal(signal.SIGTERM, lambda signum, frame: seen.append(signum))
    return seen


def _spin_until_stopped(node, stopping: _StopSignals) -> None:
    """Spin ``node`` until a stop signal or shutdown, in waits of at most SPIN_SLICE_S.

    Not ``rclpy.spin``: rclpy's signal handler wakes only the executors that exist when the
    signal lands and shuts the context down without waking the rest, so a SIGTERM in the
    moment between making the node and the executor's first wait left that wait blocked
    for good (seen under a busy test suite: a node that ignored SIGTERM). Checking the
    signal list after every bounded wait cannot miss it.
    """
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not stopping and rclpy.ok():
            executor.spin_once(timeout_sec=SPIN_SLICE_S)
    finally:
        executor.remove_node(node)
        executor.shutdown()


def spin_node(make_node, name: str, config_errors=(ValueError,), args=None) -> int:
    """Run ``make_node()`` until shutdown; returns the process exit code."""
    stopping = _note_stop_signals()
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        # A Ctrl-C while the node is being made waits until it is whole, so that its close()
        # runs (a half-made node, e.g. the emulator's pty link made, would be left behind).
        node = make_node()
        stopping.armed = True
        _spin_until_stopped(node, stopping)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except config_errors as exc:
        if node is not None and (stopping or not rclpy.ok()):
            pass  # raised by a callback the stop interrupted (see below): a clean stop, not a config error
        else:
            print(f"{name}: {exc}", file=sys.stderr, flush=True)
            code = 1
    except Exception:
        # A signal shuts the context down; a callback running at that moment fails to
        # publish (or rclpy fails to take a message), and that error is part of a clean stop.
        if rclpy.ok() and not stopping:
            raise
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                stopping.closing = True
                try:
                    close()
                finally:
                    stopping.closing = False
            node.destroy_node()
        rclpy.try_shutdown()
    return code

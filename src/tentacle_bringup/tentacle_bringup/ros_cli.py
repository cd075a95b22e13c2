"""A short-lived rclpy node for the lab's commands (``tentacle-rig``, ``tentacle-diag``).

A command makes one node in a context of its own, spins it only in bounded waits, and
turns every expected failure (a service that is not there, no answer in time, Ctrl-C) into a
:class:`CliError` or an exit code, never a ROS traceback. rclpy's own signal handlers are not
installed: Ctrl-C is a plain KeyboardInterrupt the command turns into exit code 130.
"""
from __future__ import annotations

import os
import signal
import sys
import time
from typing import Callable

EXIT_FAILED = 1
EXIT_SIGINT = 130
EXIT_SIGTERM = 143

#: what to start when a graph's service or topic is missing (the runner's own names)
START_A_GRAPH = "is the graph running? tentacle-bringup rig (or sim, emulated)"


def number_arg(text: str, kind: type = float, **rule):
    """An argparse value read as ``kind`` and checked by ``check_number(**rule)``; argparse puts
    the option's name before the error (``argument --timeout: value: must be ...``)."""
    import argparse

    from tentacle_model.checks import check_number

    try:
        value = kind(text)
    except ValueError:
        value = text
    return check_number("value", value, kind, error=argparse.ArgumentTypeError, **rule)


def seconds_arg(text: str) -> float:
    """An argparse ``type``: a duration > 0, s."""
    return number_arg(text, positive=True, unit="s")


class CliError(Exception):
    """An expected failure: the message is the command's last line, the exit code 1."""


class _Terminated(BaseException):
    """SIGTERM, turned into an exception so that the node is still destroyed cleanly."""


def check_namespace(namespace: str) -> str:
    """``/tentacle`` from ``/tentacle``, ``tentacle`` or ``/tentacle/``; a CliError otherwise."""
    ns = "/" + namespace.strip("/")
    parts = ns[1:].split("/")
    if ns == "/" or not all(p and (p[0].isalpha() or p[0] == "_") and p.replace("_", "a").isalnum()
                            for p in parts):
        raise CliError(f"--namespace: must be a ROS namespace such as /tentacle (letters, digits, _ and /), "
                       f"got {namespace!r}")
    return ns


class CliNode:
    """One rclpy node, spun by the caller in waits of at most ``slice_s`` (a context manager)."""

    def __init__(self, prefix: str, slice_s: float = 0.05):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.slice_s = slice_s
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        # pid in the name: two commands at once are two nodes, never one name twice in the graph
        self.node = rclpy.create_node(f"{prefix}_{os.getpid()}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def __enter__(self) -> "CliNode":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def spin_until(self, done: Callable[[], bool], timeout: float | None) -> bool:
        """Spin until ``done()`` (checked after every wait) or ``timeout`` s (None: no limit);
        returns whether ``done()`` became true."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not done():
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return False
            self.executor.spin_once(timeout_sec=self.slice_s if left is None else min(self.slice_s, left))
        return True

    def spin_for(self, seconds: float) -> None:
        """Spin for ``seconds`` s (callbacks run meanwhile)."""
        self.spin_until(lambda: False, seconds)

    def call(self, srv_type, name: str, request, timeout: float, start_hint: str = START_A_GRAPH):
        """The response of service ``name`` (fully qualified) to ``request``, waiting at most
        ``timeout`` s for the service to appear and as long again for its answer."""
        client = self.node.create_client(srv_type, name)
        try:
            if not self.spin_until(client.service_is_ready, timeout):
                raise CliError(f"no service {name} within {timeout:g} s: {start_hint}")
            future = client.call_async(request)
            if not self.spin_until(future.done, timeout):
                raise CliError(f"{name} did not answer within {timeout:g} s")
            if future.exception() is not None:
                raise CliError(f"{name} failed: {future.exception()}")
            return future.result()
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def run_command(prog: str, body: Callable[[], int]) -> int:
    """Run ``body()`` and return its exit code: a CliError is ``prog: message`` on stderr and
    1, Ctrl-C 130, SIGTERM 143, each without a traceback."""
    def on_term(signum, frame):
        raise _Terminated

    old = signal.signal(signal.SIGTERM, on_term)
    try:
        return body()
    except CliError as exc:
        print(f"{prog}: {exc}", file=sys.stderr, flush=True)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr, flush=True)
        return EXIT_SIGINT
    except _Terminated:
        print(f"{prog}: terminated", file=sys.stderr, flush=True)
        return EXIT_SIGTERM
    finally:
        signal.signal(signal.SIGTERM, old)

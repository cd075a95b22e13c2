"""Launch descriptions built from the graph descriptions (``launch/<graph>.launch.py``).

For a full ROS 2 install (launch and launch_ros are not published as wheels; in the
wheel-only set-up use the runner, ``ros2 run tentacle_bringup bringup GRAPH``). The same
``graphs.GRAPHS`` entry gives the nodes, their order, remappings and parameters: each node
gets the graph's installed parameter file plus its run parameters (e.g. the emulator's link
in a temporary directory made here, removed once the launch process is gone), resolved as the
runner resolves them. Ordering: a node
whose predecessor has a readiness log line starts when that line appears (the driver only
once the emulator's pty link exists), otherwise when the predecessor's process has started.
A node that exits shuts the whole launch down, as the runner stops the graph.
"""
from __future__ import annotations

import re
import tempfile

from .graphs import RunValue, load_graph
from .runner import remove_when_gone

_REAPERS = []  # held for the life of the launch process: its reaper removes the run directory after it


class StartOnMatch:
    """An OnProcessIO callback: ``actions`` the first time the output matches ``pattern``."""

    def __init__(self, pattern: str, actions: list):
        self.pattern, self.actions = re.compile(pattern, re.MULTILINE), actions
        self._buffer, self._fired = "", False

    def __call__(self, event):
        if self._fired:
            return None
        text = event.text.decode(errors="replace") if isinstance(event.text, bytes) else str(event.text)
        self._buffer = (self._buffer + text)[-65536:]
        if self.pattern.search(self._buffer):
            self._fired = True
            return self.actions
        return None


def node_actions(graph_name: str, run_dir: str | None = None) -> list:
    """The launch_ros Node actions of the graph, in start order (no event chaining)."""
    from launch.actions import Shutdown
    from launch_ros.actions import Node

    graph = load_graph(graph_name)
    needs_dir = any(isinstance(v, RunValue) for n in graph.nodes for v in n.spec.run_params.values())
    if run_dir is None and needs_dir:
        run_dir = tempfile.mkdtemp(prefix=f"tentacle_bringup_{graph.name}_")
        _REAPERS.append(remove_when_gone(run_dir))
    resolved = graph.resolve(run_dir or "")
    actions = []
    for gnode in graph.nodes:
        spec = gnode.spec
        run = {k: resolved[spec.name][k] for k in spec.run_params if k in resolved[spec.name]}
        actions.append(Node(
            package=spec.package, executable=spec.executable, name=spec.name, namespace=graph.namespace,
            parameters=[str(graph.params_file)] + ([run] if run else []),
            remappings=list(spec.remappings), output="screen",
            additional_env={"PYTHONUNBUFFERED": "1"},
            on_exit=[Shutdown(reason=f"{spec.name} exited")]))
    return actions


def launch_description(graph_name: str, run_dir: str | None = None):
    """The LaunchDescription of a graph: its nodes, each started once the one before is up."""
    from launch import LaunchDescription
    from launch.actions import RegisterEventHandler
    from launch.event_handlers import OnProcessIO, OnProcessStart

    graph = load_graph(graph_name)
    nodes = node_actions(graph_name, run_dir)
    # built back to front: each node's handler carries the rest of the chain
    tail: list = []
    for gnode, action in reversed(list(zip(graph.nodes, nodes))):
        if tail:
            pattern = gnode.spec.ready.log
            if pattern is not None:
                cb = StartOnMatch(pattern, tail)
                handler = OnProcessIO(target_action=action, on_stdout=cb, on_stderr=cb)
            else:
                handler = OnProcessStart(target_action=action, on_start=tail)
            tail = [action, RegisterEventHandler(handler)]
        else:
            tail = [action]
    return LaunchDescription(tail)

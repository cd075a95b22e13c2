"""The rig's node graphs: the one description the runner and the launch files both use.

A graph is an ordered list of nodes (``NodeSpec``): package, executable, node name,
remappings, a readiness rule, which parameters its section of the graph's parameter file
holds (``file_params``; the values are in ``config/<graph>.yaml``), and run-specific
parameters computed per run (``run_params``: a ``RunValue`` template such as the
emulator's pty link in the run's temporary directory, or a ``Ref`` to another node's
parameter, so a value shared by two nodes is set in one place). Every node runs in
``NAMESPACE``. Nodes start in list order, each once the one before is up, and stop in
reverse order.

The parameter files are ROS ``--params-file`` YAML: ``/**`` holds the graph-wide values
(every node of the graph gets them, e.g. ``design_file``; a node that does not declare a
parameter ignores it) and ``/tentacle/<node>`` each node's own. ``load_graph`` merges them
with the caller's parameter files and overrides into one resolved parameter set per node.

Robot model and frames (for RViz, ``config/viewers/tentacle.rviz``, and Foxglove): the node
that publishes ``joint_states`` also publishes the chain on ``/tf`` and the URDF of the
graph's ``design_file`` on the latched ``robot_description``: ``sim_node`` in the sim
graph, ``joint_estimator`` in the rig and emulated graphs (which also latches the
calibrated camera, base -> camera_optical_frame, on ``/tf_static``). No separate
robot_state_publisher: the same ``design_file`` (``/**``) feeds the model and the URDF.

Pure Python (no rclpy): tests, the launch files and tools import it freely.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping

import yaml
from tentacle_interfaces.contract import NAMESPACE
from tentacle_model.yamlfile import read_yaml

SHARED = "*"            # the overrides key (and ``--param NAME:=V`` without a node) for every node
_WILDCARD = "/**"       # the same in a ROS parameter file


class GraphError(ValueError):
    """An unknown graph, node or malformed parameter file / override."""


@dataclass(frozen=True)
class Ready:
    """When a started node counts as up (besides being visible in the ROS graph).

    ``log``: a regex that one line of the node's stdout or stderr must match (searched);
    ``file_param``: the node parameter naming a path that must exist; ``timeout``: seconds
    this node may take (None: the caller's ``start(timeout=...)``).
    """
    log: str | None = None
    file_param: str | None = None
    timeout: float | None = None


@dataclass(frozen=True)
class RunValue:
    """A per-run parameter value: ``template`` with ``{run_dir}`` (the run's temporary
    directory, made by the runner or the launch file) substituted."""
    template: str

    def resolve(self, run_dir: str | Path) -> str:
        return self.template.format(run_dir=str(run_dir))


@dataclass(frozen=True)
class Ref:
    """The resolved value of another node's parameter (set once, used by two nodes)."""
    node: str
    param: str


@dataclass(frozen=True)
class NodeSpec:
    name: str
    package: str
    executable: str
    remappings: tuple[tuple[str, str], ...] = ()
    ready: Ready = Ready()
    file_params: tuple[str, ...] = ()
    run_params: Mapping[str, RunValue | Ref] = field(default_factory=dict)


@dataclass(frozen=True)
class GraphSpec:
    name: str
    description: str
    nodes: tuple[NodeSpec, ...]
    shared_params: tuple[str, ...] = ()   # the keys of the params file's /** section

    def node(self, name: str) -> NodeSpec:
        for spec in self.nodes:
            if spec.name == name:
                return spec
        raise GraphError(f"graph {self.name}: no node {name!r} (nodes: {', '.join(self.node_names)})")

    @property
    def node_names(self) -> list[str]:
        return [spec.name for spec in self.nodes]


# --- the nodes -------------------------------------------------------------------------
# Readiness lines are the last thing each node logs in its constructor (publishers,
# subscriptions and timers exist by then).
SIM_NODE = NodeSpec(
    "sim_node", "tentacle_sim", "sim_node",
    ready=Ready(log=r"\]: simulating \S+ \(M="),
    file_params=("publish_rate", "max_winch_speed", "angle_noise_std", "position_noise_std", "seed"))
DRIVER_NODE = NodeSpec(
    "driver_node", "tentacle_driver", "driver_node",
    # after every servo answered and was set up, or (unhomed) configured and waiting for ~/home
    ready=Ready(log=r"\]: (driving \[|not homed: )"),
    file_params=("config",))
RECORDER = NodeSpec(
    "recorder", "tentacle_policy", "recorder",
    ready=Ready(log=r"\]: recording \d+ topics to "),
    file_params=("output_dir",))
POLICY_NODE = NodeSpec(
    "policy_node", "tentacle_policy", "policy_node",
    ready=Ready(log=r"\]: policy \S+ \(\d+ joints, \d+ winches"),
    file_params=("policy", "mode", "allow_design_mismatch"))


def _estimator(source_params: tuple[str, ...]) -> NodeSpec:
    return NodeSpec("joint_estimator", "tentacle_vision", "joint_estimator",
                    ready=Ready(log=r"\]: joint_estimator: source "), file_params=source_params)


GRAPHS: dict[str, GraphSpec] = {g.name: g for g in (
    GraphSpec(
        "sim", "simulated tentacle (sim_node stands in for the driver and the camera)",
        (SIM_NODE, RECORDER, POLICY_NODE),
        shared_params=("design_file",)),
    GraphSpec(
        "rig", "the physical rig: Dynamixel driver, overhead camera (own device)",
        (DRIVER_NODE, _estimator(("source", "device", "width", "height", "pixel_format", "fps", "camera_info_file",
                                  "calibration_file")), RECORDER, POLICY_NODE),
        shared_params=("design_file",)),
    GraphSpec(
        "emulated", "the rig with an emulated bus (pty) and a rendered camera view of the true chain",
        (NodeSpec("bus_emulator", "tentacle_sim", "bus_emulator",
                  # the link is made before the port line is printed; the driver opens it at start
                  ready=Ready(log=r"^bus_emulator: port ", file_param="link"),
                  file_params=("config", "physical_chain"),
                  run_params={"link": RunValue("{run_dir}/bus")}),
         NodeSpec("driver_node", "tentacle_driver", "driver_node", ready=DRIVER_NODE.ready,
                  file_params=("require_homing",),
                  run_params={"port": Ref("bus_emulator", "link"), "config": Ref("bus_emulator", "config")}),
         NodeSpec("render_publisher", "tentacle_sim", "render_publisher",
                  remappings=(("joint_states", "true_joint_states"),),
                  ready=Ready(log=r"\]: render_publisher: rendering "),
                  file_params=("max_rate",)),
         _estimator(("source", "allow_emulated_calibration")),
         RECORDER, POLICY_NODE),
        shared_params=("design_file",)),
)}


# --- parameter files -----------------------------------------------------------------
def share_dir() -> Path:
    """The installed share directory of this package (config/, launch/)."""
    from tentacle_model.paths import share_dir as package_share_dir
    return package_share_dir("tentacle_bringup")


def dds_profile() -> Path:
    """The Fast DDS profile of the graphs' nodes (config/fastdds.xml: shared-memory segments
    that hold a camera image; the file says why)."""
    return share_dir() / "config" / "fastdds.xml"


def params_file(graph: str) -> Path:
    """The installed parameter file of a graph."""
    return share_dir() / "config" / f"{spec(graph).name}.yaml"


def spec(name: str) -> GraphSpec:
    try:
        return GRAPHS[name]
    except KeyError:
        raise GraphError(f"unknown graph {name!r} (graphs: {', '.join(GRAPHS)})") from None


def read_params_file(path: str | Path, graph: GraphSpec) -> dict[str, dict]:
    """A ROS parameter file as {node name or SHARED: {param: value}}.

    Keys: ``/**`` (every node), ``/tentacle/<node>``, ``/**/<node>`` or a bare ``<node>``;
    each holding ``ros__parameters``. A node not in the graph is an error (a typo would
    otherwise be ignored by every node).
    """
    data = read_yaml(path, "", GraphError) or {}
    if not isinstance(data, dict):
        raise GraphError(f"{path}: must map node names to {{ros__parameters: ...}}")
    out: dict[str, dict] = {}
    for key, section in data.items():
        key = str(key)
        if key == _WILDCARD:
            node = SHARED
        else:
            m = re.fullmatch(rf"(?:{re.escape(NAMESPACE)}/|/\*\*/)?([A-Za-z_][A-Za-z0-9_]*)", key)
            if m is None:
                raise GraphError(f"{path}: {key!r}: expected /**, {NAMESPACE}/<node>, /**/<node> or <node>")
            node = graph.node(m.group(1)).name
        if not isinstance(section, dict) or set(section) != {"ros__parameters"} \
                or not isinstance(section["ros__parameters"], dict):
            raise GraphError(f"{path}: {key}: must hold exactly one mapping, ros__parameters")
        out.setdefault(node, {}).update(section["ros__parameters"])
    return out


def parse_param_override(text: str) -> tuple[str, str, object]:
    """``node.name:=value`` (one node) or ``name:=value`` (every node) as (node or SHARED,
    name, value); the value is read as YAML, as ``ros2 run ... -p`` does."""
    target, sep, value = text.partition(":=")
    if not sep or not target:
        raise GraphError(f"--param {text!r}: expected node.name:=value or name:=value")
    node, dot, name = target.partition(".")
    if not dot:
        node, name = SHARED, target
    if not name:
        raise GraphError(f"--param {text!r}: no parameter name")
    try:
        parsed = yaml.safe_load(value) if value.strip() else ""
    except yaml.YAMLError as exc:
        raise GraphError(f"--param {text!r}: value is not YAML: {exc}") from None
    return node, name, parsed


# --- a loaded graph --------------------------------------------------------------------
@dataclass(frozen=True)
class GraphNode:
    """One node of a loaded graph; ``params`` as merged (``RunValue``/``Ref`` unresolved)."""
    spec: NodeSpec
    params: Mapping[str, object]

    @property
    def name(self) -> str:
        return self.spec.name


@dataclass(frozen=True)
class Graph:
    name: str
    namespace: str
    nodes: tuple[GraphNode, ...]              # the nodes to start, in start order
    all_params: Mapping[str, Mapping[str, object]]   # every node of the description (for Refs)
    params_file: Path

    @property
    def node_names(self) -> list[str]:
        return [n.name for n in self.nodes]

    def node(self, name: str) -> GraphNode:
        for node in self.nodes:
            if node.name == name:
                return node
        raise GraphError(f"graph {self.name}: node {name!r} is not in it (nodes: {', '.join(self.node_names)})")

    def resolve(self, run_dir: str | Path) -> dict[str, dict]:
        """{node: {param: value}} for the nodes to start, every RunValue and Ref resolved."""
        def value(node: str, param: str, seen=()):
            if (node, param) in seen:
                raise GraphError(f"graph {self.name}: circular parameter reference {node}.{param}")
            try:
                v = self.all_params[node][param]
            except KeyError:
                raise GraphError(f"graph {self.name}: {node}.{param} is referenced but not set") from None
            if isinstance(v, RunValue):
                return v.resolve(run_dir)
            if isinstance(v, Ref):
                return value(v.node, v.param, seen + ((node, param),))
            return v
        return {n.name: {p: value(n.name, p) for p in n.params} for n in self.nodes}


def load_graph(name: str, overrides: dict[str, dict] | None = None, *,
               params_files: Iterable[str | Path] = (), only: Iterable[str] | None = None) -> Graph:
    """A graph ready to run: the description plus its parameter file, merged with the
    caller's.

    Precedence, lowest first: the graph's file (``/**``, then the node's section), each of
    ``params_files`` (same format) in order, ``overrides[SHARED]`` ("*": every node), then
    ``overrides[node]``. Run parameters (``run_params``) apply where none of those set the
    parameter. An integer given for a parameter whose graph-file value is a float becomes a
    float (``publish_rate:=200`` as 200.0). ``only``: start just these nodes (graph order kept).
    """
    graph = spec(name)
    path = params_file(graph.name)
    layers = [read_params_file(path, graph)] + [read_params_file(p, graph) for p in params_files]
    overrides = dict(overrides or {})
    for node in overrides:
        if node != SHARED:
            graph.node(node)
    base = layers[0]
    merged: dict[str, dict] = {}
    for node_spec in graph.nodes:
        node = node_spec.name
        params: dict[str, object] = {}
        for layer in layers:
            params.update(layer.get(SHARED, {}))
            params.update(layer.get(node, {}))
        params.update(overrides.get(SHARED) or {})
        params.update(overrides.get(node) or {})
        for key, value in node_spec.run_params.items():
            params.setdefault(key, value)
        typed = {**base.get(SHARED, {}), **base.get(node, {})}
        for key, value in params.items():
            if type(value) is int and isinstance(typed.get(key), float):
                params[key] = float(value)
        merged[node] = params
    for node, params in merged.items():
        for key, value in params.items():
            if isinstance(value, Ref):
                graph.node(value.node)
    selected = graph.node_names
    if only is not None:
        wanted = list(only)
        for node in wanted:
            graph.node(node)
        if not wanted:
            raise GraphError("only: no node named")
        selected = [n for n in selected if n in wanted]
    return Graph(graph.name, NAMESPACE, tuple(GraphNode(graph.node(n), merged[n]) for n in selected),
                 merged, path)

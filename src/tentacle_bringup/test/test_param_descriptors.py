"""Every node's parameters: described, set by a params file, read-only; the shipped files match.

Each node runs in its own process and namespace (``ros2 run ... --ros-args --params-file
FILE.yaml``, FILE written here with one value per node), alone and with nothing it would
need hardware for (the driver with ``autostart: false``). The test asks each node's
parameter services: every parameter it declares has a non-empty description and is
read-only, the params file's value is what ``get_parameters`` returns, and
``set_parameters`` is refused. The names in the bring-up's shipped parameter files
(``share/tentacle_bringup/config/*.yaml``) must be parameters the nodes declare. Each node
is stopped by PID with SIGTERM and must exit 0 and be gone.
"""
from __future__ import annotations

import os
import signal
from pathlib import Path

import yaml
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters

from tentacle_bringup.graphs import share_dir

# rclpy declares these in every node itself (no description): not the nodes' own
RCLPY_PARAMETERS = {"use_sim_time", "start_type_description_service"}


def _nodes(tmp_path: Path) -> dict:
    """node name -> (package, executable, {parameter: value set by the params file})."""
    return {
        "sim_node": ("tentacle_sim", "sim_node", {"publish_rate": 50.0}),
        "bus_emulator": ("tentacle_sim", "bus_emulator", {"link": str(tmp_path / "bus"), "truth_rate_hz": 20.0}),
        "driver_node": ("tentacle_driver", "driver_node", {"autostart": False, "port": str(tmp_path / "no_port"),
                                                           "diagnostics_period_s": 2.0}),
        "joint_estimator": ("tentacle_vision", "joint_estimator", {"frame_id": "camera_test",
                                                                   "allow_emulated_calibration": True}),
        "render_publisher": ("tentacle_sim", "render_publisher", {"max_rate": 5.0}),
        "policy_node": ("tentacle_policy", "policy_node", {"episode_timeout_s": 60.0}),
        "recorder": ("tentacle_policy", "recorder", {"output_dir": str(tmp_path / "bags"), "flush_period": 0.5}),
    }


def _value(v: ParameterValue):
    return {ParameterType.PARAMETER_BOOL: v.bool_value, ParameterType.PARAMETER_INTEGER: v.integer_value,
            ParameterType.PARAMETER_DOUBLE: v.double_value, ParameterType.PARAMETER_STRING: v.string_value,
            ParameterType.PARAMETER_STRING_ARRAY: list(v.string_array_value),
            ParameterType.PARAMETER_DOUBLE_ARRAY: list(v.double_array_value),
            ParameterType.PARAMETER_INTEGER_ARRAY: list(v.integer_array_value)}.get(v.type, None)


def _parameter_value(value) -> ParameterValue:
    if isinstance(value, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=not value)
    if isinstance(value, float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value + 1.0)
    return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value + "_changed")


def test_every_node_describes_and_guards_its_parameters(launch, ros, tmp_path):
    nodes = _nodes(tmp_path)
    procs, declared = {}, {}
    for name, (package, executable, values) in nodes.items():
        params = tmp_path / f"{name}.yaml"
        params.write_text(yaml.safe_dump({f"/ptest_{name}/{name}": {"ros__parameters": values}}))
        procs[name] = launch(package, executable, "--ros-args", "-r", f"__ns:=/ptest_{name}",
                             "-r", f"__node:={name}", "--params-file", str(params))

    def call(client, request, what):
        assert client.wait_for_service(timeout_sec=90), f"{what}: no service\n{procs[name].output()}"
        future = client.call_async(request)
        ros.wait_for(future.done, 30, what)
        return future.result()

    node = ros.node
    for name, (_, _, values) in nodes.items():
        prefix = f"/ptest_{name}/{name}"
        listed = call(node.create_client(ListParameters, f"{prefix}/list_parameters"),
                      ListParameters.Request(), f"{name} list_parameters").result.names
        own = sorted(set(listed) - RCLPY_PARAMETERS)
        declared[name] = set(own)
        assert set(values) <= set(own), f"{name}: declares {own}"
        descriptors = call(node.create_client(DescribeParameters, f"{prefix}/describe_parameters"),
                           DescribeParameters.Request(names=own), f"{name} describe_parameters").descriptors
        for d in descriptors:
            assert d.description.strip(), f"{name}.{d.name}: no description"
            assert d.read_only, f"{name}.{d.name}: not read-only (every node reads its parameters once)"
        got = call(node.create_client(GetParameters, f"{prefix}/get_parameters"),
                   GetParameters.Request(names=list(values)), f"{name} get_parameters").values
        assert dict(zip(values, map(_value, got))) == values, f"{name}: the params file's values"
        changes = [Parameter(name=k, value=_parameter_value(v)) for k, v in values.items()]
        results = call(node.create_client(SetParameters, f"{prefix}/set_parameters"),
                       SetParameters.Request(parameters=changes), f"{name} set_parameters").results
        assert [r.successful for r in results] == [False] * len(values), f"{name}: set_parameters accepted"
        assert all("read-only" in r.reason for r in results), [r.reason for r in results]
        again = call(node.create_client(GetParameters, f"{prefix}/get_parameters"),
                     GetParameters.Request(names=list(values)), f"{name} get_parameters").values
        assert dict(zip(values, map(_value, again))) == values, f"{name}: changed after a refused set"

    # the shipped parameter files name only parameters their nodes declare
    files = sorted((share_dir() / "config").glob("*.yaml"))
    assert {f.stem for f in files} >= {"sim", "rig", "emulated"}
    for f in files:
        sections = yaml.safe_load(f.read_text())
        for key, section in sections.items():
            names = set(section["ros__parameters"])
            if key == "/**":  # applies to every node of the graph: at least one must use each
                unused = {n for n in names if not any(n in d for d in declared.values())}
            else:
                node_name = key.rsplit("/", 1)[-1]
                assert node_name in declared, f"{f.name}: section {key} names no node of this test"
                unused = names - declared[node_name]
            assert not unused, f"{f.name}: {key} sets {sorted(unused)}, which no node there declares"

    for name, proc in procs.items():
        pid = proc.proc.pid
        os.kill(pid, signal.SIGTERM)
        assert proc.proc.wait(20) == 0, f"{name}:\n{proc.output()}"
        assert not Path(f"/proc/{pid}").exists(), f"{name}: process {pid} still there"

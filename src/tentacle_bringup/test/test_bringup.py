"""tentacle_bringup: the graph descriptions, their files, and the runner with real node processes.

The runner tests start `ros2 run tentacle_bringup bringup ...` (or GraphRunner in this
process) and check, by PID and with `ps`, that every node is up, that each PID is the
node's own process, and that nothing is left once the runner has stopped, however it was
stopped. Most use the `sim` graph without policy_node (quicker) and the emulated bus +
driver; test_full_sim_graph runs the whole sim graph (skipped while tentacle_policy has no
policy_node). The launch files need launch/launch_ros, which are not published as wheels:
they are checked by compiling them and evaluating them against a tiny fake `launch` /
`launch_ros` injected in sys.modules.
"""
from __future__ import annotations

import ast
import importlib.util
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import pytest
import yaml

from tentacle_bringup import GRAPHS, SHARED, GraphError, GraphRunner, load_graph
from tentacle_bringup.launch_support import StartOnMatch
from tentacle_bringup.graphs import Ref, RunValue, parse_param_override, params_file, share_dir
from tentacle_bringup.runner import ros2_executable, write_params_file

REPO = Path(__file__).resolve().parents[3]
PKG = Path(__file__).resolve().parents[1]
NS = "/tentacle"


# --- helpers ---------------------------------------------------------------------------
def live(pid: int) -> bool:
    """A process with this PID exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_bytes().rsplit(b")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != b"Z"


def processes_mentioning(text: str) -> list[int]:
    """Live processes whose command line contains ``text`` (e.g. a run's params file)."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit() and int(entry) != os.getpid():
            try:
                cmdline = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if text in cmdline and live(int(entry)):
                found.append(int(entry))
    return found


def ps(*args: str) -> str:
    return subprocess.run(["ps", *args], capture_output=True, text=True, check=False).stdout


class Bringup:
    """`ros2 run tentacle_bringup bringup ARGS` with its stdout and stderr in one log file."""

    def __init__(self, tmp_path: Path, *args: str):
        self.log_path = tmp_path / f"bringup-{len(list(tmp_path.glob('bringup-*.log')))}.log"
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen([ros2_executable(), "run", "tentacle_bringup", "bringup", *args],
                                     stdout=self._log, stderr=subprocess.STDOUT, cwd=REPO)

    def output(self) -> str:
        return self.log_path.read_text(errors="replace")

    def wait_log(self, pattern: str, timeout: float = 40.0) -> re.Match:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if m := re.search(pattern, self.output(), re.MULTILINE):
                return m
            if self.proc.poll() is not None:
                pytest.fail(f"bringup exited ({self.proc.returncode}) before {pattern!r}:\n{self.output()}")
            time.sleep(0.05)
        pytest.fail(f"timed out waiting for {pattern!r}:\n{self.output()}")

    def wait_exit(self, timeout: float = 40.0) -> int:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            pytest.fail(f"bringup still running after {timeout} s:\n{self.output()}")

    def pids(self) -> dict[str, int]:
        return {m.group(1): int(m.group(2)) for m in re.finditer(r"^bringup: (\S+) up \(pid (\d+)", self.output(), re.M)}

    def run_dir(self) -> str:
        return self.wait_log(r"--params-file (\S+)/params\.yaml").group(1)

    def close(self):
        """Teardown safety net: a failed test must not leave its processes behind either."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        m = re.search(r"--params-file (\S+)/params\.yaml", self.output())
        for pid in processes_mentioning(m.group(1)) if m else []:
            os.killpg(pid, signal.SIGKILL)
        self._log.close()


@pytest.fixture
def bringup(tmp_path):
    started = []

    def start(*args: str) -> Bringup:
        b = Bringup(tmp_path, *args)
        started.append(b)
        return b

    yield start
    for b in started:
        b.close()


def assert_node_processes(pids: dict[str, int], graph: str):
    """Each PID is the node's own Python process, leading its own process group, alone in it
    (no wrapper: the wheel-only ros2 and the ROS bootstrap both exec)."""
    table = [line.split(None, 2) for line in ps("-ww", "-e", "-o", "pid=,pgid=,args=").splitlines()]
    for name, pid in pids.items():
        spec = GRAPHS[graph].node(name)
        rows = [r for r in table if int(r[0]) == pid]
        assert rows, f"{name}: pid {pid} not in ps"
        assert int(rows[0][1]) == pid, f"{name}: pid {pid} is not its process group's leader: {rows}"
        assert f"lib/{spec.package}/{spec.executable} --ros-args" in rows[0][2], rows
        assert f"__node:={name}" in rows[0][2], rows
        assert [int(r[0]) for r in table if int(r[1]) == pid] == [pid], f"{name}: more processes in its group"


def assert_all_gone(pids: dict[str, int], run_dir: str):
    assert pids
    left = {name: pid for name, pid in pids.items() if live(pid)}
    assert not left, f"still running: {left}\n{ps('-ww', '-o', 'pid,pgid,stat,args', '-p', ','.join(map(str, left.values())))}"
    assert processes_mentioning(run_dir) == []
    assert not os.path.exists(run_dir), "the run directory was not removed"


# --- the description, its parameter files and the launch files -------------------------
class _Fake:
    """Stands in for a launch / launch_ros class: records its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def _fake_launch_modules() -> dict[str, types.ModuleType]:
    """A tiny `launch` + `launch_ros` (the real ones are not published as wheels, so they
    cannot be installed here): each class records what the launch files build with it."""
    mods = {n: types.ModuleType(n) for n in ("launch", "launch.actions", "launch.event_handlers",
                                             "launch_ros", "launch_ros.actions")}
    mods["launch"].LaunchDescription = type("LaunchDescription", (_Fake,), {})
    mods["launch"].actions, mods["launch"].event_handlers = mods["launch.actions"], mods["launch.event_handlers"]
    for cls in ("RegisterEventHandler", "Shutdown"):
        setattr(mods["launch.actions"], cls, type(cls, (_Fake,), {}))
    for cls in ("OnProcessIO", "OnProcessStart"):
        setattr(mods["launch.event_handlers"], cls, type(cls, (_Fake,), {}))
    mods["launch_ros.actions"].Node = type("Node", (_Fake,), {})
    mods["launch_ros"].actions = mods["launch_ros.actions"]
    return mods


def _nodes_in_start_order(graph, actions: list) -> list:
    """Follow the event-handler chain of a launch description: the Node actions in the order
    they would start, checking each handler waits for the node just before it (for its
    readiness line where it has one)."""
    out = []
    while actions:
        node, rest = actions[0], actions[1:]
        assert type(node).__name__ == "Node"
        out.append(node)
        if not rest:
            break
        assert len(rest) == 1 and type(rest[0]).__name__ == "RegisterEventHandler"
        handler = rest[0].args[0]
        assert handler.kwargs["target_action"] is node
        spec = graph.node(node.kwargs["name"])
        if type(handler).__name__ == "OnProcessIO":
            cb = handler.kwargs["on_stdout"]
            assert handler.kwargs["on_stderr"] is cb and cb.pattern.pattern == spec.ready.log
            actions = cb.actions
        else:
            assert type(handler).__name__ == "OnProcessStart" and spec.ready.log is None
            actions = handler.kwargs["on_start"]
    return out


def test_params_files_and_launch_files_list_the_described_nodes(monkeypatch, tmp_path):
    mkdtemp = tempfile.mkdtemp           # the launch files' run directory: under tmp_path
    monkeypatch.setattr(tempfile, "mkdtemp", lambda prefix="", **_: mkdtemp(prefix=prefix, dir=tmp_path))
    for name, graph in GRAPHS.items():
        # the parameter file: /** = the graph-wide keys, one section per node with file parameters
        src = PKG / "config" / f"{name}.yaml"
        assert params_file(name).read_text() == src.read_text(), "installed config differs: run tools/setup.sh"
        doc = yaml.safe_load(src.read_text())
        expected = {"/**": set(graph.shared_params)} | {
            f"{NS}/{s.name}": set(s.file_params) for s in graph.nodes if s.file_params}
        assert {k: set(v["ros__parameters"]) for k, v in doc.items()} == expected, name
        assert doc["/**"]["ros__parameters"]["design_file"] == "config/designs/e2_stage1_direct.yaml"
        assert (REPO / doc["/**"]["ros__parameters"]["design_file"]).is_file()
        for s in graph.nodes:
            assert not set(s.run_params) & (set(s.file_params) | set(graph.shared_params)), s.name
            for value in s.run_params.values():
                if isinstance(value, Ref):
                    assert value.param in load_graph(name).all_params[value.node]
        for s in graph.nodes:
            if s.name == "policy_node":
                assert doc[f"{NS}/policy_node"]["ros__parameters"]["policy"] == "e2_stage1_rig"
                assert (REPO / "config/policies/e2_stage1_rig").is_dir()

        # the launch file: compiles, and builds exactly the described nodes in the same order
        launch_file = share_dir() / "launch" / f"{name}.launch.py"
        assert launch_file.read_text() == (PKG / "launch" / f"{name}.launch.py").read_text()
        compile(ast.parse(launch_file.read_text(), str(launch_file)), str(launch_file), "exec")
        for mod_name, mod in _fake_launch_modules().items():
            monkeypatch.setitem(sys.modules, mod_name, mod)
        module_spec = importlib.util.spec_from_file_location(f"launch_{name}", launch_file)
        module = importlib.util.module_from_spec(module_spec)
        module_spec.loader.exec_module(module)
        description = module.generate_launch_description()
        nodes = _nodes_in_start_order(graph, description.args[0])
        assert [(n.kwargs["package"], n.kwargs["executable"], n.kwargs["name"]) for n in nodes] == \
            [(s.package, s.executable, s.name) for s in graph.nodes], name
        for n, s in zip(nodes, graph.nodes):
            assert n.kwargs["namespace"] == NS
            assert n.kwargs["remappings"] == list(s.remappings)
            params = n.kwargs["parameters"]
            assert params[0] == str(params_file(name))
            assert (set(params[1]) if len(params) > 1 else set()) == set(s.run_params)
            assert type(n.kwargs["on_exit"][0]).__name__ == "Shutdown"
        if name == "emulated":
            emu, drv = nodes[0].kwargs["parameters"][1], nodes[1].kwargs["parameters"][1]
            assert emu["link"].startswith(str(tmp_path)) and emu["link"].endswith("/bus")
            assert drv["port"] == emu["link"]
            assert drv["config"] == "config/driver/xm430_rig.yaml"
            assert nodes[2].kwargs["remappings"] == [("joint_states", "true_joint_states")]

    # the launch files' ordering callback: the rest of the chain once, on the readiness line
    cb = StartOnMatch(GRAPHS["emulated"].node("bus_emulator").ready.log, ["the rest"])
    assert cb(types.SimpleNamespace(text=b"[INFO] [1.0] [tentacle.bus_emulator]: starting\n")) is None
    assert cb(types.SimpleNamespace(text=b"bus_emulator: port /dev/pts/3 (link /tmp/x/bus)\n")) == ["the rest"]
    assert cb(types.SimpleNamespace(text=b"bus_emulator: port /dev/pts/3\n")) is None


def test_load_graph_merges_params_files_and_overrides(tmp_path):
    g = load_graph("sim")
    assert g.node_names == ["sim_node", "recorder", "policy_node"] and g.namespace == NS
    assert g.node("sim_node").params["design_file"] == "config/designs/e2_stage1_direct.yaml"

    user = tmp_path / "user.yaml"
    user.write_text("/**:\n  ros__parameters:\n    design_file: a.yaml\n"
                    "sim_node:\n  ros__parameters:\n    seed: 7\n    publish_rate: 50.0\n"
                    "/tentacle/recorder:\n  ros__parameters:\n    output_dir: from_file\n")
    g = load_graph("sim", {SHARED: {"design_file": "b.yaml"}, "sim_node": {"publish_rate": 200}},
                   params_files=[user], only=["recorder", "sim_node"])
    assert g.node_names == ["sim_node", "recorder"]          # graph order, not the order asked
    sim = g.resolve(tmp_path)["sim_node"]
    assert sim["design_file"] == "b.yaml" and sim["seed"] == 7
    assert sim["publish_rate"] == 200.0 and type(sim["publish_rate"]) is float   # as the file's type
    assert sim["max_winch_speed"] == 3.0
    assert g.resolve(tmp_path)["recorder"]["output_dir"] == "from_file"

    # run parameters: computed per run, one value used by two nodes, overridable in one place
    e = load_graph("emulated").resolve(tmp_path)
    assert e["bus_emulator"]["link"] == f"{tmp_path}/bus" == e["driver_node"]["port"]
    assert e["driver_node"]["config"] == e["bus_emulator"]["config"]
    e = load_graph("emulated", {"bus_emulator": {"link": "/tmp/x", "config": "c.yaml"}},
                   only=["driver_node"]).resolve(tmp_path)
    assert e == {"driver_node": {"design_file": "config/designs/e2_stage1_direct.yaml", "require_homing": False,
                                 "port": "/tmp/x", "config": "c.yaml"}}
    assert load_graph("emulated", {"driver_node": {"port": "/dev/ttyUSB1"}}).resolve(tmp_path)[
        "driver_node"]["port"] == "/dev/ttyUSB1"

    assert parse_param_override("sim_node.publish_rate:=200") == ("sim_node", "publish_rate", 200)
    assert parse_param_override("design_file:=x.yaml") == (SHARED, "design_file", "x.yaml")
    assert parse_param_override("policy_node.goal:=[0.1, 0.2]") == ("policy_node", "goal", [0.1, 0.2])
    for bad in (lambda: load_graph("nope"), lambda: load_graph("sim", {"sim_nod": {"a": 1}}),
                lambda: load_graph("sim", only=["driver_node"]), lambda: parse_param_override("x=1"),
                lambda: load_graph("sim", params_files=[tmp_path / "missing.yaml"])):
        with pytest.raises(GraphError):
            bad()
    user.write_text("/tentacle/sim_nod:\n  ros__parameters:\n    seed: 1\n")
    with pytest.raises(GraphError, match="sim_nod"):
        load_graph("sim", params_files=[user])

    out = tmp_path / "p.yaml"
    assert write_params_file(out, NS, {"a": {"goal": [], "x": 1.0}, "b": {"goal": []}}) == {"a"}
    assert yaml.safe_load(out.read_text()) == {"/tentacle/a": {"ros__parameters": {"x": 1.0}}}
    assert isinstance(GRAPHS["emulated"].node("bus_emulator").run_params["link"], RunValue)


# --- the runner, real processes --------------------------------------------------------
def test_sim_graph_starts_in_order_and_sigint_stops_everything(bringup, ros, tmp_path):
    b = bringup("sim", "--only", "sim_node,recorder", "--param", f"recorder.output_dir:={tmp_path}/bags")
    b.wait_log(r"^bringup: graph sim up in")
    pids, run_dir = b.pids(), b.run_dir()
    assert list(pids) == ["sim_node", "recorder"]
    out = b.output()
    assert out.index("bringup: sim_node up") < out.index("bringup: starting recorder")
    assert re.search(r"^\[sim_node\] \[INFO\] .*simulating e2_stage1_direct ", out, re.M)   # [name]-prefixed
    assert_node_processes(pids, "sim")
    ros.wait_for(lambda: {("sim_node", NS), ("recorder", NS)} <= set(ros.node.get_node_names_and_namespaces()),
                 15, "both nodes in the test's view of the graph")
    run_params = yaml.safe_load(Path(run_dir, "params.yaml").read_text())
    assert run_params[f"{NS}/recorder"]["ros__parameters"]["output_dir"] == f"{tmp_path}/bags"

    b.proc.send_signal(signal.SIGINT)
    assert b.wait_exit() == 0, b.output()
    assert_all_gone(pids, run_dir)
    out = b.output()
    assert "bringup: stopped: recorder exit code 0, sim_node exit code 0" in out
    assert out.index("[recorder] [INFO]") < out.index("bringup: stopped")
    assert len(list((tmp_path / "bags").glob("*/metadata.yaml"))) == 1  # the recorder finished its bag


def test_node_exiting_stops_the_graph_and_is_named(bringup, tmp_path):
    # the first node fails at start-up (bad parameter: sim_node exits 1): nothing else starts
    b = bringup("sim", "--only", "sim_node,recorder", "-p", "sim_node.publish_rate:=-1")
    assert b.wait_exit() == 3, b.output()
    assert "bringup: node sim_node exited with code 1; stopping the graph" in b.output()
    assert "publish_rate: must be a finite number > 0" in b.output()
    assert "starting recorder" not in b.output()
    assert processes_mentioning(b.run_dir()) == []

    # a later node fails at start-up (the recorder exits 2): the running sim_node is stopped
    b = bringup("sim", "--only", "sim_node,recorder", "-p", "recorder.flush_period:=-1",
                "-p", f"recorder.output_dir:={tmp_path}/bags")
    assert b.wait_exit() == 3, b.output()
    assert "bringup: node recorder exited with code 2; stopping the graph" in b.output()
    assert_all_gone({"sim_node": b.pids()["sim_node"]}, b.run_dir())


def test_api_node_dying_while_running_stops_the_rest(tmp_path):
    graph = load_graph("sim", {"recorder": {"output_dir": str(tmp_path / "bags")}}, only=["sim_node", "recorder"])
    lines, handlers = [], [signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)]
    with GraphRunner(graph, cwd=REPO, on_line=lambda n, s, line: lines.append((n, line)),
                     log=lambda m: lines.append(("bringup", m))) as runner:
        runner.start(timeout=40)
        pids, run_dir = runner.pids, str(runner.run_dir)
        assert_node_processes(pids, "sim")
        assert runner.wait_for_output("recorder", r"/tentacle/joint_states: 1 publisher\(s\) matched", 20)
        assert runner.wait(timeout=0.2) is None               # still running
        os.kill(pids["sim_node"], signal.SIGKILL)
        assert runner.wait() == 3
    assert runner.died == ("sim_node", -9)
    assert runner.exit_codes == {"recorder": 0, "sim_node": -9}
    assert ("bringup", "node sim_node exited with code -9 (killed by SIGKILL); stopping the graph") in lines
    assert_all_gone(pids, run_dir)
    assert [signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)] == handlers   # restored


def test_sigterm_leaves_no_process_behind(bringup, tmp_path):
    # SIGTERM half way through start-up: sim_node up, the recorder just started
    b = bringup("sim", "--only", "sim_node,recorder", "-p", f"recorder.output_dir:={tmp_path}/bags")
    b.wait_log(r"^bringup: starting recorder")
    run_dir = b.run_dir()
    b.proc.send_signal(signal.SIGTERM)
    assert b.wait_exit() == 0, b.output()
    assert "bringup: SIGTERM received while starting; stopping the graph" in b.output()
    assert processes_mentioning(run_dir) == [] and not os.path.exists(run_dir)

    # SIGTERM to the running emulated bus + driver (the driver starts once the pty link exists)
    b = bringup("emulated", "--only", "bus_emulator,driver_node")
    b.wait_log(r"^bringup: graph emulated up in")
    pids, run_dir = b.pids(), b.run_dir()
    out = b.output()
    assert out.index("bringup: bus_emulator up") < out.index("bringup: starting driver_node")
    assert re.search(rf"\[driver_node\] .*driving \[1, 2\] on {re.escape(run_dir)}/bus ", out)
    assert_node_processes(pids, "emulated")
    b.proc.send_signal(signal.SIGTERM)
    assert b.wait_exit() == 0, b.output()
    assert_all_gone(pids, run_dir)


def test_killed_runner_takes_its_nodes_along(bringup, tmp_path):
    """SIGKILL leaves the runner no chance to clean up: the kernel sends each node SIGTERM
    (parent-death signal, set with setpriv), so the recorder still finishes its file, and the
    runner's reaper child removes the run directory."""
    b = bringup("sim", "--only", "sim_node,recorder", "-p", f"recorder.output_dir:={tmp_path}/bags")
    b.wait_log(r"^bringup: graph sim up in")
    pids, run_dir = b.pids(), b.run_dir()
    b.proc.kill()
    b.wait_exit()
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and any(live(pid) for pid in pids.values()):
        time.sleep(0.05)
    while time.monotonic() < deadline and (os.path.exists(run_dir) or processes_mentioning(run_dir)):
        time.sleep(0.05)
    assert not any(live(pid) for pid in pids.values()) and processes_mentioning(run_dir) == []
    assert not os.path.exists(run_dir), "the run directory outlived a SIGKILLed runner"
    (bag,) = (tmp_path / "bags").glob("*/*.mcap")
    assert bag.read_bytes()[-8:] == b"\x89MCAP0\r\n"       # closed cleanly (summary written)
    assert (bag.parent / "metadata.yaml").is_file()                  # and the bag's metadata.yaml


def test_full_sim_graph(bringup, tmp_path):
    b = bringup("sim", "-p", f"recorder.output_dir:={tmp_path}/bags")
    b.wait_log(r"^bringup: graph sim up in", 60)
    pids, run_dir = b.pids(), b.run_dir()
    assert list(pids) == ["sim_node", "recorder", "policy_node"]
    assert_node_processes(pids, "sim")
    b.proc.send_signal(signal.SIGINT)
    assert b.wait_exit() == 0, b.output()
    assert_all_gone(pids, run_dir)

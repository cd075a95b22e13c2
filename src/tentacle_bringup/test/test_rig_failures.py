"""`tentacle-rig` when things go wrong: no graph running (a missing service or topic), bad
arguments, Ctrl-C, the policy node killed while `start --wait` follows its episode.

Each is one real process (`tentacle-rig ...` or `ros2 run tentacle_bringup rig ...`) that must
end with its exit code and one line saying what is wrong and what to start, never a traceback.
"""
from __future__ import annotations

import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from tentacle_bringup import GraphRunner, load_graph

REPO = Path(__file__).resolve().parents[3]
BIN = Path(sys.prefix) / "bin"
NO_GRAPH = "is the rig graph running? tentacle-bringup rig"


def rig(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "tentacle-rig"), *args], capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("args, service", [
    (("home",), "/tentacle/driver_node/home"),
    (("reboot", "--namespace", "rig2/"), "/rig2/driver_node/reboot"),
    (("release",), "/tentacle/driver_node/release"),
    (("start", "--wait"), "/tentacle/policy_node/start_episode"),
    (("stop",), "/tentacle/policy_node/stop_episode"),
])
def test_a_missing_service_exits_1_naming_it_and_what_to_start(args, service):
    result = rig(*args, "--timeout", "1")
    assert result.returncode == 1 and result.stdout == "", result.stdout + result.stderr
    hint = NO_GRAPH if "driver" in service else "is a graph with policy_node running? tentacle-bringup rig"
    assert result.stderr.startswith(f"tentacle-rig: no service {service} within 1 s: {hint}"), result.stderr
    assert result.stderr.count("\n") == 1, result.stderr  # one line, no traceback


def test_estop_on_the_topic_without_a_driver_and_bad_arguments():
    result = rig("estop", "--topic", "--timeout", "1")
    assert result.returncode == 1
    assert result.stderr.startswith(f"tentacle-rig: no subscriber of /tentacle/estop within 1 s: {NO_GRAPH}")
    for args, error in [(("home", "--timeout", "-1"), "argument --timeout: value: must be a finite number > 0 (s), "
                                                      "got -1.0"),
                        (("start", "--goal", "0.3", "nan", "0"), "argument --goal: value: must be a finite number "
                                                                 "(m), got nan"),
                        (("start", "--repetitions", "0"), "argument --repetitions: value: must be an integer >= 1, "
                                                          "got 0"),
                        (("start", "--open", "--closed"), "argument --closed: not allowed with argument --open"),
                        (("start", "--wait-timeout", "5"), "--wait-timeout needs --wait"),
                        (("stop", "--namespace", "my rig"), "--namespace: must be a ROS namespace")]:
        bad = rig(*args)
        assert bad.returncode == 2 and error in bad.stderr, (args, bad.stderr)


def test_ctrl_c_while_waiting_for_a_service_exits_130_without_a_traceback(launch, ros):
    waiting = launch("tentacle_bringup", "rig", "home", "--timeout", "60")
    # the command's node is in the graph: it is waiting for the service
    ros.wait_for(lambda: any(n.startswith("tentacle_rig_") for n in ros.node.get_node_names()), 20, "its node")
    waiting.proc.send_signal(signal.SIGINT)
    assert waiting.proc.wait(10) == 130
    assert waiting.output().strip() == "tentacle-rig: interrupted"


def test_start_wait_exits_1_when_the_policy_node_dies_mid_episode(launch, ros):
    import dataclasses
    import os

    # a graph in a namespace of its own (the option under test too):
    # its policy node killed mid-episode (DDS sees the node gone only after its lease, ~20 s;
    # its 1 Hz status stops at once)
    graph = dataclasses.replace(load_graph("sim", only=["sim_node", "policy_node"]), namespace="/lab2")
    with GraphRunner(graph, cwd=REPO, on_line=lambda node, stream, line: None) as g:
        g.start(timeout=60)
        waiting = launch("tentacle_bringup", "rig", "start", "--wait", "--namespace", "/lab2")
        ros.wait_for(lambda: "started: closed loop" in waiting.output(), 60, "the episode's start")
        os.kill(g.pids["policy_node"], signal.SIGKILL)
        assert waiting.proc.wait(15) == 1, waiting.output()
    assert re.search(r"^tentacle-rig: the policy node has sent no status on /diagnostics for 5 s \(gone\?\) before "
                     r"episode\(s\) \d+ ended$", waiting.output(), re.M), waiting.output()
    assert "Traceback" not in waiting.output()

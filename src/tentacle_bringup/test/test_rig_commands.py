"""`tentacle-rig` against the real sim graph (GraphRunner: sim_node, recorder, policy_node);
`tentacle-diag --once` on the same graph.

Each command is its own process (`tentacle-rig ...` or `ros2 run tentacle_bringup rig ...`);
the test's harness node hears the `episode` topic to check that what a command prints is what
the policy node published. The driver's services are tested on the emulated rig
(test_rig_driver_commands.py), the commands' failures in test_rig_failures.py.
"""
from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import pytest
from tentacle_bringup import GraphRunner, load_graph
from tentacle_bringup.runner import ros2_executable

REPO = Path(__file__).resolve().parents[3]
BIN = Path(sys.prefix) / "bin"


def rig(*args: str, timeout: float = 120.0, via_ros2_run: bool = False) -> subprocess.CompletedProcess:
    argv = [ros2_executable(), "run", "tentacle_bringup", "rig"] if via_ros2_run else [str(BIN / "tentacle-rig")]
    return subprocess.run([*argv, *args], capture_output=True, text=True, timeout=timeout, cwd=REPO)


@pytest.fixture(scope="module")
def sim_graph(tmp_path_factory):
    """One sim graph for this module's tests (each leaves it idle: no episode running or queued)."""
    lines = []
    graph = load_graph("sim", {"recorder": {"output_dir": str(tmp_path_factory.mktemp("bags"))}})
    with GraphRunner(graph, cwd=REPO, on_line=lambda node, stream, line: lines.append((node, line))) as g:
        g.start(timeout=60)
        yield g


@pytest.fixture
def episodes(ros):
    """The `episode` messages the harness hears, in order."""
    from tentacle_interfaces import contract
    from tentacle_interfaces.msg import Episode

    heard = []
    ros.node.create_subscription(Episode, "/tentacle/episode", heard.append, contract.qos_profile("episode"))
    return heard


def test_start_wait_runs_a_whole_episode_and_prints_its_outcome(sim_graph, episodes, ros):
    done = rig("start", "--wait", "--timeout", "20")
    assert done.returncode == 0, done.stdout + done.stderr
    out = done.stdout.splitlines()
    first = int(re.fullmatch(r"tentacle-rig start: queued 1 closed episode\(s\) to \(0\.3, 0\.13\) m, ids from (\d+)",
                             out[0]).group(1))
    assert re.fullmatch(rf"tentacle-rig start: episode {first} started: closed loop, goal \(0\.3, 0\.13\) m, "
                        r"30 steps, policy e2_stage1_rig@\w+", out[1]), out
    ended = re.fullmatch(rf"tentacle-rig start: episode {first} ended: (reached|timeout), final distance "
                         r"(\d+\.\d\d) mm, 30 of 30 steps; (.+)", out[2])
    assert ended and len(out) == 3, out
    # what it printed is what the policy node published
    end = ros.wait_for(lambda: next((m for m in episodes if m.id == first and m.event == 1), None), 5, "the END")
    from tentacle_interfaces import contract
    assert ended.group(1) == contract.OUTCOME_NAMES[end.outcome] and ended.group(3) == end.reason
    assert math.isclose(float(ended.group(2)), end.final_distance * 1e3, abs_tol=0.005)

    # a goal the policy cannot be asked: the policy node's refusal, exit 1, nothing started
    refused = rig("start", "--open", "--goal", "0.1", "0.05", "0", via_ros2_run=True)
    assert refused.returncode == 1 and refused.stdout == "", refused.stdout + refused.stderr
    assert refused.stderr.startswith("tentacle-rig start: refused: goal: policy e2_stage1_rig was trained for the "
                                     "single goal (0.3, 0.13) m"), refused.stderr

    # /diagnostics of the graph (the policy node's: the sim node publishes none), the last episode in it
    shown = subprocess.run([str(BIN / "tentacle-diag"), "--once", "--keys"], capture_output=True, text=True,
                           timeout=30)
    assert shown.returncode == 0, shown.stdout + shown.stderr
    assert re.search(rf"^OK     /tentacle/policy_node: policy: idle; last episode {first}: {ended.group(1)}, "
                     rf"{ended.group(2)} mm", shown.stdout, re.M), shown.stdout
    assert re.search(r"^       queued = 0$", shown.stdout, re.M), shown.stdout


def test_stop_aborts_the_running_episode_and_the_waiting_start_says_so(sim_graph, episodes, ros, launch):
    waiting = launch("tentacle_bringup", "rig", "start", "--repetitions", "3", "--wait")
    started = ros.wait_for(lambda: re.search(r"episode (\d+) started", waiting.output()), 30, "the first episode")
    first = int(started.group(1))
    stopped = rig("stop")
    assert stopped.returncode == 0, stopped.stdout + stopped.stderr
    assert stopped.stdout == f"tentacle-rig stop: stopped episode {first}; 2 queued dropped; the winches hold\n"
    assert waiting.proc.wait(20) == 1, waiting.output()
    out = waiting.output()
    assert re.search(rf"episode {first} ended: aborted, final distance \d+\.\d\d mm, \d+ of 30 steps; "
                     r"stopped by ~/stop_episode", out), out
    assert f"tentacle-rig: episode(s) {first + 1}, {first + 2} were dropped from the queue before they started" in out
    assert "Traceback" not in out
    assert [(m.id, m.event) for m in episodes] == [(first, 0), (first, 1)]  # none of the dropped ones ran

    again = rig("stop")
    assert again.returncode == 0 and again.stdout == ("tentacle-rig stop: no episode running; 0 queued dropped; "
                                                      "the winches hold\n"), again.stdout + again.stderr


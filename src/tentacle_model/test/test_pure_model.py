"""The model with no ROS at all: every module imports, a solve, the simulated chain (tentacle_sim's
pure core) and the ``tentacle-model`` command line run, in a Python process in which rclpy and every ROS message
package cannot be imported (a meta-path finder refuses them, as on a machine without ROS)."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

DESIGN = Path(__file__).resolve().parents[3] / "config" / "designs" / "paper_initial.yaml"

#: What a process without ROS lacks: rclpy and every message package the workspace imports.
BLOCKED = ("rclpy", "std_msgs", "sensor_msgs", "geometry_msgs", "visualization_msgs", "rcl_interfaces",
           "tentacle_interfaces", "builtin_interfaces", "ament_index_python", "diagnostic_msgs",
           "std_srvs", "lifecycle_msgs", "tf2_msgs", "rosidl_runtime_py", "rpyutils")

BLOCKER = textwrap.dedent(f"""
    import importlib.abc, sys

    BLOCKED = {BLOCKED!r}

    class NoRos(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in BLOCKED:
                raise ModuleNotFoundError(f"{{name}} is blocked: no ROS in this process", name=name)
            return None

    sys.meta_path.insert(0, NoRos())
""")


def run_without_ros(code: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """Run ``code`` after the blocker in a fresh interpreter of this venv."""
    return subprocess.run([sys.executable, "-c", BLOCKER + textwrap.dedent(code)],
                          capture_output=True, text=True, timeout=timeout)


def test_the_blocker_blocks_ros_and_the_ros_side():
    # Without this the other tests could pass with ROS imported: the guard must itself fail.
    done = run_without_ros(f"""
        import importlib
        for name in ("rclpy", "tentacle_interfaces.msg", "sensor_msgs.msg", "tentacle_sim.sim_node"):
            try:
                importlib.import_module(name)
            except ImportError as exc:
                print("blocked", name)
            else:
                print("imported", name)
    """)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split("\n")[:4] == ["blocked rclpy", "blocked tentacle_interfaces.msg",
                                           "blocked sensor_msgs.msg", "blocked tentacle_sim.sim_node"]


def test_every_core_module_imports_without_ros():
    done = run_without_ros(f"""
        import importlib, pkgutil, sys
        import tentacle_model

        # every module: tentacle_model has no ROS side (nodes live in tentacle_sim / tentacle_ros)
        core = [m.name for m in pkgutil.walk_packages(tentacle_model.__path__, "tentacle_model.")]
        for name in core:
            importlib.import_module(name)
        leaked = sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED)
        print(" ".join(core))
        print("leaked:", leaked)
    """)
    assert done.returncode == 0, done.stderr
    core, leaked = done.stdout.strip().split("\n")
    names = set(core.split())
    # The walk found the package's modules (a broken walk would import nothing and pass).
    assert {"tentacle_model.design", "tentacle_model.equilibrium", "tentacle_model.paths",
            "tentacle_model.commands", "tentacle_model.names", "tentacle_model.cli"} <= names
    assert leaked == "leaked: []"


def test_solve_and_the_simulated_chain_without_ros():
    done = run_without_ros(f"""
        import json
        import numpy as np
        from tentacle_model import TendonDesign, solve
        from tentacle_model.commands import CommandError
        from tentacle_sim.sim_chain import SimTentacle

        design = TendonDesign.from_yaml({str(DESIGN)!r})
        eq = solve(design, np.array([1.0, 2.0]))
        sim = SimTentacle(design)
        requested, clamped = sim.command_message(["winch_2", "winch_1"], [2.0, 1e3])
        sim.advance(0.01)
        try:
            sim.command_message(["winch_1"], [0.0])
        except CommandError as exc:
            rejected = str(exc)
        print(json.dumps({{"joints": eq.joint_angles.tolist(), "requested": requested.tolist(),
                          "clamped": clamped, "sim_winches": sim.winch_angles.tolist(),
                          "upper": design.winch_limits[:, 1].tolist(), "rejected": rejected}}))
    """)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert len(out["joints"]) == 3 and any(abs(v) > 1e-3 for v in out["joints"])
    assert out["requested"] == [1000.0, 2.0] and out["clamped"] == [0]
    assert out["sim_winches"][0] <= out["upper"][0]
    assert out["rejected"].startswith("winch_commands: name must list")


def test_the_command_line_without_ros(tmp_path):
    done = run_without_ros(f"""
        import sys
        from tentacle_model.cli import main

        design = {str(DESIGN)!r}
        codes = [main(["solve", design, "--winch", "1.0", "2.0", "--json"]),
                 main(["manifold-error", design, "--actions", "3", "--max-iter", "20", "--json"]),
                 main(["plot", design, "--out", {str(tmp_path)!r}, "--winch", "1.0", "1.0"]),
                 main(["solve", design, "--winch", "1.0"])]
        print("codes", *codes)
    """, timeout=300)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.strip().split("\n")
    solved, manifold = json.loads(lines[0]), json.loads(lines[1])
    assert len(solved["joint_angles"]) == 3 and solved["units"]["joint_angles"] == "rad"
    assert manifold["num_actions"] == 3
    assert lines[-1] == "codes 0 0 0 2"
    assert {"chain.png", "workspace.png", "manifold.png"} <= {p.name for p in tmp_path.iterdir()}
    assert "--winch: this design has M=2 winches" in done.stderr

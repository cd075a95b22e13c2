"""The workspace's layout holds: every hardware stand-in lives in tentacle_sim, the model is pure.

Read statically from the sources (``ast`` for imports and classes, the manifests and setup.py
for what each package ships), so a stand-in that creeps back into a product package, or an
rclpy import into the model, fails here with the file that did it.
"""
from __future__ import annotations

import ast
import re
import xml.etree.ElementTree as ET
from pathlib import Path

SRC = Path(__file__).resolve().parents[2]
#: Packages whose code runs on the real rig (or offline, codesign): none may hold or import a stand-in.
PRODUCT = ("tentacle_model", "tentacle_ros", "tentacle_interfaces", "tentacle_driver", "tentacle_vision",
           "tentacle_policy", "tentacle_codesign")
#: The stand-ins' executables: shipped by tentacle_sim alone.
STAND_IN_EXECUTABLES = {"sim_node", "bus_emulator", "emulation-build", "render_publisher", "tentacle-vision-render",
                        "fault", "tentacle-emulator-fault"}
#: What makes a module a stand-in: it opens a pseudo-terminal (a fake serial port) or defines
#: an emulated servo, bus, renderer or simulated chain.
STAND_IN_CLASS = re.compile(r"Emulat|Render|^Sim[A-Z]|PhysicalChain|ChainProcess")
ROS_IMPORTS = {"rclpy", "std_msgs", "sensor_msgs", "geometry_msgs", "visualization_msgs", "tf2_msgs",
               "builtin_interfaces", "rcl_interfaces", "diagnostic_msgs", "std_srvs", "lifecycle_msgs",
               "tentacle_interfaces", "tentacle_ros"}


def code_files(package: str) -> list[Path]:
    """The package's own Python modules (not its tests)."""
    root = SRC / package / package
    return sorted(root.rglob("*.py")) if root.is_dir() else []


def imports(path: Path) -> set[str]:
    """Full dotted names imported anywhere in ``path`` (lazy imports inside functions too)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
    return out


def console_scripts(package: str) -> set[str]:
    text = (SRC / package / "setup.py").read_text() if (SRC / package / "setup.py").exists() else ""
    return set(re.findall(r"'([\w\-]+) = [\w.]+:\w+'", text))


def manifest_keys(package: str, run_only: bool = False) -> set[str]:
    """The package.xml's dependency keys (only what it needs to run, with ``run_only``)."""
    root = ET.parse(SRC / package / "package.xml").getroot()
    tags = ("depend", "exec_depend") if run_only else ("depend", "exec_depend", "build_depend", "test_depend")
    return {e.text.strip() for tag in tags for e in root.iter(tag)}


def test_the_layout_check_sees_the_workspace():
    # a wrong SRC or a broken parser would make every check below pass on nothing
    assert set(PRODUCT) | {"tentacle_sim", "tentacle_bringup"} <= {p.name for p in SRC.iterdir() if p.is_dir()}
    assert len(code_files("tentacle_sim")) >= 10 and len(code_files("tentacle_model")) >= 10
    assert {"sim_node", "bus_emulator", "render_publisher"} <= console_scripts("tentacle_sim")
    assert "rclpy" in imports(SRC / "tentacle_sim" / "tentacle_sim" / "sim_node.py")
    assert "tentacle_sim" in manifest_keys("tentacle_policy") - manifest_keys("tentacle_policy", run_only=True)


def test_stand_ins_live_only_in_tentacle_sim():
    found = []
    for package in PRODUCT:
        for path in code_files(package):
            rel = path.relative_to(SRC)
            tree = ast.parse(path.read_text(), str(path))
            found += [f"{rel}: imports {name}" for name in imports(path)
                      if name.split(".")[0] == "tentacle_sim" or name in ("pty", "os.openpty")]
            found += [f"{rel}: defines class {n.name}" for n in ast.walk(tree)
                      if isinstance(n, ast.ClassDef) and STAND_IN_CLASS.search(n.name)]
        shipped = console_scripts(package) & STAND_IN_EXECUTABLES
        found += [f"{package}/setup.py: ships {exe}" for exe in sorted(shipped)]
        if "tentacle_sim" in manifest_keys(package, run_only=True):
            found.append(f"{package}/package.xml: runs on tentacle_sim (its tests may, with a test_depend)")
    assert found == [], "stand-ins outside tentacle_sim:\n" + "\n".join(found)
    assert console_scripts("tentacle_sim") == STAND_IN_EXECUTABLES


def test_the_model_is_pure_and_ships_no_node():
    leaked = [f"{p.relative_to(SRC)}: {name}" for p in code_files("tentacle_model") for name in imports(p)
              if name.split(".")[0] in ROS_IMPORTS]
    assert leaked == [], "tentacle_model imports ROS:\n" + "\n".join(leaked)
    assert not manifest_keys("tentacle_model") & ROS_IMPORTS
    assert console_scripts("tentacle_model") == {"tentacle-model"}
    assert not (SRC / "tentacle_model" / "tentacle_model" / "ros").exists()


def test_the_ros_kit_has_one_home():
    # node_main, params, convert, chain_tf and topic_owner: in tentacle_ros and nowhere else
    kit = {"node_main", "params", "convert", "chain_tf", "topic_owner"}
    assert kit <= {p.stem for p in code_files("tentacle_ros")}
    elsewhere = [str(p.relative_to(SRC)) for pkg in PRODUCT + ("tentacle_sim", "tentacle_bringup") if pkg != "tentacle_ros"
                 for p in code_files(pkg) if p.stem in kit]
    assert elsewhere == []

"""Every import of every workspace package is declared in its package.xml.

Static: the imports of each package's Python files are read with ``ast`` (every import
statement, also those inside functions: a lazy import is still a dependency), mapped to
manifest keys by one table, and checked against the manifest. Package code needs an
``exec_depend`` (or ``depend``); test code (``test/``) may also use a ``test_depend``. A
Python package with no rosdep key is declared by an XML comment ``<!-- pip: NAME ... -->``
naming its PyPI package; only the names of :data:`PIP_ONLY` are accepted that way.
The standard library (``sys.stdlib_module_names``) and a package's own imports are ignored.
"""
from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2]
REPO = SRC.parent

#: Import name -> rosdep key, for imports that are not ROS or workspace packages of that name.
ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "cv2": "python3-opencv",
    "matplotlib": "python3-matplotlib",
    "torch": "python3-torch",
    "serial": "python3-serial",
    "pytest": "python3-pytest",
    "dynamixel_sdk": "dynamixel_sdk",  # ROBOTIS' SDK is a released ROS package
}
#: ROS packages imported under their own name (the key is the name).
ROS_PACKAGES = {"rclpy", "launch", "launch_ros", "ament_index_python", "builtin_interfaces", "std_msgs",
                "std_srvs", "sensor_msgs", "geometry_msgs", "visualization_msgs", "diagnostic_msgs",
                "rcl_interfaces", "lifecycle_msgs", "tf2_msgs", "rosidl_runtime_py"}
#: Import name -> PyPI package, for the Python packages that have no rosdep key.
PIP_ONLY = {"mcap": "mcap", "rosbags": "rosbags", "cma": "cma", "ray": "ray", "gymnasium": "gymnasium"}
PIP_COMMENT = re.compile(r"^\s*pip:\s*([A-Za-z0-9_.\-]+)")
#: A product package's tests run against the hardware stand-ins, which exec-depend on that very
#: package; a test_depend would be a cycle (colcon orders test_depends too), so the tests declare
#: them by a comment ``<!-- test stand-ins: tentacle_sim -->``: only this name is accepted that way.
STAND_INS = "tentacle_sim"
STAND_IN_COMMENT = re.compile(r"^\s*test stand-ins:\s*([A-Za-z0-9_]+)")


def manifest(path: Path) -> dict:
    """The package's name, run keys, test keys and documented pip names."""
    # A TreeBuilder that keeps comments: the pip declarations are XML comments.
    root = ET.parse(path, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))).getroot()
    keys = lambda *tags: {e.text.strip() for t in tags for e in root.iter(t)}  # noqa: E731
    pip = {m.group(1) for c in root.iter(ET.Comment) if (m := PIP_COMMENT.match(c.text or ""))}
    stand_ins = {m.group(1) for c in root.iter(ET.Comment) if (m := STAND_IN_COMMENT.match(c.text or ""))}
    return {"name": root.findtext("name").strip(), "run": keys("exec_depend", "depend"),
            "test": keys("test_depend") | (stand_ins & {STAND_INS}), "pip": pip,
            "stand_ins": stand_ins}


def imported_names(path: Path) -> set[str]:
    """Top-level names of the absolute imports in a Python file."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def undeclared(package_dir: Path, workspace: set[str]) -> list[str]:
    """One line per import the package's manifest does not declare: package, module, import."""
    m = manifest(package_dir / "package.xml")
    problems = [f"{m['name']}: package.xml: <!-- pip: {name} --> is not a pip-only package (those: "
                f"{sorted(PIP_ONLY.values())}); declare its rosdep key" for name in sorted(m["pip"] - set(PIP_ONLY.values()))]
    problems += [f"{m['name']}: package.xml: <!-- test stand-ins: {name} --> names no stand-in package (that is "
                 f"{STAND_INS} alone); declare a test_depend" for name in sorted(m["stand_ins"] - {STAND_INS})]
    for path in sorted(package_dir.rglob("*.py")):
        rel = path.relative_to(package_dir)
        if rel.name == "setup.py" or "__pycache__" in rel.parts:
            continue
        is_test = rel.parts[0] == "test"
        declared = m["run"] | (m["test"] if is_test else set())
        for name in sorted(imported_names(path) - set(sys.stdlib_module_names) - {m["name"]}):
            where = f"{m['name']}: {rel}: import {name}"
            if name in PIP_ONLY:
                if PIP_ONLY[name] not in m["pip"]:
                    problems.append(f"{where}: no rosdep key; add <!-- pip: {PIP_ONLY[name]} --> to package.xml")
                continue
            key = ROSDEP_KEYS.get(name, name if name in ROS_PACKAGES | workspace else None)
            if key is None:
                problems.append(f"{where}: not in test_manifests.py's table; add its manifest key there")
            elif key not in declared:
                tag = "test_depend" if is_test else "exec_depend"
                problems.append(f"{where}: undeclared; add <{tag}>{key}</{tag}> to package.xml")
    return problems


def workspace_packages() -> dict[str, Path]:
    return {manifest(p)["name"]: p.parent for p in sorted(SRC.glob("*/package.xml"))}


@pytest.mark.parametrize("package", sorted(workspace_packages()))
def test_every_import_is_declared(package):
    packages = workspace_packages()
    assert undeclared(packages[package], set(packages)) == []


def test_pip_only_packages_are_in_the_requirements():
    required = {re.split(r"[\[=<>~ ]", line.strip())[0].lower() for line in
                (REPO / "requirements.txt").read_text().splitlines() if line.strip() and not line.startswith("#")}
    assert set(PIP_ONLY.values()) <= required


def _fake_package(root: Path, manifest_body: str, module: str, test_module: str = "") -> Path:
    pkg = root / "fake_pkg"
    (pkg / "fake_pkg").mkdir(parents=True)
    (pkg / "test").mkdir()
    (pkg / "package.xml").write_text(f'<?xml version="1.0"?>\n<package format="3"><name>fake_pkg</name>'
                                     f'{manifest_body}</package>\n')
    (pkg / "fake_pkg" / "core.py").write_text(module)
    (pkg / "test" / "test_core.py").write_text(test_module)
    return pkg


def test_a_fabricated_undeclared_import_is_caught(tmp_path):
    pkg = _fake_package(
        tmp_path, "<exec_depend>python3-numpy</exec_depend><test_depend>python3-pytest</test_depend>"
                  "<!-- pip: cma -->",
        "import json\nimport numpy as np\nimport cma\nfrom fake_pkg import core\n\n"
        "def later():\n    import cv2\n    from rosbags.highlevel import AnyReader\n",
        "import pytest\nimport sensor_msgs.msg\n")
    assert undeclared(pkg, {"fake_pkg"}) == [
        "fake_pkg: fake_pkg/core.py: import cv2: undeclared; add <exec_depend>python3-opencv</exec_depend> "
        "to package.xml",
        "fake_pkg: fake_pkg/core.py: import rosbags: no rosdep key; add <!-- pip: rosbags --> to package.xml",
        "fake_pkg: test/test_core.py: import sensor_msgs: undeclared; add <test_depend>sensor_msgs</test_depend> "
        "to package.xml"]


def test_test_only_keys_do_not_cover_package_code_and_unknown_names_are_caught(tmp_path):
    pkg = _fake_package(tmp_path, "<test_depend>python3-yaml</test_depend><!-- pip: numpy -->",
                        "import yaml\nimport some_unmapped_thing\n")
    assert undeclared(pkg, {"fake_pkg"}) == [
        "fake_pkg: package.xml: <!-- pip: numpy --> is not a pip-only package (those: "
        f"{sorted(PIP_ONLY.values())}); declare its rosdep key",
        "fake_pkg: fake_pkg/core.py: import some_unmapped_thing: not in test_manifests.py's table; add its "
        "manifest key there",
        "fake_pkg: fake_pkg/core.py: import yaml: undeclared; add <exec_depend>python3-yaml</exec_depend> "
        "to package.xml"]

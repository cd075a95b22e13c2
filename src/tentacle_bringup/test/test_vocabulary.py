"""The rig's vocabulary has one owner each, and no package copies it.

- ``tentacle_interfaces.contract``: the namespace, the topic and service types, the episode
  events and outcomes (values and names);
- ``tentacle_model.paths``: the default config file names and the policy artifact's format id.

Static: every package's non-test code (``src/<pkg>/**/*.py`` but ``test/`` and ``setup.py``,
which runs before any workspace package is installed) is read with ``ast``, and a literal
that spells an owned word is a copy: a string equal to the namespace or a contract type, an
upper-case constant bound to an outcome name or an ``OUTCOME_*``/``EVENT_*`` integer, a dict
pairing integers with outcome names, a string equal to a default file name (outside
tentacle_codesign, whose own config names are its own) or the format id. A copy drifts
silently when the owner changes; importing the owner's name cannot. A fabricated package (as
in test_manifests.py) shows that each kind of copy is caught. Docstrings and messages may
still name the words: only a literal that *is* the word counts.

- ``tentacle_model.checks``: the range rule of a number and its words (``check_number``).
  Outside checks.py, a string literal (an f-string's literal text joined, docstrings aside)
  that is one of its kind words (``KIND_WORDS``: "an integer", "a finite number") or writes a
  rule in them ("must be an integer ...", "a finite number > 0 ...") or in the spellings the
  configs used before they called it ("must be a positive number", "must be finite and > 0")
  is a check written by hand: its wording and its idea of a number (``True``, ``inf``, ``2.5``
  for an integer) drift from every other config's. A rule check_number cannot write (an open
  bound, a set of values, a bound in the servo's units) is worded otherwise and is not caught.
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

from tentacle_interfaces import contract
from tentacle_model import paths
from tentacle_model.checks import KIND_WORDS

SRC = Path(__file__).resolve().parents[2]
CONTRACT = Path("tentacle_interfaces", "tentacle_interfaces", "contract.py")
PATHS = Path("tentacle_model", "tentacle_model", "paths.py")
CHECKS = Path("tentacle_model", "tentacle_model", "checks.py")

TYPES = {t.type for t in contract.TOPICS.values()} | {s[0] for s in contract.SERVICES.values()}
OUTCOME_NAMES = set(contract.OUTCOME_NAMES.values())
FILE_NAMES = {value for name, value in vars(paths).items()
              if isinstance(value, str) and (name.endswith("_FILE") or name.startswith("DEFAULT_"))}
#: Copies left until their module imports the owner's name (file -> what it copies).
#: export.py: ``from tentacle_model.paths import POLICY_FORMAT as FORMAT`` removes this one.


def _sources(root: Path):
    """(package, path relative to it, absolute path) of every non-test Python file."""
    for pkg in sorted(p for p in root.iterdir() if (p / "package.xml").is_file()):
        for file in sorted(pkg.rglob("*.py")):
            rel = file.relative_to(pkg)
            if rel.parts[0] != "test" and rel.name != "setup.py":
                yield pkg.name, rel, file


def _constant(node, kind):
    return isinstance(node, ast.Constant) and type(node.value) is kind


def _targets(node: ast.Assign | ast.AnnAssign):
    """(name, value node) for each simple target, tuples unpacked pairwise."""
    for target in node.targets if isinstance(node, ast.Assign) else [node.target]:
        if isinstance(target, ast.Name):
            yield target.id, node.value
        elif isinstance(target, ast.Tuple) and isinstance(node.value, ast.Tuple) \
                and len(target.elts) == len(node.value.elts):
            yield from ((t.id, v) for t, v in zip(target.elts, node.value.elts) if isinstance(t, ast.Name))


def _copies_in(tree: ast.AST, owns_contract: bool, owns_paths: bool, codesign: bool):
    """(line, what was copied, its owner) in one module."""
    for node in ast.walk(tree):
        if not owns_contract:
            if _constant(node, str) and node.value in TYPES:
                yield node.lineno, f"the topic type {node.value!r}", "tentacle_interfaces.contract.TOPICS"
            if _constant(node, str) and node.value == contract.NAMESPACE:
                yield node.lineno, f"the namespace {node.value!r}", "tentacle_interfaces.contract.NAMESPACE"
            if isinstance(node, (ast.Assign, ast.AnnAssign)) and node.value is not None:
                for name, value in _targets(node):
                    if name.startswith(("OUTCOME_", "EVENT_")) and _constant(value, int):
                        yield node.lineno, f"{name} = {value.value}", f"tentacle_interfaces.contract.{name}"
                    elif name.isupper() and _constant(value, str) and value.value in OUTCOME_NAMES:
                        yield (node.lineno, f"the outcome name {value.value!r}",
                               "tentacle_interfaces.contract.OUTCOME_NAMES")
            if isinstance(node, ast.Dict):
                pairs = [(k, v) for k, v in zip(node.keys, node.values) if k is not None]
                named = [k.value if _constant(k, int) else v.value for k, v in pairs
                         if (_constant(k, int) and _constant(v, str) and v.value in OUTCOME_NAMES)
                         or (_constant(k, str) and k.value in OUTCOME_NAMES and _constant(v, int))]
                if len(named) >= 2:
                    yield node.lineno, "outcome values and names", "tentacle_interfaces.contract.OUTCOME_NAMES"
        if not owns_paths and _constant(node, str):
            if node.value == paths.POLICY_FORMAT:
                yield node.lineno, f"the policy format {node.value!r}", "tentacle_model.paths.POLICY_FORMAT"
            elif node.value in FILE_NAMES and not codesign:
                yield node.lineno, f"the default file name {node.value!r}", "tentacle_model.paths"


def copies(root: Path) -> list[str]:
    """One line per copy of an owned word under ``root`` (a src/ folder of packages)."""
    out = []
    for pkg, rel, file in _sources(root):
        tree = ast.parse(file.read_text(encoding="utf-8"), filename=str(file))
        where = Path(pkg, rel)
        found = _copies_in(tree, where == CONTRACT, where == PATHS, pkg == "tentacle_codesign")
        for line, what, owner in sorted(found, key=lambda c: c[0]):
            out.append(f"{where.as_posix()}:{line}: {what} is a copy; import it from {owner}")
    return out


def test_no_package_copies_the_vocabulary():
    assert copies(SRC) == []


def test_the_owners_define_what_the_scan_looks_for():
    assert "sensor_msgs/msg/JointState" in TYPES and "tentacle_interfaces/msg/Episode" in TYPES
    assert OUTCOME_NAMES == {"none", "reached", "timeout", "aborted"}
    assert {"tags.yaml", "config/vision/tags.yaml", "policy.json", "xm430_rig.yaml"} <= FILE_NAMES


def _fake_package(root: Path, name: str, module: str, test_module: str = "") -> Path:
    pkg = root / name
    (pkg / name).mkdir(parents=True)
    (pkg / "test").mkdir()
    (pkg / "package.xml").write_text(f'<?xml version="1.0"?>\n<package format="3"><name>{name}</name></package>\n')
    (pkg / name / "core.py").write_text(module)
    (pkg / "test" / "test_core.py").write_text(test_module)  # tests may spell the words out
    (pkg / "setup.py").write_text("data = ['policy.json']\n")
    return pkg


def test_a_fabricated_copy_of_each_kind_is_caught(tmp_path):
    _fake_package(tmp_path, "fake_pkg", (
        '"""Reads sensor_msgs/msg/JointState (a docstring may name it)."""\n'
        'TYPES = {"joint_states": "sensor_msgs/msg/JointState"}\n'
        'OUTCOME_REACHED = 1\n'
        'EVENT_START, EVENT_END = 0, 1\n'
        'REACHED, TIMEOUT = "reached", "timeout"\n'
        'OUTCOME = {1: "reached", 2: "timeout", 3: "aborted"}\n'
        'FORMAT = "tentacle_codesign.policy/2"\n'
        'NS = "/tentacle"\n'
        'def f(p):\n    return p / "tag_calibration.yaml", "config/designs/paper_initial.yaml"\n'
        'status = "timeout"  # a lower-case variable is no constant\n'
        'counts = {"reached": 3}  # one pair is a count, not the outcome table\n'),
        'TYPE = "sensor_msgs/msg/JointState"\nOUTCOME_NONE = 0\n')
    _fake_package(tmp_path, "tentacle_codesign", 'NAME = "policy.json"\nFORMAT = "tentacle_codesign.policy/2"\n')
    core = "fake_pkg/fake_pkg/core.py"
    found = copies(tmp_path)
    expected = [
        f"{core}:2: the topic type 'sensor_msgs/msg/JointState' is a copy; import it from "
        "tentacle_interfaces.contract.TOPICS",
        f"{core}:3: OUTCOME_REACHED = 1 is a copy; import it from tentacle_interfaces.contract.OUTCOME_REACHED",
        f"{core}:4: EVENT_START = 0 is a copy; import it from tentacle_interfaces.contract.EVENT_START",
        f"{core}:4: EVENT_END = 1 is a copy; import it from tentacle_interfaces.contract.EVENT_END",
        f"{core}:5: the outcome name 'reached' is a copy; import it from tentacle_interfaces.contract.OUTCOME_NAMES",
        f"{core}:5: the outcome name 'timeout' is a copy; import it from tentacle_interfaces.contract.OUTCOME_NAMES",
        f"{core}:6: outcome values and names is a copy; import it from tentacle_interfaces.contract.OUTCOME_NAMES",
        f"{core}:7: the policy format 'tentacle_codesign.policy/2' is a copy; import it from "
        "tentacle_model.paths.POLICY_FORMAT",
        f"{core}:8: the namespace '/tentacle' is a copy; import it from tentacle_interfaces.contract.NAMESPACE",
        f"{core}:10: the default file name 'tag_calibration.yaml' is a copy; import it from tentacle_model.paths",
        f"{core}:10: the default file name 'config/designs/paper_initial.yaml' is a copy; import it from "
        "tentacle_model.paths",
        # codesign keeps its file names (its own config), but not the format id
        "tentacle_codesign/tentacle_codesign/core.py:2: the policy format 'tentacle_codesign.policy/2' is a copy; "
        "import it from tentacle_model.paths.POLICY_FORMAT",
    ]
    assert sorted(found) == sorted(expected), found


_KINDS = "|".join(re.escape(words) for words in KIND_WORDS.values())
#: A number rule in words, as check_number writes it or as the configs wrote it by hand.
HAND_WRITTEN_RULE = re.compile(
    rf"must be (?:{_KINDS}|a positive (?:number|integer)\b|finite and [<>])|(?:{_KINDS}) [<>]")


def _texts(tree: ast.AST):
    """(line, text) of every string literal but docstrings; an f-string's literal parts joined
    with ``{}`` for each value, and each string inside a value on its own."""
    skip = {id(node.value) for node in ast.walk(tree) if isinstance(node, ast.Expr)} \
        | {id(v) for node in ast.walk(tree) if isinstance(node, ast.JoinedStr) for v in node.values}
    for node in ast.walk(tree):
        if isinstance(node, ast.JoinedStr):
            yield node.lineno, "".join(v.value if isinstance(v, ast.Constant) else "{}" for v in node.values)
        elif _constant(node, str) and id(node) not in skip:
            yield node.lineno, node.value


def hand_written_rules(root: Path) -> list[str]:
    """One line per number rule written by hand under ``root`` (a src/ folder of packages)."""
    out = []
    for pkg, rel, file in _sources(root):
        where = Path(pkg, rel)
        if where == CHECKS:
            continue
        for line, text in sorted(_texts(ast.parse(file.read_text(encoding="utf-8"), filename=str(file)))):
            if text in KIND_WORDS.values() or HAND_WRITTEN_RULE.search(text):
                out.append(f"{where.as_posix()}:{line}: {text!r} writes a number rule by hand; use "
                           "tentacle_model.checks (check_number, or number_fits and number_rule)")
    return out


def test_no_package_writes_a_number_rule_by_hand():
    assert hand_written_rules(SRC) == []


def test_a_fabricated_hand_written_rule_is_caught(tmp_path):
    _fake_package(tmp_path, "fake_pkg", (
        '"""Each field must be an integer >= 1 (a docstring may say so)."""\n'
        'def f(name, v, kind):\n'
        '    raise ValueError(f"{name}: must be an integer >= 1, got {v!r}")\n'
        'RULE = ("rate", "a finite number > 0 (Hz)")\n'
        'def g(key, kind):\n'
        '    return f"{key}: must be {\'an integer\' if kind is int else \'a number\'}"\n'
        'def h(name):\n'
        '    return f"checks.{name}: must be a positive number", "cmaes.sigma: must be finite and > 0"\n'
        'OTHER = ["every value must be finite", "must be in [0, 0.5)", "must be 1 or -1", "a number",\n'
        '         "goal: must be finite and in frame base", "--jobs: must be >= 1"]\n'),
        'TEXT = "x: must be an integer >= 1"\n')
    (tmp_path / "tentacle_model" / "tentacle_model").mkdir(parents=True)
    (tmp_path / "tentacle_model" / "package.xml").write_text("<package><name>tentacle_model</name></package>\n")
    (tmp_path / "tentacle_model" / "tentacle_model" / "checks.py").write_text('KIND = "an integer"\n')
    core = "fake_pkg/fake_pkg/core.py"
    rule = "writes a number rule by hand; use tentacle_model.checks (check_number, or number_fits and number_rule)"
    assert hand_written_rules(tmp_path) == [
        f"{core}:3: '{{}}: must be an integer >= 1, got {{}}' {rule}",
        f"{core}:4: 'a finite number > 0 (Hz)' {rule}",
        f"{core}:6: 'an integer' {rule}",
        f"{core}:8: 'checks.{{}}: must be a positive number' {rule}",
        f"{core}:8: 'cmaes.sigma: must be finite and > 0' {rule}",
    ]

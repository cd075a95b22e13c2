"""The topic contract: one definition, mapped to rclpy QoS, documented in tentacle_interfaces/README.md."""
import os
import subprocess
import sys
from pathlib import Path

from tentacle_interfaces import contract
from tentacle_model.names import joint_names, winch_names

REPO = Path(__file__).resolve().parents[3]


def test_qos_profiles_follow_the_contract():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    for name in ("winch_commands", "winch_states", "joint_states", "episode", "design"):
        assert contract.qos_profile(name).reliability == ReliabilityPolicy.RELIABLE, name
    for name in ("design", "goal"):
        q = contract.qos_profile(name)
        assert q.durability == DurabilityPolicy.TRANSIENT_LOCAL and q.depth == 1, name
    assert contract.qos_profile("image_raw").reliability == ReliabilityPolicy.BEST_EFFORT
    assert contract.qos_profile("winch_commands").durability == DurabilityPolicy.VOLATILE


def test_names_are_relative_and_typed():
    for name, topic in contract.TOPICS.items():
        # global by convention: /diagnostics and tf2's /tf, /tf_static; everything else relative
        assert name in ("/diagnostics", "/tf", "/tf_static") or not name.startswith("/"), name
        pkg, kind, typ = topic.type.split("/")
        assert kind == "msg" and typ[0].isupper(), topic.type
    assert joint_names(3) == ["joint_1", "joint_2", "joint_3"]
    assert winch_names(2) == ["winch_1", "winch_2"]


def test_readme_shows_the_contract():
    assert contract.markdown_table() in (REPO / "src" / "tentacle_interfaces" / "README.md").read_text()


def test_ros2_run_finds_executables_and_explains_errors():
    ros2 = str(Path(sys.prefix) / "bin" / "ros2")
    ok = subprocess.run([ros2, "run", "tentacle_model", "tentacle-model", "--help"],
                        capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and "usage: tentacle-model" in ok.stdout
    missing = subprocess.run([ros2, "run", "no_such_pkg", "x"], capture_output=True, text=True, timeout=60)
    assert missing.returncode != 0 and "Package 'no_such_pkg' not found" in missing.stderr
    bad = subprocess.run([ros2, "run", "tentacle_model", "nope"], capture_output=True, text=True, timeout=60)
    assert bad.returncode != 0 and "No executable found: 'nope'" in bad.stderr and "tentacle-model" in bad.stderr
    usage = subprocess.run([ros2, "topic", "list"], capture_output=True, text=True, timeout=60,
                           env={**os.environ})
    assert usage.returncode == 2 and "provides only 'run'" in usage.stderr

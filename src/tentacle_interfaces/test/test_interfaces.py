"""The generated interfaces and the topic contract import from the project's Python with no
environment set up, and their .msg definitions are installed where schema readers (the recorder)
find them. (That the TendonDesign message mirrors the model's fields is tentacle_model's test:
this package must not depend on the model.)"""
import subprocess
import sys
from pathlib import Path

SHARE = Path(sys.prefix) / "share" / "tentacle_interfaces"


def test_imports_with_an_empty_environment():
    code = ("from tentacle_interfaces.msg import TendonDesign, Episode; "
            "from tentacle_interfaces.srv import SetDesign; "
            "print(Episode.EVENT_END, Episode.OUTCOME_ABORTED, SetDesign.Request().design.num_joints)")
    done = subprocess.run(["env", "-i", str(Path(sys.prefix) / "bin" / "python"), "-c", code],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["1", "3", "0"]


def test_definitions_are_installed_for_schema_readers():
    for rel in ("msg/TendonDesign.msg", "msg/Episode.msg", "srv/SetDesign.srv"):
        assert (SHARE / rel).is_file(), rel
    design = (SHARE / "msg" / "TendonDesign.msg").read_text()
    for field in ("float64[] flexion_radii", "float64[] joint_limits", "float64[] winch_limits",
                  "uint32 num_winches", "uint32 num_joints", "string digest"):
        assert field in design, field
    assert "geometry_msgs/Point goal" in (SHARE / "msg" / "Episode.msg").read_text()


def test_contract_installs_with_the_messages_and_imports_no_ros():
    # Installed next to the generated messages (CMakeLists.txt); importing it loads no rclpy.
    code = ("import sys; from tentacle_interfaces import contract; "
            "print(contract.TOPICS['design'].type, contract.TOPICS['design'].qos.latched, "
            "'rclpy' in sys.modules, contract.qos_profile('design').depth)")
    done = subprocess.run(["env", "-i", str(Path(sys.prefix) / "bin" / "python"), "-c", code],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["tentacle_interfaces/msg/TendonDesign", "True", "False", "1"]


def test_episode_constants():
    from tentacle_interfaces.msg import Episode

    assert (Episode.EVENT_START, Episode.EVENT_END) == (0, 1)
    assert len({Episode.OUTCOME_NONE, Episode.OUTCOME_REACHED, Episode.OUTCOME_TIMEOUT,
                Episode.OUTCOME_ABORTED}) == 4
    e = Episode(id=7, event=Episode.EVENT_END, closed_loop=True, policy_id="p", final_distance=0.01)
    assert e.goal.x == 0.0 and e.stamp.sec == 0


def test_the_contract_spells_the_episode_constants_of_the_message():
    # The pure code (policy runtime, bag analysis, reports) uses the contract's copy-free words;
    # they must be the generated message's, every OUTCOME_*/EVENT_* constant of it and no other.
    from tentacle_interfaces.msg import Episode

    from tentacle_interfaces import contract

    generated = {n: getattr(Episode, n) for n in dir(Episode) if n.startswith(("OUTCOME_", "EVENT_"))}
    assert generated == {n: getattr(contract, n) for n in generated}
    assert {n for n in vars(contract) if n.startswith(("OUTCOME_", "EVENT_"))} - set(generated) == \
        {"OUTCOME_NAMES", "OUTCOME_VALUES"}
    assert sorted(contract.OUTCOME_NAMES) == sorted(v for n, v in generated.items() if n.startswith("OUTCOME_"))
    assert all(contract.OUTCOME_NAMES[getattr(Episode, "OUTCOME_" + name.upper())] == name
               for name in contract.OUTCOME_NAMES.values())
    assert contract.OUTCOME_VALUES == {name: value for value, name in contract.OUTCOME_NAMES.items()}

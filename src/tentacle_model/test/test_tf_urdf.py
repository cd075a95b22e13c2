"""The chain's frames (pure, against forward kinematics), its URDF (parsed and checked
against the design, and a tampered one refused) and ``tentacle-model urdf``. The sim node
publishing them over DDS is tested in tentacle_sim (test_sim_tf.py)."""
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from tentacle_model import forward_kinematics
from tentacle_model.frames import BASE_FRAME, TIP_FRAME, chain_frames, chain_transforms, inverse_transform
from tentacle_model.names import joint_names
from tentacle_model.sampling import random_design
from tentacle_model.urdf import UrdfError, check_urdf, design_urdf, joint_effort

REPO = Path(__file__).resolve().parents[3]
DESIGN = REPO / "config" / "designs" / "paper_initial.yaml"
EXACT = 1e-9


def matrix(translation, quaternion) -> np.ndarray:
    """(..., 4, 4) homogeneous transforms from translations (..., 3) and unit quaternions
    (..., 4) as (x, y, z, w): the general formula, nothing planar assumed."""
    x, y, z, w = np.moveaxis(np.asarray(quaternion), -1, 0)
    r = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], -2)
    out = np.zeros((*r.shape[:-2], 4, 4))
    out[..., :3, :3], out[..., :3, 3], out[..., 3, 3] = r, translation, 1.0
    return out


def poses_in_base(translations, quaternions) -> np.ndarray:
    """(..., N + 1, 4, 4) pose of each child frame in base, by chaining parent -> child."""
    steps = matrix(translations, quaternions)
    out = steps.copy()
    for k in range(1, steps.shape[-3]):
        out[..., k, :, :] = out[..., k - 1, :, :] @ steps[..., k, :, :]
    return out


# --- frames (pure) --------------------------------------------------------------------------
def test_the_tree_is_one_chain_from_base_to_tip():
    parents, children = chain_frames(3)
    assert parents == ["base", "link_1", "link_2", "link_3"]
    assert children == ["link_1", "link_2", "link_3", "tip"]
    assert BASE_FRAME == "base" and TIP_FRAME == "tip"


def test_composed_transforms_are_forward_kinematics_in_any_batch_shape():
    rng = np.random.default_rng(0)
    theta = rng.uniform(-2, 2, (5, 2, 4))
    lengths = rng.uniform(0.05, 0.2, (2, 4))  # broadcast over the first axis
    translations, quaternions = chain_transforms(theta, lengths)
    assert translations.shape == (5, 2, 5, 3) and quaternions.shape == (5, 2, 5, 4)
    assert np.allclose(np.linalg.norm(quaternions, axis=-1), 1.0)
    poses = poses_in_base(translations, quaternions)
    points = forward_kinematics(theta, lengths)  # (5, 2, 5, 2): joints 1..N, then the tip
    assert np.allclose(poses[..., :2, 3], points, atol=EXACT, rtol=0)
    assert np.allclose(poses[..., 2, 3], 0.0) and np.allclose(poses[..., 2, 2], 1.0)  # in the plane, z up
    # x of link_j points along link j, to joint j + 1 (the tip for j = N)
    along = np.diff(points, axis=-2) / lengths[..., None]
    assert np.allclose(poses[..., :-1, :2, 0], along, atol=EXACT, rtol=0)
    assert np.allclose(poses[..., -1, :3, :3], poses[..., -2, :3, :3])  # the tip turns with link N


def test_mismatched_lengths_are_refused_naming_the_field():
    with pytest.raises(ValueError, match="link_lengths: last axis must match joint_angles"):
        chain_transforms(np.zeros(3), np.ones(2))


def test_inverse_transform_gives_the_camera_in_base():
    from scipy.spatial.transform import Rotation

    base_in_camera = np.eye(4)
    base_in_camera[:3, :3] = Rotation.from_euler("xyz", [3.1, 0.02, -1.6]).as_matrix()
    base_in_camera[:3, 3] = [0.01, -0.17, 0.6]
    t, q = inverse_transform(base_in_camera)
    assert q[3] >= 0 and np.isclose(np.linalg.norm(q), 1.0)
    assert np.allclose(matrix(t, q) @ base_in_camera, np.eye(4), atol=1e-12)
    with pytest.raises(ValueError, match="matrix: must be a 4x4"):
        inverse_transform(np.eye(3))


# --- URDF -----------------------------------------------------------------------------------
def joint_chain(urdf: str) -> dict:
    """{joint name: (type, parent, child, origin xyz, axis xyz, (lower, upper))} as parsed."""
    out = {}
    for joint in ET.fromstring(urdf).findall("joint"):
        axis, limit = joint.find("axis"), joint.find("limit")
        out[joint.get("name")] = (
            joint.get("type"), joint.find("parent").get("link"), joint.find("child").get("link"),
            [float(v) for v in joint.find("origin").get("xyz").split()],
            None if axis is None else [float(v) for v in axis.get("xyz").split()],
            None if limit is None else (float(limit.get("lower")), float(limit.get("upper"))))
    return out


@pytest.mark.parametrize("which", ["paper", "random"])
def test_urdf_joint_chain_is_the_design(paper_design, which):
    design = paper_design if which == "paper" else random_design(np.random.default_rng(4), 2, 5)
    n, lengths = design.num_joints, design.link_lengths
    urdf = design_urdf(design)
    robot = ET.fromstring(urdf)
    assert robot.tag == "robot"
    assert [link.get("name") for link in robot.findall("link")] == \
        ["base"] + [f"link_{j + 1}" for j in range(n)] + ["tip"]
    chain = joint_chain(urdf)
    assert list(chain) == joint_names(n) + ["tip_joint"]  # the names joint_states carries
    for j, name in enumerate(joint_names(n)):
        kind, parent, child, origin, axis, limits = chain[name]
        assert (kind, parent, child) == ("revolute", "base" if j == 0 else f"link_{j}", f"link_{j + 1}")
        assert origin == [float(lengths[j - 1]) if j else 0.0, 0.0, 0.0]
        assert axis == [0.0, 0.0, 1.0]
        assert limits == tuple(design.joint_limits[j].tolist())
    assert chain["tip_joint"] == ("fixed", f"link_{n}", "tip", [float(lengths[-1]), 0.0, 0.0], None, None)
    efforts = [float(e.get("effort")) for e in robot.iter("limit")]
    assert np.allclose(efforts, joint_effort(design)) and all(e > 0 for e in efforts)
    check_urdf(urdf, design)


def test_paper_design_joint_effort_is_the_elastic_torque_at_the_stops(paper_design):
    # k R^e |R^e θ + l_pre| at θ = ±π/2, l_pre = 0: 300 · 0.015 · 0.015 · π/2 N m
    assert np.allclose(joint_effort(paper_design), 300 * 0.015 * 0.015 * np.pi / 2)


def tampered(urdf: str, joint: str, tag: str, attribute: str, value: str) -> str:
    robot = ET.fromstring(urdf)
    element = robot.find(f"joint[@name='{joint}']")
    element = element if tag == "" else element.find(tag)
    element.set(attribute, value)
    return ET.tostring(robot, encoding="unicode")


@pytest.mark.parametrize("joint, tag, attribute, value, message", [
    ("joint_2", "limit", "upper", "1.5", r"joint joint_2: limit upper \(rad\): must be \[1.5707"),
    ("joint_1", "limit", "lower", "-1.0", r"joint joint_1: limit lower"),
    ("joint_3", "origin", "xyz", "0.13 0 0", r"joint joint_3: origin xyz \(m\): must be \[0.12, 0.0, 0.0\]"),
    ("joint_2", "origin", "rpy", "0 0 0.1", r"joint joint_2: origin rpy"),
    ("joint_2", "axis", "xyz", "0 0 -1", r"joint joint_2: axis"),
    ("joint_3", "parent", "link", "link_1", r"joint joint_3: parent link must be 'link_2', got 'link_1'"),
    ("tip_joint", "origin", "xyz", "0.1 0 0", r"joint tip_joint: origin xyz"),
    ("joint_1", "", "type", "continuous", r"joint joint_1: type must be revolute"),
    ("joint_2", "", "name", "elbow", r"joints: must be \['joint_1', 'joint_2', 'joint_3', 'tip_joint'\]"),
    ("joint_1", "limit", "upper", "wide", r"joint joint_1 limit: upper must be 1 number"),
])
def test_a_urdf_that_disagrees_with_the_design_fails_the_check(paper_design, joint, tag, attribute, value,
                                                               message):
    bad = tampered(design_urdf(paper_design), joint, tag, attribute, value)
    with pytest.raises(UrdfError, match=message):
        check_urdf(bad, paper_design)


def test_the_urdf_of_another_design_fails_the_check(paper_design):
    longer = paper_design.with_changes(link_lengths=[0.12, 0.15, 0.12])
    with pytest.raises(UrdfError, match=r"joint joint_3: origin xyz \(m\): must be \[0.15"):
        check_urdf(design_urdf(paper_design), longer)
    with pytest.raises(UrdfError, match="links: must be"):
        check_urdf(design_urdf(paper_design), random_design(np.random.default_rng(1), 2, 4))
    with pytest.raises(UrdfError, match="urdf: not well-formed XML"):
        check_urdf("<robot>", paper_design)


def cli(*args):
    exe = Path(sys.prefix) / "bin" / "tentacle-model"  # the installed console script
    return subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True, timeout=60, cwd=REPO)


def test_cli_writes_the_urdf_to_a_file_or_stdout(tmp_path, paper_design):
    out = tmp_path / "models" / "paper.urdf"
    done = cli("urdf", DESIGN, "--out", out)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == str(out) and out.read_text() == design_urdf(paper_design)
    done = cli("urdf", DESIGN)
    assert done.returncode == 0 and done.stdout == design_urdf(paper_design)


def test_cli_refuses_a_bad_design_in_one_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(DESIGN.read_text().replace("link_lengths: [0.12, 0.12, 0.12]", "link_lengths: [0.12, -0.1, 0.12]"))
    done = cli("urdf", bad, "--out", tmp_path / "x.urdf")
    assert done.returncode == 2 and not (tmp_path / "x.urdf").exists()
    assert done.stderr.count("\n") == 1 and "link_lengths: every value must be > 0" in done.stderr

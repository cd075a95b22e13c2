"""Detection and joint estimation on rendered frames against the known joint angles."""
import dataclasses

import numpy as np
import pytest

from tentacle_model import end_effector
from tentacle_vision.estimator import IMPLAUSIBLE, MISSING, JointEstimator
from tentacle_vision.layout import TagCalibration
from tentacle_sim.renderer import Occluder


@pytest.fixture
def estimator(scene, layout, design, config_dir):
    """The estimator with the shipped calibration (measured on the default scene)."""
    return JointEstimator(scene.camera, layout, TagCalibration.from_yaml(config_dir / "tag_calibration.yaml"),
                          design.link_lengths, design.joint_limits)


def test_angles_over_the_joint_range(renderer, estimator, design, visible_configurations):
    configs = visible_configurations(renderer, 40, seed=11)
    assert np.all(np.abs(configs).max(0) > 1.3)  # the sample reaches close to the ±π/2 stops
    errors, ee_errors = [], []
    for k, theta in enumerate(configs):
        estimator.reset()
        est = estimator.estimate(renderer.render(theta, seed=k))
        assert est.ok, f"frame {k} at {theta}: {est.reason}"
        errors.append(np.abs(est.joint_angles - theta))
        ee_errors.append(np.linalg.norm(est.end_effector - end_effector(theta, design.link_lengths)))
    errors = np.concatenate(errors)
    assert np.median(errors) < 0.005, np.median(errors)
    assert np.percentile(errors, 95) < 0.02
    assert errors.max() < 0.04
    assert np.median(ee_errors) < 0.002 and max(ee_errors) < 0.006


def test_unwrapping_is_continuous_past_pi(renderer, scene, layout, design, config_dir):
    """Synthetic (exactly projected) corners: joint 3 sweeps through ±π, which a wrapped
    angle would jump across; limits widened so the sweep is allowed."""
    cal = TagCalibration.from_yaml(config_dir / "tag_calibration.yaml")
    est = JointEstimator(scene.camera, layout, cal, design.link_lengths, [[-4.0, 4.0]] * 3)
    got = []
    for q in np.linspace(2.9, 3.5, 13):
        theta = np.array([0.2, 0.1, q])
        out = est.estimate_from_corners(renderer.tag_corner_pixels(theta))
        assert out.ok, out.reason
        got.append(out.joint_angles[2])
    assert np.allclose(got, np.linspace(2.9, 3.5, 13), atol=0.003)


@pytest.mark.parametrize("hidden", [0, 1, 2, 3])
def test_missing_tag_gives_no_angles(renderer, estimator, hidden):
    est = estimator.estimate(renderer.render([0.3, -0.2, 0.4], seed=3, hidden_tags=(hidden,)))
    assert not est.ok and est.failure == MISSING and est.joint_angles is None
    assert f"tag {hidden} " in est.reason


def test_occluded_tags_never_give_a_wrong_angle(renderer, estimator, scene):
    """Blobs over parts of a tag (a corner, a side, the middle, all of it): the frame is
    either rejected or right; fully covered tags are reported missing."""
    rng = np.random.default_rng(5)
    theta = np.array([0.4, -0.5, 0.6])
    poses = scene.tag_poses(theta)
    outcomes = {"ok": 0, MISSING: 0, IMPLAUSIBLE: 0}
    for k in range(24):
        tag_id = int(rng.integers(0, 4))
        pose = poses[tag_id]
        offset = rng.uniform(-0.02, 0.02, 2)
        radius = rng.uniform(0.004, 0.02)
        occ = Occluder(centre=(pose[0] + offset[0], pose[1] + offset[1]), axes=(radius, radius * 1.5),
                       angle=float(rng.uniform(0, np.pi)), grey=float(rng.choice([30, 220])))
        estimator.reset()
        est = estimator.estimate(renderer.render(theta, seed=k, occluders=[occ]))
        if est.ok:
            assert np.abs(est.joint_angles - theta).max() < 0.02, (occ, est.joint_angles)
            outcomes["ok"] += 1
        else:
            outcomes[est.failure] += 1
    assert outcomes[MISSING] > 0  # the test did cover tags
    full = Occluder(centre=tuple(poses[2][:2]), axes=(0.03, 0.03))
    assert estimator.estimate(renderer.render(theta, occluders=[full])).failure == MISSING


def test_tag_lifted_off_the_table_is_rejected(renderer, estimator):
    est = estimator.estimate(renderer.render([0.2, 0.3, -0.2], seed=1, tag_tilts={2: 0.8}))
    assert not est.ok and est.failure == IMPLAUSIBLE and "tag 2" in est.reason


def test_tag_on_the_wrong_link_is_rejected(renderer, scene, layout, design, config_dir):
    """A tag map that swaps links 2 and 3: every tag is seen and flat, but the chain does
    not join up."""
    swapped = dataclasses.replace(layout, link_tag_ids=(1, 3, 2))
    est = JointEstimator(scene.camera, swapped, TagCalibration.from_yaml(config_dir / "tag_calibration.yaml"),
                         design.link_lengths, design.joint_limits)
    out = est.estimate(renderer.render([0.1, 0.2, 0.3], seed=2))
    assert not out.ok and out.failure == IMPLAUSIBLE and "mm from where link" in out.reason


def test_angle_beyond_the_limits_is_rejected(renderer, scene, layout, design, config_dir):
    est = JointEstimator(scene.camera, layout, TagCalibration.from_yaml(config_dir / "tag_calibration.yaml"),
                         design.link_lengths, [[-0.5, 0.5]] * 3)
    out = est.estimate(renderer.render([0.1, 0.9, 0.0], seed=2))
    assert not out.ok and out.failure == IMPLAUSIBLE and "joint_2" in out.reason


def test_wrong_tag_size_is_rejected(renderer, scene, layout, design, config_dir):
    """Tags printed at another size than configured do not fit the table plane."""
    wrong = dataclasses.replace(layout, tag_size=0.025)
    est = JointEstimator(scene.camera, wrong, TagCalibration.from_yaml(config_dir / "tag_calibration.yaml"),
                         design.link_lengths, design.joint_limits)
    out = est.estimate(renderer.render([0.1, 0.2, 0.3], seed=2))
    assert not out.ok and out.failure == IMPLAUSIBLE and "apparent size" in out.reason


def test_duplicate_tag_is_never_used(renderer, estimator):
    corners = renderer.tag_corner_pixels([0.0, 0.1, 0.2])
    out = estimator.estimate_from_corners(corners, duplicates={2})
    assert not out.ok and "more than once" in out.reason


def test_renderer_is_deterministic_and_seeded(renderer):
    a = renderer.render([0.1, 0.2, 0.3], seed=4)
    assert np.array_equal(a, renderer.render([0.1, 0.2, 0.3], seed=4))
    assert not np.array_equal(a, renderer.render([0.1, 0.2, 0.3], seed=5))
    assert a.shape == (480, 640, 3) and a.dtype == np.uint8


def test_a_non_finite_estimate_is_rejected_and_keeps_the_unwrapping(renderer, scene, layout, design, config_dir):
    """NaN or inf passes every comparison; the estimator refuses it before it reaches a topic or
    its unwrapping history (here an end-effector offset so large that the tip overflows)."""
    cal = TagCalibration.from_yaml(config_dir / "tag_calibration.yaml")
    huge = dataclasses.replace(cal, end_effector_in_tag=np.array([1.7e308, 1.7e308]))
    est = JointEstimator(scene.camera, layout, huge, design.link_lengths, design.joint_limits)
    with np.errstate(over="ignore"):
        out = est.estimate_from_corners(renderer.tag_corner_pixels(np.array([0.3, 0.3, 0.3])))
    assert not out.ok and out.failure == IMPLAUSIBLE and out.reason == "joint angles or end effector not finite"
    assert out.joint_angles is None and out.end_effector is None and est.previous is None

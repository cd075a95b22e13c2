"""tentacle-codesign finetune: a shipped policy re-tuned on an identified build, exported, loadable."""
from pathlib import Path

import numpy as np
import pytest
import torch
from tentacle_codesign.cli import main
from tentacle_codesign.finetune import build_noise
from tentacle_model import TendonDesign, end_effector, solve
from tentacle_policy.artifact import PolicyArtifact

REPO = Path(__file__).resolve().parents[3]


def _identified(tmp_path) -> Path:
    """A build of e2_stage1_rig's design, written as identify writes it (meta with uncertainties)."""
    d = TendonDesign.from_yaml(REPO / "config" / "designs" / "e2_stage1_rig.yaml")
    build = d.with_changes(flexion_radii=d.flexion_radii + 1e-4 * np.array([[1, -1, 0.5], [-0.5, 1, -1]]),
                           pre_elongation=np.array([0.0, 1.5e-4, 0.0]))
    path = tmp_path / "identified.yaml"
    build.to_yaml(path, meta={"name": "identified", "uncertainty_si": {"R^F[1,1]": 2e-6, "R^F[2,3]": 5e-6,
                                                                        "L[2]": 4e-5, "l_pre[2]": 1e-5,
                                                                        "δ[1]": 1e-3}})
    return path


def test_build_noise_is_the_scaled_largest_uncertainty_per_group(tmp_path):
    noise = build_noise(_identified(tmp_path), 3.0)  # δ (rad) is the camera's: no build noise
    assert noise.keys() == {"radius_error", "length_error", "pre_elongation_error"}
    assert np.allclose([noise["radius_error"], noise["length_error"], noise["pre_elongation_error"]],
                       [1.5e-5, 1.2e-4, 3e-5], rtol=1e-12)


def test_a_forced_identification_with_unidentified_parameters_is_refused(tmp_path, capsys):
    d = TendonDesign.from_yaml(_identified(tmp_path))
    forced = tmp_path / "forced.yaml"
    d.to_yaml(forced, meta={"name": "identified", "uncertainty_si": {"L[2]": 4e-5},
                            "unidentified": ["R^F[2,1]", "l_pre[1]"], "forced_past": ["rank"]})
    with pytest.raises(ValueError, match=r"meta.unidentified: R\^F\[2,1\], l_pre\[1\] were not identified"):
        build_noise(forced, 3.0)
    code = main(["finetune", "--policy", str(REPO / "config" / "policies" / "e2_stage1_rig"), "--design",
                 str(forced), "--run-dir", str(tmp_path / "run"), "--name", "ft", "--budget", "2000"])
    assert code == 2 and "were not identified" in capsys.readouterr().err
    assert not (tmp_path / "run" / "config").exists()


def test_finetune_exports_a_policy_for_the_identified_build_no_worse_than_the_original(tmp_path):
    torch.set_num_threads(1)
    identified = _identified(tmp_path)
    code = main(["finetune", "--policy", str(REPO / "config" / "policies" / "e2_stage1_rig"), "--design",
                 str(identified), "--run-dir", str(tmp_path / "run"), "--name", "ft", "--budget", "20000",
                 "--refine-steps", "20"])
    assert code == 0
    tuned = PolicyArtifact.load(tmp_path / "run" / "config" / "policies" / "ft")  # the policy node's loader
    build = TendonDesign.from_yaml(identified)
    assert tuned.design.digest() == build.digest()
    original = PolicyArtifact.load("e2_stage1_rig")

    def open_loop_on_build(a):
        q = solve(build, a.checked(a.rollout_model()["commands"][-1])).joint_angles
        return float(np.linalg.norm(end_effector(q, build.link_lengths) - a.goal))
    assert open_loop_on_build(tuned) <= open_loop_on_build(original) + 1e-4
    assert tuned.policy_id != original.policy_id

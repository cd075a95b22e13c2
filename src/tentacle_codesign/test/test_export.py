"""export: design file, TorchScript policy that runs without this package, metadata, fabrication sheet."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from tentacle_model import TendonDesign
from tentacle_codesign.cli import main
from tentacle_codesign.training import Run, RunConfig, load_policy

REPO = Path(__file__).resolve().parents[3]
EXE = str(REPO / ".venv" / "bin" / "tentacle-codesign")

# Runs the exported file with torch alone: importing either project package fails loudly.
LOADER = r"""
import importlib.abc, json, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in ('tentacle_codesign', 'tentacle_model'):
            raise ImportError('blocked: ' + name)
sys.meta_path.insert(0, Block())
import numpy as np, torch
policy = torch.jit.load(sys.argv[1])
obs = torch.from_numpy(np.load(sys.argv[2]))
print(json.dumps(policy(obs).tolist()))
"""


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("export")
    base = TendonDesign.from_yaml(REPO / "config" / "designs" / "paper_initial.yaml").with_changes(
        pre_elongation=[0.004, 0.0012, 0.0], flexion_radii=[[0.005, 0.0065, 0.005], [0.005, 0.01, 0.02]])
    base.to_yaml(tmp / "base.yaml")
    cfg = RunConfig.from_dict({"method": "fixed", "design": str(tmp / "base.yaml"), "seed": 3, "budget_steps": 480,
                               "num_envs": 16, "task": {"paper_goal": [0.13, 0.3], "horizon": 10},
                               "ppo": {"num_steps": 10, "num_minibatches": 2, "update_epochs": 2}})
    Run(cfg, tmp / "run", log=lambda s: None).train()
    return tmp, base


def test_export_writes_a_policy_that_runs_without_the_package(finished_run):
    tmp, base = finished_run
    proc = subprocess.run([EXE, "export", str(tmp / "run"), "--name", "e2_test", "--pitch", "0.8",
                           "--root", str(tmp)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    design = TendonDesign.from_yaml(tmp / "config/designs/e2_test.yaml")
    assert design == base
    agent, task, _ = load_policy(tmp / "run/policy.pt")
    obs = torch.randn(64, 7, dtype=torch.float64) * 0.3 + torch.tensor([0.2, 0.2, 0.2, 1.0, 1.0, 0.3, 0.1])
    np.save(tmp / "obs.npy", obs.numpy())
    run = subprocess.run([sys.executable, "-c", LOADER, str(tmp / "config/policies/e2_test/policy.pt"),
                          str(tmp / "obs.npy")], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    exported = np.array(json.loads(run.stdout))
    with torch.no_grad():
        expected = agent(obs).numpy()
    assert np.abs(expected).max() > 0   # a real, non-trivial policy
    np.testing.assert_allclose(exported, expected, atol=1e-6)

    meta = json.loads((tmp / "config/policies/e2_test/policy.json").read_text())
    assert meta["format"] == "tentacle_codesign.policy/2"
    assert meta["design"]["file"] == "config/designs/e2_test.yaml" and meta["design"]["digest"] == base.digest()
    assert TendonDesign.from_dict(meta["design"]["fields"]) == base   # the design travels inline
    assert "sort_keys=True" in meta["design"]["digest_algorithm"]
    assert meta["start_state"]["winch_angles_rad"] == [0.0, 0.0] and meta["frame"]["name"] == "base"
    assert meta["distance"]["horizon"] == task.horizon and meta["evaluation_goals_m"] is None
    stall = (base.flexion_radii @ base.joint_limits[:, 1]) / base.winch_radii
    np.testing.assert_allclose(meta["stall"]["stall_angles_rad"], stall)
    assert [p["name"] for p in meta["observation"]] == ["joint_angles", "winch_angles", "end_effector"]
    assert sum(p["size"] for p in meta["observation"]) == meta["input"]["shape"][1] == 7
    assert meta["action"]["mode"] == "increment" and meta["action"]["range"] == [-1.0, 1.0]
    assert meta["action"]["max_step_rad"] == task.max_step
    np.testing.assert_allclose(meta["action"]["winch_limits_rad"], base.winch_limits)
    np.testing.assert_allclose(meta["normalisation"]["mean"], agent.obs_mean.numpy(), rtol=1e-6)
    assert meta["goal_base_frame_m"] == [0.3, 0.13] and meta["goal_region_base_frame_m"] is None
    assert meta["training"]["seed"] == 3 and meta["training"]["config"]["method"] == "fixed"

    sheet = (tmp / "config/designs/e2_test_fabrication.md").read_text()
    assert "| winch 1 | 5.00 | 6.50 | 5.00 |" in sheet and "| winch 2 | 5.00 | 10.00 | 20.00 |" in sheet
    assert "| link 2 length L | 120.00 |" in sheet
    assert "| joint 1 | 4.00 | 5.00 |" in sheet and "| joint 2 | 1.20 | 1.50 |" in sheet   # l_pre / 0.8 mm
    assert base.digest() in sheet
    # what a build error costs at the goal: the sheet's figures are tolerance_evaluation's
    from tentacle_codesign.training import tolerance_evaluation
    tol = tolerance_evaluation(agent, base, task)
    assert "## Build tolerance" in sheet and f"median {tol['median_mm']:.2f} mm away" in sheet
    assert f"95th percentile {tol['p95_mm']:.2f} mm" in sheet


def test_export_refuses_bad_input(finished_run, capsys):
    tmp, _ = finished_run
    args = ["export", str(tmp / "run"), "--root", str(tmp)]
    assert main(args + ["--name", "again"]) == 0
    assert "lead-screw turns" not in (tmp / "config/designs/again_fabrication.md").read_text()   # no pitch
    capsys.readouterr()
    for extra, word in ((["--name", "again"], "--force"), (["--name", "x", "--pitch", "-1"], "--pitch"),
                        (["--name", "../evil"], "--name"), (["--name", "y", "--pitch", "nan"], "--pitch")):
        assert main(args + extra) == 2
        err = capsys.readouterr().err
        assert word in err and err.count("\n") == 1, err
    assert main(["export", str(tmp), "--name", "y", "--root", str(tmp)]) == 2
    assert "finished run" in capsys.readouterr().err
    assert main(args + ["--name", "again", "--force"]) == 0


def test_a_morph_run_exports_an_artifact_the_policy_node_loads_with_its_training_distributions(tmp_path):
    from tentacle_policy.artifact import PolicyArtifact

    base = REPO / "config" / "designs" / "paper_initial.yaml"
    cfg = RunConfig.from_dict({"method": "morph", "design": str(base), "seed": 0, "budget_steps": 320, "num_envs": 16,
                               "task": {"paper_goal": [0.13, 0.3], "horizon": 10, "radius_error": 1e-4,
                                        "joint_noise": 1e-3, "servo_error": 0.01},
                               "morph": {"extract_every": 1, "pretrain_steps": 20},
                               "ppo": {"num_steps": 10, "num_minibatches": 2, "update_epochs": 1, "hidden": [16, 16]}})
    Run(cfg, tmp_path / "run", log=lambda s: None).train()
    assert main(["export", str(tmp_path / "run"), "--name", "e1_goal1_morph", "--root", str(tmp_path)]) == 0
    artifact = PolicyArtifact.load(tmp_path / "config" / "policies" / "e1_goal1_morph")   # the node's loader
    meta = json.loads((tmp_path / "config" / "policies" / "e1_goal1_morph" / "policy.json").read_text())
    assert meta["training"]["method"] == "morph"
    dist = meta["training_distributions"]
    assert dist["builds"]["radius_error_m"] == 1e-4 and dist["sensing"]["joint_noise_rad"] == 1e-3
    assert dist["sensing"]["servo_error_rad"] == 0.01 and dist["policy_refinement"] is None
    command = artifact.act(np.array([0.1, 0.1, 0.1, 0.5, 0.5, 0.3, 0.05]))   # the node's path to a motor
    assert command.shape == (2,) and np.all(np.isfinite(command))

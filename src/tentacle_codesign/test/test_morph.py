"""MORPH: the proxy fits the hardware map, CMA-ES extraction recovers a known design, the
proxy loop is what the policy trains in, and a morph run is evaluated on the true model."""
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from tentacle_model import TendonDesign, end_effector, solve
from tentacle_codesign import DesignSpace, ReachConfig, design_tensors, paper_goal_to_base
from tentacle_codesign.morph import (MorphConfig, Morph, Proxy, extract_design, fit_proxy, hardware_map)
from tentacle_codesign.ppo import PPOConfig
from tentacle_codesign.training import Run, RunConfig, evaluate, load_policy

REPO = Path(__file__).resolve().parents[3]
PAPER_DESIGN = REPO / "config" / "designs" / "paper_initial.yaml"
EXE = str(REPO / ".venv" / "bin" / "tentacle-codesign")


def test_hardware_map_is_the_exact_model(paper_design):
    wa = torch.tensor([[0.0, 0.0], [2.0, 1.0], [-1.0, 3.0]], dtype=torch.float64)
    q = hardware_map(design_tensors(paper_design), wa, 0.1).numpy()
    eq = solve(paper_design, wa.numpy())
    np.testing.assert_allclose(q[:, :3], eq.joint_angles, atol=1e-12)
    np.testing.assert_allclose(q[:, 3:] * 0.1, end_effector(eq.joint_angles, paper_design.link_lengths), atol=1e-12)


def test_extraction_recovers_the_design_a_proxy_was_trained_on(paper_design):
    truth = paper_design.with_changes(flexion_radii=[[0.008, 0.006, 0.004], [0.004, 0.012, 0.016]],
                                      link_lengths=[0.10, 0.14, 0.12])
    space = DesignSpace(paper_design, free=["flexion_radii", "link_lengths"])   # starts at the paper design
    cfg = MorphConfig(pretrain_steps=1200, popsize=12, cma_iterations=60, cma_sigma=0.2)
    torch.manual_seed(0)
    t = design_tensors(truth)
    proxy = Proxy(t["joint_limits"], t["winch_limits"])
    fit_proxy(proxy, t, cfg, torch.Generator().manual_seed(1))
    gen = torch.Generator().manual_seed(2)
    wa = (torch.rand(256, 2, generator=gen, dtype=torch.float64) * 2 - 1) * 2 * np.pi
    out = extract_design(proxy, space, torch.zeros(256, 3, dtype=torch.float64), wa, space.to_unit(), cfg, seed=0)
    assert out["loss"] < 0.5 * out["loss_start"]
    found = space.decode_unit(out["x"])
    r_err = np.abs(found.flexion_radii - truth.flexion_radii)
    l_err = np.abs(found.link_lengths - truth.link_lengths)
    assert r_err.max() < 0.002, found.flexion_radii            # start was up to 6 mm off
    assert r_err.mean() < 0.4 * np.abs(paper_design.flexion_radii - truth.flexion_radii).mean()
    assert l_err.max() < 0.006, found.link_lengths              # start was 20 mm off
    np.testing.assert_array_equal(found.pre_elongation, paper_design.pre_elongation)   # not free


def test_the_policy_trains_in_the_proxy_loop(paper_design):
    """The proxy env's transition is h's sample; the constraint targets are q_φ̂ at the inputs visited."""
    task = ReachConfig(goal=paper_goal_to_base(0.13, 0.3), horizon=5, max_step=0.3)
    space = DesignSpace(paper_design, free=["flexion_radii"])
    morph = Morph(space, task, MorphConfig(), PPOConfig(hidden=(16, 16)), num_envs=4, seed=0)
    env, agent = morph.env, morph.agent
    obs = env.reset(seed=0)
    env.begin_rollout()
    nobs = agent.normalize(obs)
    d = agent.dist(nobs, obs)
    sample = d.sample()
    a, y = sample[:, :2], sample[:, 2:]
    nxt, r, *_ = env.step(agent.env_action(sample))
    cmd = (obs[:, 3:5] + 0.3 * a.clamp(-1, 1).double()).clamp(-2 * np.pi, 2 * np.pi)
    np.testing.assert_allclose(nxt[:, 3:5].numpy(), cmd.numpy(), atol=1e-12)               # the sampled motor action
    np.testing.assert_allclose(nxt[:, :3].numpy(), y[:, :3].double().numpy(), atol=1e-7)   # h's sample, not the solver
    np.testing.assert_allclose(nxt[:, 5:7].numpy(), 0.1 * y[:, 3:].double().numpy(), atol=1e-7)
    with torch.no_grad():
        mean_y = agent.proxy(obs[:, :3], cmd)
    assert (y - mean_y).abs().max() < 6 * np.exp(MorphConfig().init_log_std)             # y ~ N(h(θ_J, θ_A'), σ_y)
    goal = torch.tensor(task.goal, dtype=torch.float64)
    np.testing.assert_allclose(r.numpy(), -((nxt[:, 5:7] - goal) ** 2).sum(-1).numpy(), atol=1e-12)
    theta, wa, target = env.constraint_data()
    np.testing.assert_allclose(wa.numpy(), cmd.numpy())
    eq = solve(paper_design, cmd.numpy())
    np.testing.assert_allclose(target[:, :3].numpy(), eq.joint_angles, atol=1e-6)
    # the PPO log-probability reaches the proxy's weights (MORPH's task gradient on h) and the policy's
    logp = d.log_prob(sample)
    assert logp.shape == (4, 2 + 5) and d.entropy().shape == (4, 7)
    logp.sum().backward()
    assert agent.proxy.net[0].weight.grad.abs().sum() > 0 and agent.policy.actor_mean[0].weight.grad.abs().sum() > 0


def test_morph_run_is_evaluated_on_the_true_model(tmp_path):
    cfg = {"method": "morph", "design": str(PAPER_DESIGN), "free": ["flexion_radii"], "seed": 0,
           "budget_steps": 1600, "num_envs": 16, "checkpoint_every": 5,
           "task": {"paper_goal": [0.13, 0.3], "horizon": 10, "max_step": 0.4},
           "ppo": {"num_steps": 10, "num_minibatches": 2, "update_epochs": 2, "hidden": [32, 32]},
           "morph": {"extract_every": 2, "pretrain_steps": 200, "popsize": 6, "cma_iterations": 8,
                     "extract_batch": 64, "hidden": [64, 64], "alpha": 5.0}}
    path = tmp_path / "morph.yaml"
    path.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "run"
    proc = subprocess.run([EXE, "train", "--config", str(path), "--run-dir", str(out), "--threads", "1"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "pre-trained" in proc.stdout
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["method"] == "morph" and metrics["updates"] == 10
    assert [e["iteration"] for e in metrics["extractions"]] == [2, 4, 6, 8, 10]
    assert all(e["loss"] <= e["loss_start"] for e in metrics["extractions"])          # elitist
    assert all("proxy_error" in h for h in metrics["history"])
    design = TendonDesign.from_yaml(out / "design.yaml")
    paper = TendonDesign.from_yaml(PAPER_DESIGN)
    np.testing.assert_array_equal(design.link_lengths, paper.link_lengths)
    assert np.all((design.flexion_radii >= 0.002) & (design.flexion_radii <= 0.03))
    # the reported number is the exact model's for the extracted design, not the proxy's
    agent, task, data = load_policy(out / "policy.pt")
    assert data["design_digest"] == design.digest()
    again = evaluate(agent, design, task)
    assert abs(again["mean_final_distance_mm"] - metrics["evaluation"]["mean_final_distance_mm"]) < 1e-9
    tip = np.array(again["tip_path_m"][-1])
    assert abs(np.linalg.norm(tip - np.array(task.goal)) * 1e3 - again["mean_final_distance_mm"]) < 1e-9


def test_morph_stop_and_resume_is_the_same_run(tmp_path):
    cfg = {"method": "morph", "design": str(PAPER_DESIGN), "free": ["flexion_radii"], "seed": 1,
           "budget_steps": 960, "num_envs": 16, "checkpoint_every": 100,
           "task": {"paper_goal": [0.13, 0.3], "horizon": 10, "max_step": 0.4},
           "ppo": {"num_steps": 10, "num_minibatches": 2, "update_epochs": 2, "hidden": [16, 16]},
           "morph": {"extract_every": 2, "pretrain_steps": 50, "popsize": 4, "cma_iterations": 4,
                     "extract_batch": 32, "hidden": [32, 32]}}
    config = RunConfig.from_dict(cfg)
    quiet = lambda s: None  # noqa: E731
    Run(config, tmp_path / "straight", log=quiet).train()
    assert Run(config, tmp_path / "split", log=quiet).train(stop_after=3) == "stopped"   # between two extractions
    torch.manual_seed(99)   # whatever happens in between must not matter
    assert Run(config, tmp_path / "split", log=quiet).train(resume=True) == "done"
    a, b = (load_policy(tmp_path / d / "policy.pt")[0].state_dict() for d in ("straight", "split"))
    for k in a:
        assert torch.equal(a[k], b[k]), k
    da, db = (TendonDesign.from_yaml(tmp_path / d / "design.yaml") for d in ("straight", "split"))
    assert da == db and not np.allclose(da.flexion_radii, TendonDesign.from_yaml(PAPER_DESIGN).flexion_radii)


def test_reused_outcome_is_the_constraint_of_the_same_inputs(paper_design):
    """morph.reuse_outcome: the constraint read from the policy's proxy pass equals a second pass
    on the recorded inputs (value and gradient on h's weights), and it refuses a sensed task."""
    task = ReachConfig(goal=paper_goal_to_base(0.13, 0.3), horizon=3, max_step=0.3)
    space = DesignSpace(paper_design, free=["flexion_radii"])
    losses, grads = [], []
    for reuse in (False, True):
        morph = Morph(space, task, MorphConfig(reuse_outcome=reuse, hidden=(16, 16)), PPOConfig(hidden=(8, 8)),
                      num_envs=6, seed=0)
        env, agent = morph.env, morph.agent
        obs = env.reset(seed=0)
        env.begin_rollout()
        raw, actions = [], []
        for _ in range(4):   # across an auto-reset (horizon 3)
            with torch.no_grad():
                sample = agent.dist(agent.normalize(obs), obs).sample()
            raw.append(obs)
            actions.append(sample)
            obs, *_ = env.step(agent.env_action(sample))
        raw, actions = torch.cat(raw), torch.cat(actions)
        mb = torch.tensor([5, 0, 17, 9, 22, 3])
        d = agent.dist(agent.normalize(raw[mb]), raw[mb])
        d.log_prob(actions[mb])   # as PPO's update does first
        loss, _ = morph.constraint_loss({}, mb, d)
        agent.zero_grad()
        loss.backward()
        losses.append(loss.detach())
        grads.append(agent.proxy.net[0].weight.grad.clone())
    assert losses[0] > 0
    torch.testing.assert_close(losses[1], losses[0], rtol=1e-6, atol=0)
    torch.testing.assert_close(grads[1], grads[0], rtol=1e-5, atol=1e-9)
    config = {"method": "morph", "design": str(PAPER_DESIGN), "budget_steps": 100, "num_envs": 4,
              "task": {"paper_goal": [0.13, 0.3], "joint_noise": 0.001}, "morph": {"reuse_outcome": True}}
    with pytest.raises(ValueError, match="morph.reuse_outcome"):
        Run(RunConfig.from_dict(config), "/nonexistent", log=lambda s: None)

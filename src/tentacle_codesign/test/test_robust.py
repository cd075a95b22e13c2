"""Policies for builds: the floor a design allows, the rig's sensing in the environment, the
build-robust static search and policy refinement, and the evaluation over builds."""
import dataclasses

import numpy as np
import pytest
import torch

from tentacle_codesign.design_space import DesignBounds, DesignSpace, design_tensors
from tentacle_codesign.direct import static_search
from tentacle_codesign.env import ReachConfig, TentacleReachEnv, build_errors, built, rollout, settle
from tentacle_codesign.floor import reach_floor
from tentacle_codesign.ppo import Agent
from tentacle_codesign.robust import AS_BUILT, RIG_SENSING, build_evaluation, refine_policy

FREE = ("flexion_radii", "pre_elongation", "link_lengths")


def _tip(design, winch):
    _, _, ee = settle(design_tensors(design), torch.tensor([winch], dtype=torch.float64))
    return ee[0]


def test_floor_is_zero_at_a_reachable_goal_and_the_gap_to_an_unreachable_one(paper_design):
    reachable = _tip(paper_design, [1.3, 0.4])
    far = torch.tensor([1.0, 0.0], dtype=torch.float64)   # beyond the straight chain's tip
    out = reach_floor(design_tensors(paper_design), torch.stack([reachable, far]))
    assert out["distance_m"][0] < 1e-6
    # the straight chain (θ_A = 0 reaches it) is the closest the tip gets to a point on its axis
    assert out["distance_m"][1] == pytest.approx(1.0 - sum(paper_design.link_lengths), abs=1e-6)
    # the command found reproduces the distance
    assert (_tip(paper_design, out["winch_angles"][0].tolist()) - reachable).norm() < 1e-6
    lim = torch.as_tensor(paper_design.winch_limits)
    assert bool(((out["winch_angles"] >= lim[:, 0]) & (out["winch_angles"] <= lim[:, 1])).all())


def test_floor_takes_a_build_per_goal(paper_design):
    base = design_tensors(paper_design)
    goal = _tip(paper_design, [1.3, 0.4]).expand(6, 2)
    tensors = built(base, build_errors(AS_BUILT, base, 6, torch.Generator().manual_seed(0)))
    d = reach_floor(tensors, goal)["distance_m"]
    assert d.shape == (6,) and bool((d >= 0).all()) and bool(torch.isfinite(d).all())
    with pytest.raises(ValueError, match="goals"):
        reach_floor(base, torch.zeros(3))


def test_sensing_fields_are_checked_and_a_quiet_task_draws_nothing(paper_design):
    with pytest.raises(ValueError, match="obs_lag"):
        ReachConfig(goal=(0.3, 0.0), obs_lag=1.5)
    with pytest.raises(ValueError, match="tip_noise"):
        ReachConfig(goal=(0.3, 0.0), tip_noise=-1e-4)
    quiet = ReachConfig(goal=(0.3, 0.0), horizon=5)
    assert not quiet.noisy and dataclasses.replace(quiet, servo_error=0.01).noisy
    env = TentacleReachEnv(paper_design, quiet, num_envs=4, seed=3)
    env.reset()
    before = env.generator.get_state()
    env.step(torch.zeros(4, 2))
    assert torch.equal(before, env.generator.get_state())   # noise-free runs keep their random streams


def test_the_rig_s_sensing_perturbs_what_the_policy_sees_not_the_state(paper_design):
    task = ReachConfig(goal=(0.3, 0.0), horizon=5, **RIG_SENSING)
    env = TentacleReachEnv(paper_design, task, num_envs=256, seed=0)
    obs = env.reset()
    for _ in range(3):
        obs, *_ = env.step(torch.full((256, 2), 0.5))
    s = env.state
    exact = torch.cat([s["joint_angles"], s["winch_angles"], s["end_effector"]], -1)
    err = obs - exact
    n = paper_design.num_joints
    # joint noise 1 mrad (plus a lag of up to 10 % of a 0.5 rad step), tip noise 0.2 mm per axis
    assert 5e-4 < float(err[:, :n].std()) < 0.05
    assert 1e-4 < float(err[:, n + 2:].std()) < 5e-3
    # the servo ends within ±servo_error of its command: the winches are spread around 3 · 0.25 rad
    spread = s["winch_angles"] - 3 * 0.5 * task.max_step
    assert float(spread.abs().max()) <= 3 * task.servo_error + 1e-9 and float(spread.std()) > 1e-3


def test_a_noisy_rollout_differs_from_the_exact_one_and_stays_differentiable(paper_design):
    task = ReachConfig(goal=(0.3, 0.05), horizon=4, **RIG_SENSING)
    design = {k: v.clone().requires_grad_(k == "pre_elongation") for k, v in design_tensors(paper_design).items()}
    goals = torch.tensor([[0.3, 0.05]] * 8, dtype=torch.float64)
    policy = lambda o: torch.tanh(o[:, -2:] - goals)  # noqa: E731 (a closed loop on the tip)
    exact = rollout(design, task, policy, goals)
    noisy = rollout(design, task, policy, goals, generator=torch.Generator().manual_seed(0))
    assert not torch.allclose(exact["final_distance"], noisy["final_distance"])
    assert torch.allclose(exact["final_distance"], exact["final_distance"][0].expand(8))  # exact: all alike
    noisy["final_distance"].sum().backward()
    assert torch.isfinite(design["pre_elongation"].grad).all()


def test_static_search_over_builds_picks_a_design_its_builds_can_reach(paper_design):
    space = DesignSpace(paper_design, DesignBounds(), FREE)
    goal = np.array([0.30, 0.13])   # E1's first goal, 0.327 m out, near the reach
    fresh = lambda u: built(design_tensors(space.decode(u)), build_errors(  # noqa: E731
        AS_BUILT, design_tensors(space.decode(u)), 200, torch.Generator().manual_seed(9)))
    floors = {}
    for builds in (0, 8):
        u, info = static_search(space, goal, 128, 300, seed=0, builds=builds, tolerances=AS_BUILT)
        assert info["builds"] == builds
        floors[builds] = reach_floor(fresh(u), torch.tensor(goal).expand(200, 2))["distance_m"].numpy() * 1e3
    print({b: (np.median(f), np.percentile(f, 95)) for b, f in floors.items()})
    # the design alone reaches the goal on a fold of its workspace: fresh builds lose it
    assert np.median(floors[0]) > 0.01
    assert np.median(floors[8]) < 0.5 * np.median(floors[0])
    assert np.percentile(floors[8], 95) < 0.5 * np.percentile(floors[0], 95)


def test_refining_over_builds_beats_refining_on_the_exact_design_as_built(paper_design):
    goal = tuple(_tip(paper_design, [1.3, 0.4]).tolist())   # inside the workspace: builds can reach it
    exact_task = ReachConfig(goal=goal, horizon=8, max_step=0.5)
    built_task = dataclasses.replace(exact_task, radius_error=AS_BUILT["flexion_radii"],
                                     length_error=AS_BUILT["link_lengths"],
                                     pre_elongation_error=AS_BUILT["pre_elongation"])
    results = {}
    for name, task in (("exact", exact_task), ("builds", built_task)):
        torch.manual_seed(0)
        agent = Agent(paper_design.num_joints + paper_design.num_winches + 2, 2, (32, 32))
        with torch.no_grad():   # the normaliser PPO would have fitted: the tip's mm must be visible
            agent.obs_mean.copy_(torch.tensor([0.3, 0.3, 0.3, 1.0, 0.5, goal[0], goal[1]]))
            agent.obs_var.copy_(torch.tensor([0.3, 0.3, 0.3, 1.0, 1.0, 0.01, 0.01]) ** 2)
        refine_policy(agent, paper_design, task, steps=150, batch=32, lr=3e-3, seed=0, log=lambda s: None)
        results[name] = build_evaluation(agent, paper_design, exact_task, builds=200, seed=5, floor=False)
    print({k: (v["median_mm"], v["p95_mm"]) for k, v in results.items()})
    assert results["builds"]["median_mm"] < 0.7 * results["exact"]["median_mm"]


def test_the_distance_objective_weighs_every_goal_alike(paper_design):
    """loss="distance" descends the mean final distance (not its square) over a disk of goals much
    of which the design cannot reach, so it ends with the lower mean of the two objectives."""
    from tentacle_codesign.direct import StagesConfig

    c = _tip(paper_design, [1.3, 0.4]).tolist()
    task = ReachConfig(goal_center=tuple(c), goal_radius=0.1, horizon=8, max_step=0.5)
    out = {}
    for loss in ("squared", "distance"):
        torch.manual_seed(3)
        agent = Agent(9, 2, (32, 32))
        with torch.no_grad():   # the normaliser PPO would have fitted
            agent.obs_mean.copy_(torch.tensor([0.3, 0.3, 0.3, 1.0, 0.5, c[0], c[1], c[0], c[1]]))
            agent.obs_var.copy_(torch.tensor([0.3, 0.3, 0.3, 1.0, 1.0, 0.1, 0.1, 0.1, 0.1]) ** 2)
        out[loss] = refine_policy(agent, paper_design, task, steps=100, batch=32, lr=1e-3, seed=0, loss=loss,
                                  log=lambda s: None)
        assert out[loss]["loss"] == loss and out[loss]["mean_after_m"] < 0.2 * out[loss]["mean_before_m"]
    print({k: (v["rms_after_m"], v["mean_after_m"]) for k, v in out.items()})
    assert out["distance"]["mean_before_m"] == out["squared"]["mean_before_m"]   # the same batch and start
    assert out["distance"]["mean_after_m"] < 0.98 * out["squared"]["mean_after_m"]
    with pytest.raises(ValueError, match="loss must be one of"):
        refine_policy(Agent(9, 2, (4,)), paper_design, task, steps=1, loss="huber", log=lambda s: None)
    with pytest.raises(ValueError, match="stages.policy_refine_loss"):
        StagesConfig(policy_refine_loss="l1")


def test_build_evaluation_without_tolerances_is_the_exact_rollout(paper_design):
    torch.manual_seed(1)
    agent = Agent(7, 2, (16,))
    task = ReachConfig(goal=(0.3, 0.05), horizon=5)
    zero = {k: 0.0 for k in AS_BUILT}
    out = build_evaluation(agent, paper_design, task, builds=20, tolerances=zero, seed=0)
    exact = rollout(design_tensors(paper_design), task, lambda o: agent(o).double(),
                    torch.tensor([task.goal], dtype=torch.float64))["final_distance"].item() * 1e3
    # The same maths on two paths: the float32 policy runs on a batch of 20 builds here and of 1
    # there, and BLAS may block the two products differently, so the actions agree to float32
    # round-off (~1e-7 rad at |a| <= 1); through the chain's lever (< 0.4 m) and 5 steps that is
    # < 1e-4 mm. Measured: 1.8e-8 mm on one machine, 0 on another.
    tol_mm = 1e-4
    assert out["median_mm"] == pytest.approx(exact, abs=tol_mm) and out["p95_mm"] == pytest.approx(exact, abs=tol_mm)
    assert out["floor"]["max_mm"] <= out["median_mm"] + tol_mm   # no policy beats the floor
    noisy = build_evaluation(agent, paper_design, task, builds=20, tolerances=zero, sensing=RIG_SENSING, floor=False)
    assert noisy["p95_mm"] > noisy["median_mm"] - 1e-12 and noisy["max_mm"] != noisy["median_mm"]


def test_disk_evaluation_runs_the_paper_protocol_and_never_reports_a_policy_below_its_floor(paper_design):
    from tentacle_codesign.robust import disk_evaluation

    centre = tuple(_tip(paper_design, [1.3, 0.4]).tolist())
    task = ReachConfig(goal_center=centre, goal_radius=0.01, horizon=6, max_step=0.5)
    torch.manual_seed(2)
    agent = Agent(9, 2, (16, 16))
    out = disk_evaluation(agent, paper_design, task, seed=0, protocol_goals=4, executions=3, fresh_goals=24)
    p, f = out["paper_protocol"], out["fresh_goals"]
    axis = torch.linspace(-2 * np.pi, 2 * np.pi, 161, dtype=torch.float64)
    dense = torch.stack(torch.meshgrid(axis, axis, indexing="ij"), -1).reshape(-1, 2)
    assert p["goals"] == 4 and p["executions"] == 3 and len(p["per_goal"]) == 4 and f["goals"] == 24
    for g in p["per_goal"]:
        assert np.hypot(g["goal_m"][0] - centre[0], g["goal_m"][1] - centre[1]) <= 0.01 + 1e-12
        # the floor is the minimum over the winch box: no command of a dense grid gets nearer
        _, _, ee = settle(design_tensors(paper_design), dense)
        nearest = float((ee - torch.tensor(g["goal_m"], dtype=torch.float64)).norm(dim=-1).min()) * 1e3
        assert g["floor_mm"] <= nearest + 1e-9
    assert p["std_over_executions_mm"] > 0   # executions are sensed as the rig senses: they differ
    assert f["floor"]["max_mm"] <= f["max_mm"] + 1e-9 and f["floor"]["median_mm"] <= f["median_mm"] + 1e-9
    with pytest.raises(ValueError, match="goal disk"):
        disk_evaluation(agent, paper_design, ReachConfig(goal=centre))


def test_the_policy_refinement_stage_runs_in_a_run_and_resumes_bit_identically(tmp_path, paper_design):
    from tentacle_codesign.training import Run, RunConfig

    paper_design.to_yaml(tmp_path / "base.yaml")
    goal = _tip(paper_design, [1.3, 0.4]).tolist()
    data = {"method": "direct", "design": str(tmp_path / "base.yaml"), "seed": 1, "budget_steps": 640, "num_envs": 16,
            "checkpoint_every": 1, "task": {"goal": goal, "horizon": 8, "radius_error": 1e-4, "tip_noise": 2e-4},
            "ppo": {"num_steps": 8, "num_minibatches": 2, "update_epochs": 1, "hidden": [16, 16]},
            "stages": {"warm_start": 4, "warm_start_iters": 10, "warm_start_builds": 2, "policy_refine_steps": 4,
                       "policy_refine_batch": 8, "policy_refine_design_lr": 0.01}}
    whole = Run(RunConfig.from_dict(data), tmp_path / "whole", log=lambda s: None)
    whole.train()
    assert whole.stages["policy_refine"]["steps"] == 4 and whole.stages["static_search"]["builds"] == 2
    part = Run(RunConfig.from_dict(data), tmp_path / "part", log=lambda s: None)
    assert part.train(stop_after=2) == "stopped"
    again = Run(RunConfig.from_dict(data), tmp_path / "part", log=lambda s: None)
    again.train(resume=True)
    for k, v in whole.policy().state_dict().items():
        assert torch.equal(v, again.policy().state_dict()[k]), k
    assert whole.design() == again.design()
    with pytest.raises(ValueError, match="warm_start_builds"):
        RunConfig.from_dict({**data, "task": {"goal": goal}})


def test_evaluate_builds_reports_as_built_sensed_and_floor(tmp_path, paper_design, capsys):
    import json

    from tentacle_codesign.cli import main
    from tentacle_codesign.training import Run, RunConfig

    paper_design.to_yaml(tmp_path / "base.yaml")
    goal = _tip(paper_design, [1.3, 0.4]).tolist()
    Run(RunConfig.from_dict({"method": "fixed", "design": str(tmp_path / "base.yaml"), "budget_steps": 128,
                             "num_envs": 16, "task": {"goal": goal, "horizon": 8},
                             "ppo": {"num_steps": 8, "num_minibatches": 2, "update_epochs": 1, "hidden": [16]}}),
        tmp_path / "run", log=lambda s: None).train()
    args = ["evaluate", "--design", str(tmp_path / "run" / "design.yaml"), "--policy", str(tmp_path / "run" / "policy.pt")]
    capsys.readouterr()
    assert main(args + ["--builds", "24", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)["as_built"]
    assert out["built"]["builds"] == 24 and out["sensed"]["sensing"]["servo_error"] == RIG_SENSING["servo_error"]
    assert out["floor"]["median_mm"] <= out["built"]["median_mm"] + 1e-9
    assert main(args + ["--builds", "24"]) == 0
    text = capsys.readouterr().out
    assert "as built (24 builds)" in text and "build floor (24 builds)" in text
    assert main(args + ["--builds", "-1"]) == 2
    assert "--builds: must be >= 0" in capsys.readouterr().err

"""experiment e2 on a tiny budget: two stages, the second frozen but for l_pre, report/PNG/JSON, resume."""
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from tentacle_model import TendonDesign
from tentacle_codesign.cli import main

REPO = Path(__file__).resolve().parents[3]
E2 = REPO / "config" / "codesign" / "e2.yaml"


def tiny_e2(tmp_path, **changes):
    cfg = yaml.safe_load(E2.read_text())
    cfg.update(design=str(REPO / cfg["design"]), num_envs=8,
               task={**cfg["task"], "horizon": 8},
               ppo={"num_steps": 8, "num_minibatches": 2, "update_epochs": 1, "hidden": [16, 16]},
               morph={**cfg["morph"], "pretrain_steps": 50, "popsize": 4, "cma_iterations": 3, "extract_batch": 32,
                      "hidden": [32, 32]})
    cfg["stage1"]["budget_steps"] = cfg["stage2"]["budget_steps"] = 256
    cfg.update(changes)
    path = tmp_path / "e2.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


@pytest.mark.parametrize("method", ["direct", "morph"])
def test_e2_runs_both_stages_and_reports(tmp_path, capsys, method):
    out = tmp_path / "run"
    assert main(["experiment", "e2", "--config", str(tiny_e2(tmp_path)), "--run-dir", str(out),
                 "--method", method, "--threads", "1", "--builds", "8"]) == 0
    results = json.loads((out / "results.json").read_text())
    assert all(s["as_built"]["built"]["builds"] == 8 for s in results["stages"])
    assert results["method"] == method and [s["stage"] for s in results["stages"]] == ["stage1", "stage2"]
    s1, s2 = (TendonDesign.from_yaml(out / f"stage{k}" / "design.yaml") for k in (1, 2))
    paper = TendonDesign.from_yaml(REPO / "config" / "designs" / "paper_initial.yaml")
    assert not np.allclose(s1.flexion_radii, paper.flexion_radii)            # stage 1 moved the radii
    np.testing.assert_array_equal(s1.pre_elongation, paper.pre_elongation)  # ... and not l_pre
    for f in ("flexion_radii", "link_lengths", "winch_radii"):
        np.testing.assert_array_equal(getattr(s2, f), getattr(s1, f))       # frozen in stage 2
    assert not np.allclose(s2.pre_elongation, s1.pre_elongation)             # stage 2 moved l_pre
    stage2_cfg = json.loads((out / "stage2" / "config.json").read_text())
    assert stage2_cfg["design"] == str(out / "stage1" / "design.yaml") and stage2_cfg["free"] == ["pre_elongation"]
    assert stage2_cfg["task"]["goal"] == [-0.08, 0.16]                       # paper (0.16, -0.08)
    for s, k in zip(results["stages"], ("stage1", "stage2")):
        m = json.loads((out / k / "metrics.json").read_text())
        assert s["final_distance_mm"] == m["evaluation"]["mean_final_distance_mm"]
    report = (out / "report.md").read_text()
    assert f"**{results['stages'][1]['final_distance_mm']:.2f} mm** | 3.2 mm |" in report
    assert (out / "e2.png").stat().st_size > 10_000
    capsys.readouterr()
    # repeating the command reuses the finished stages
    assert main(["experiment", "e2", "--config", str(tiny_e2(tmp_path)), "--run-dir", str(out),
                 "--method", method, "--builds", "0"]) == 0
    assert capsys.readouterr().out.count("reusing") == 2
    assert "| – | – | – |" in (out / "report.md").read_text()   # --builds 0: no as-built columns


def test_e2_config_errors(tmp_path, capsys):
    bad = tiny_e2(tmp_path, stage2={"paper_goal": [0.16, -0.08], "free": ["flexion_radii"], "budget_steps": 8})
    assert main(["experiment", "e2", "--config", str(bad), "--run-dir", str(tmp_path / "x")]) == 2
    assert "stage2.free" in capsys.readouterr().err
    bad = tiny_e2(tmp_path, method="fixed")
    assert main(["experiment", "e2", "--config", str(bad), "--run-dir", str(tmp_path / "y")]) == 2
    assert "method" in capsys.readouterr().err


def test_cmaes_baseline_picks_the_best_candidate_and_resumes(tmp_path, capsys):
    cfg = yaml.safe_load((REPO / "config" / "codesign" / "e2_goal1_cmaes.yaml").read_text())
    cfg.update(design=str(REPO / cfg["design"]), num_envs=8, task={**cfg["task"], "horizon": 8},
               ppo={"num_steps": 8, "num_minibatches": 2, "update_epochs": 1, "hidden": [16, 16]},
               cmaes={"popsize": 3, "generations": 2, "sigma": 0.3, "candidate_steps": 128})
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "run"
    assert main(["cmaes", "--config", str(path), "--run-dir", str(out), "--threads", "1"]) == 0
    res = json.loads((out / "cmaes.json").read_text())
    every = [d for g in res["generations"] for d in g["final_distance_mm"]]
    assert len(every) == 6 and res["best_final_distance_mm"] == min(every)
    assert res["total_env_steps"] == 6 * 128
    best = out / "candidates" / res["best_candidate"]
    assert TendonDesign.from_yaml(out / "design.yaml") == TendonDesign.from_yaml(best / "design.yaml")
    designs = {TendonDesign.from_yaml(p / "design.yaml").digest() for p in (out / "candidates").iterdir()}
    assert len(designs) == 6                                   # every candidate its own design
    assert (out / "cmaes.png").stat().st_size > 5_000 and "Baseline (c)" in (out / "summary.md").read_text()
    capsys.readouterr()
    # the run directory is a run: evaluate gives the reported number
    assert main(["evaluate", "--design", str(out / "design.yaml"), "--policy", str(out / "policy.pt"), "--json"]) == 0
    assert abs(json.loads(capsys.readouterr().out)["mean_final_distance_mm"] - res["best_final_distance_mm"]) < 1e-9
    stamp = (best / "metrics.json").stat().st_mtime_ns
    assert main(["cmaes", "--config", str(path), "--run-dir", str(out)]) == 0   # repeat: reuses every candidate
    assert (best / "metrics.json").stat().st_mtime_ns == stamp


def test_e1_sweeps_goals_in_local_processes(tmp_path, capsys):
    cfg = yaml.safe_load((REPO / "config" / "codesign" / "e1.yaml").read_text())
    assert len(cfg["paper_goals"]) == 9
    assert cfg["baselines"] == ["morph", "cmaes", "fixed"] and cfg["stages"]["warm_start"] > 0
    cfg.update(design=str(REPO / cfg["design"]), num_envs=8, budget_steps=128, paper_goals=cfg["paper_goals"][:2],
               baselines=["cmaes", "fixed"], stages={"warm_start": 4, "warm_start_iters": 20, "refine_steps": 3},
               cmaes={"popsize": 2, "generations": 1, "candidate_steps": 64},
               task={**cfg["task"], "horizon": 8},
               ppo={"num_steps": 8, "num_minibatches": 2, "update_epochs": 1, "hidden": [16, 16]})
    path = tmp_path / "e1.yaml"
    path.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "run"
    # 8 builds per as-built evaluation: the columns' code, not their statistics (the report's default is 1,000)
    assert main(["experiment", "e1", "--config", str(path), "--run-dir", str(out), "--jobs", "2", "--builds", "8"]) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["methods"] == ["direct", "cmaes", "fixed"] and len(res["goals"]) == 2
    for r in res["goals"]:
        for m in ("direct", "cmaes", "fixed"):
            run = out / f"goal{r['goal']}_{m}"
            assert r[m] == json.loads((run / "metrics.json").read_text())["evaluation"]["mean_final_distance_mm"]
            config_file = run / ("candidates/g00_c00/config.json" if m == "cmaes" else "config.json")
            assert json.loads(config_file.read_text())["task"]["goal"] == r["goal_base_frame_m"]
            # the exact-model stages belong to the co-design run only
            assert ("refine" in json.loads((run / "metrics.json").read_text())["stages"]) == (m == "direct")
    assert res["goals"][1]["goal_base_frame_m"] == [-0.08, 0.16]
    report = (out / "report.md").read_text()
    assert (out / "e1.png").stat().st_size > 10_000 and "- direct: mean" in report and "- fixed: mean" in report
    assert "direct before refinement, mm" in report and "fixed as built, median / p95 mm" in report
    capsys.readouterr()
    assert main(["experiment", "e1", "--config", str(path), "--run-dir", str(out), "--builds", "8"]) == 0
    assert capsys.readouterr().out.count("reused") == 6
    # baseline (c): the whole search's cost, the best candidate's result
    m = json.loads((out / "goal1_cmaes" / "metrics.json").read_text())
    assert m["method"] == "cmaes" and m["env_steps"] == 2 * json.loads(
        (out / "goal1_cmaes" / "candidates" / "g00_c00" / "metrics.json").read_text())["env_steps"]


def test_manifold_analysis_writes_a_report(tmp_path, capsys):
    cfg = {"experiment": "manifold", "num_actions": 5, "max_iter": 50, "seed": 0, "winch_angles": [2.0, 3.0],
           "designs": {"initial": str(REPO / "config" / "designs" / "paper_initial.yaml"),
                       "e2_stage2": str(REPO / "config" / "designs" / "e2_stage2_direct.yaml")}}
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "run"
    assert main(["experiment", "manifold", "--config", str(path), "--run-dir", str(out)]) == 0
    res = json.loads((out / "results.json").read_text())
    from tentacle_model.baseline import manifold_error
    again = manifold_error(TendonDesign.from_yaml(cfg["designs"]["initial"]), num_actions=5, max_iter=50, seed=0)
    assert res["designs"]["initial"]["mean_abs_error"] == again["mean_abs_error"]
    for label in ("initial", "e2_stage2"):
        assert (out / f"manifold_{label}.png").stat().st_size > 10_000
        assert f"| {label} |" in (out / "report.md").read_text()
    cfg["designs"] = {}
    path.write_text(yaml.safe_dump(cfg))
    assert main(["experiment", "manifold", "--config", str(path), "--run-dir", str(out)]) == 2
    assert "designs" in capsys.readouterr().err


def test_e1_on_a_local_ray_instance_lands_the_same_runs_as_local_processes(tmp_path):
    import subprocess
    import sys

    import ray

    cfg = yaml.safe_load((REPO / "config" / "codesign" / "e1.yaml").read_text())
    # a relative design path: the Ray tasks get the file shipped, as on a cluster without a shared disk
    cfg.update(num_envs=8, budget_steps=128, paper_goals=cfg["paper_goals"][2:3], baselines=["fixed"],
               task={**cfg["task"], "horizon": 8}, stages={"warm_start": 4, "warm_start_iters": 20, "refine_steps": 3},
               ppo={"num_steps": 8, "num_minibatches": 2, "update_epochs": 1, "hidden": [16, 16]})
    assert not Path(cfg["design"]).is_absolute()
    path = tmp_path / "e1.yaml"
    path.write_text(yaml.safe_dump(cfg))

    def sweep(out, *extra):
        cmd = [sys.executable, "-m", "tentacle_codesign.cli", "experiment", "e1", "--builds", "0", "--config", str(path),
               "--run-dir", str(out), *extra]
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=600)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        return proc.stdout

    sweep(tmp_path / "local", "--jobs", "2")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        address = ray.get_runtime_context().gcs_address
        out = sweep(tmp_path / "ray", "--ray", address)
        assert "ray: 2 run(s) submitted" in out
        assert sweep(tmp_path / "ray", "--ray", address).count("reused") == 2   # nothing re-trained
    finally:
        ray.shutdown()
    local = json.loads((tmp_path / "local" / "results.json").read_text())
    on_ray = json.loads((tmp_path / "ray" / "results.json").read_text())
    for a, b in zip(local["goals"], on_ray["goals"]):
        assert a["direct"] == b["direct"] and a["fixed"] == b["fixed"]   # same seeds, same numbers
    for name in ("goal1_direct", "goal1_fixed"):
        for f in ("design.yaml", "policy.pt", "metrics.json", "summary.md", "checkpoint.pt"):
            assert (tmp_path / "ray" / name / f).is_file()
        log = (tmp_path / "ray" / "configs" / f"{name}.log").read_text()
        assert "final distance on the true model" in log


def test_the_fast_e1_config_changes_only_the_training_loop():
    """bench/bench_training.py compares e1.yaml and e1_fast.yaml on equal terms: every run of the
    fast sweep is the same run as e1.yaml's but for the loop's throughput settings."""
    from tentacle_codesign.cmaes import parse_config
    from tentacle_codesign.experiments import e1_runs
    from tentacle_codesign.training import load_config

    slow, fast = (e1_runs(load_config(REPO / "config" / "codesign" / f)) for f in ("e1.yaml", "e1_fast.yaml"))
    assert list(slow) == list(fast) and len(slow) == 36
    loop = {"num_envs", "threads", "budget_steps"}
    for name in slow:
        a, b = slow[name].config, fast[name].config
        if name.endswith("_cmaes"):   # baseline (c) keeps e1.yaml's candidates
            (ra, ca), (rb, cb) = (parse_config(c) for c in (a, b))
            ra, rb = ra.to_dict(), rb.to_dict()
            assert {k for k in ra if ra[k] != rb[k]} == {"morph"} and ca == cb, name   # morph: unused by (c)
            continue
        assert {k for k in a if a[k] != b[k]} == loop | {"ppo", "morph"}, name
        assert (b["num_envs"], b["threads"]) == (4096, 2) and b["budget_steps"] > 5 * a["budget_steps"]
        assert {k for k in a["ppo"] if a["ppo"][k] != b["ppo"][k]} == {"num_minibatches", "update_epochs",
                                                                       "learning_rate"}, name
        assert {k for k in a["morph"] if a["morph"][k] != b["morph"][k]} == {"reuse_outcome"}, name

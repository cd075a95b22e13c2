"""The statistics over seeds on known cases, and a seed sweep end to end on a tiny run."""
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

from tentacle_model.stats import iqm, parse_seeds, performance_profile, stratified_interval, summarize

REPO = Path(__file__).resolve().parents[3]
EXE = str(REPO / ".venv" / "bin" / "tentacle-codesign")


def test_iqm_is_the_mean_of_the_middle_half():
    assert iqm([1, 2, 3, 4, 100, -100, 2.5, 3.5]) == pytest.approx(np.mean([2, 2.5, 3, 3.5]))


def test_the_interval_of_a_mean_matches_the_normal_theory_on_a_large_sample():
    x = np.random.default_rng(0).normal(10.0, 2.0, 400)
    lo, hi = stratified_interval([x], "mean", n_resamples=4000, seed=1)
    half = 1.96 * 2.0 / np.sqrt(400)  # 0.196
    assert lo < x.mean() < hi
    assert (hi - lo) / 2 == pytest.approx(half, rel=0.15)


def test_the_bootstrap_is_stratified_by_task():
    # two tasks of very different difficulty: resampling within tasks keeps one of each in every
    # resample, so the interval of the mean is narrow; an unstratified one would be wide
    easy, hard = np.full(5, 1.0) + np.linspace(0, 0.01, 5), np.full(5, 100.0) + np.linspace(0, 0.01, 5)
    lo, hi = stratified_interval([easy, hard], "mean", seed=0)
    assert hi - lo < 0.01 and lo < np.mean(np.r_[easy, hard]) < hi
    assert stratified_interval([np.full(3, 2.0)], "iqm") == (2.0, 2.0)  # nothing to resample


def test_summary_rates_and_profile():
    s = summarize({"a": [0.5, 1.5, 6.0], "b": [0.9, 3.0, 4.0]})
    assert s["runs"] == 6 and s["within_1mm"] == pytest.approx(2 / 6) and s["within_5mm"] == pytest.approx(5 / 6)
    assert s["mean_ci_mm"][0] <= s["mean_mm"] <= s["mean_ci_mm"][1]
    assert performance_profile([1, 2, 3, 4], [0.5, 2, 10]).tolist() == [0.0, 0.5, 1.0]
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4] and parse_seeds("3,7") == [3, 7]
    with pytest.raises(ValueError, match="--seeds"):
        parse_seeds("a-b")


def test_a_seed_sweep_runs_each_seed_and_reports_intervals(tmp_path):
    cfg = {"method": "fixed", "design": str(REPO / "config" / "designs" / "paper_initial.yaml"), "budget_steps": 800,
           "num_envs": 16, "eval_episodes": 4,
           "task": {"goal_center": [0.2, 0.1], "goal_radius": 0.02, "horizon": 5, "max_step": 0.4},
           "ppo": {"num_steps": 5, "num_minibatches": 2, "update_epochs": 1}}
    config = tmp_path / "tiny_e3.yaml"
    config.write_text(yaml.safe_dump(cfg))
    proc = subprocess.run([EXE, "experiment", "e3", "--config", str(config), "--run-dir", str(tmp_path / "sweep"),
                           "--seeds", "0-2", "--jobs", "2"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    result = json.loads((tmp_path / "sweep" / "seeds.json").read_text())
    (method,) = result["methods"]
    runs = result["methods"][method]["by_task"]
    assert len(next(iter(runs.values()))) == 3 and result["threads"] == 1
    for s in range(3):  # each seed's own run, with its own seed
        assert json.loads((tmp_path / "sweep" / f"seed{s}" / "metrics.json").read_text())["config"]["seed"] == s
    report = (tmp_path / "sweep" / "seeds_report.md").read_text()
    assert "IQM [95 % CI]" in report and "stratified" in report and (tmp_path / "sweep" / "profile.png").exists()

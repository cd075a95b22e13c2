"""Same config + seed -> the same numbers, whatever the machine offers; and the reproduce check.

The torch thread count is part of the config (RunConfig.threads, default 1), so a run under
another OMP_NUM_THREADS or CPU affinity must give every policy tensor and every evaluation
number bit for bit; ``tentacle-codesign reproduce`` re-runs a recorded run and must say
"match" for it and name the difference when the record is tampered with.
"""
import json
import os
import subprocess
from pathlib import Path

import torch
import yaml

from tentacle_codesign.reproduce import compare

REPO = Path(__file__).resolve().parents[3]
EXE = str(REPO / ".venv" / "bin" / "tentacle-codesign")
PAPER_DESIGN = REPO / "config" / "designs" / "paper_initial.yaml"


def _config(tmp_path, **extra) -> Path:
    cfg = {"method": "direct", "design": str(PAPER_DESIGN), "seed": 3, "budget_steps": 1600, "num_envs": 16,
           "task": {"paper_goal": [0.13, 0.3], "horizon": 10, "max_step": 0.4},
           "ppo": {"num_steps": 10, "num_minibatches": 2, "update_epochs": 2},
           "direct": {"design_lr": 0.1, "batch": 2}, "free": ["flexion_radii"], **extra}
    path = tmp_path / "run.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _train(config: Path, run_dir: Path, env: dict, prefix=(), extra=()) -> subprocess.CompletedProcess:
    proc = subprocess.run([*prefix, EXE, "train", "--config", str(config), "--run-dir", str(run_dir), *extra],
                          capture_output=True, text=True, timeout=300, env={**os.environ, **env})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc


def test_the_config_thread_count_wins_over_the_environment(tmp_path):
    config = _config(tmp_path)
    _train(config, tmp_path / "a", {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}, prefix=("taskset", "-c", "0"))
    _train(config, tmp_path / "b", {"OMP_NUM_THREADS": str(os.cpu_count() or 2)})
    assert compare(tmp_path / "a", tmp_path / "b") == []
    metrics = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert metrics["config"]["threads"] == 1  # recorded with the result
    # asked for explicitly, another thread count is allowed, and recorded
    _train(config, tmp_path / "c", {}, extra=("--threads", "2"))
    assert json.loads((tmp_path / "c" / "metrics.json").read_text())["config"]["threads"] == 2


def test_reproduce_matches_a_recorded_run_and_catches_a_tampered_one(tmp_path):
    config = _config(tmp_path)
    _train(config, tmp_path / "report" / "goal1_direct", {})
    ok = subprocess.run([EXE, "reproduce", str(tmp_path / "report")], capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0 and "match, bit for bit" in ok.stdout, ok.stdout + ok.stderr

    policy = tmp_path / "report" / "goal1_direct" / "policy.pt"
    data = torch.load(policy, map_location="cpu", weights_only=False)
    key = next(k for k in data["agent"] if k.startswith("actor_mean"))
    data["agent"][key] = data["agent"][key].clone()
    data["agent"][key].view(-1)[0] += 1e-7  # one weight, one ulp-sized step away
    torch.save(data, policy)
    bad = subprocess.run([EXE, "reproduce", str(tmp_path / "report"), "--run", "goal1_direct"], capture_output=True,
                         text=True, timeout=300)
    assert bad.returncode == 1 and "MISMATCH" in bad.stdout and f"tensor {key} differs" in bad.stdout, bad.stdout

    missing = subprocess.run([EXE, "reproduce", str(tmp_path / "report"), "--run", "nope"], capture_output=True,
                             text=True, timeout=60)
    assert missing.returncode == 2 and "--run:" in missing.stderr and "Traceback" not in missing.stderr

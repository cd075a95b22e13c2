"""End-to-end training throughput, before and after, with the final distance each reaches.

Throughput is environment steps per second of the training loop (collecting the rollout
on the exact model or MORPH's proxy, the PPO update and the method's design step or
extraction; one process), from each update's wall time. The static search before and the
exact-model stages after the loop are timed apart and reported as the run's wall time.

* **before**: ``config/codesign/e1.yaml`` as its E1 report was trained (512 environments,
  1 torch thread, 16 minibatches × 5 epochs per update, 600 k steps);
* **after**: ``config/codesign/e1_fast.yaml`` (4,096 environments, 2 threads, 8 minibatches
  × 3 epochs, MORPH's constraint reusing the policy's proxy pass; more steps in about the
  same wall time).

Both train the same goals with the same seed and stages, so the final distance (the
deterministic policy on the exact model of the design read back from its YAML, mm) says
whether the speed was bought with accuracy. Each cell is one run: machines here are shared,
so rerun before quoting a ratio. Run (about 3 min per goal and method):

    .venv/bin/python bench/bench_training.py [--goals 1 6] [--methods direct morph]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import torch

from tentacle_codesign.experiments import e1_runs
from tentacle_codesign.training import Run, RunConfig, load_config

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = {"before": ROOT / "config" / "codesign" / "e1.yaml", "after": ROOT / "config" / "codesign" / "e1_fast.yaml"}


def train(config) -> dict:
    """One run in a scratch directory: loop throughput, wall time and final distances."""
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        run = Run(RunConfig.from_dict(config), tmp, log=lambda _: None)
        run.train()
        wall = time.perf_counter() - t0
        final = json.loads((Path(tmp) / "metrics.json").read_text())["evaluation"]["mean_final_distance_mm"]
    loop = sum(h["update_wall_s"] for h in run.history)
    ppo_only = [h["design_final_distance"] for h in run.history if "design_final_distance" in h]
    return {"envs": run.cfg.num_envs, "threads": run.cfg.threads, "updates": run.ppo.iteration,
            "steps": run.ppo.global_step, "loop_s": loop, "rate": run.ppo.global_step / loop, "wall_s": wall,
            "ppo_mm": 1e3 * ppo_only[-1] if ppo_only else float("nan"), "final_mm": final}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--goals", type=int, nargs="+", default=[1, 6], help="E1 goals, 1-9")
    parser.add_argument("--methods", nargs="+", default=["direct", "morph"], choices=["direct", "morph"])
    args = parser.parse_args()
    os.chdir(ROOT)   # the configs name their design files from the repository root
    sweeps = {name: e1_runs(load_config(path)) for name, path in CONFIGS.items()}
    print(f"torch {torch.__version__}, {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs; "
          f"E1 goals {args.goals}, seed 0\n")
    print("| method | goal | config | envs | threads | updates | env steps | loop s | steps/s | ratio | "
          "PPO's last true-model distance, mm | final distance, mm | run wall s |")
    print("|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for method in args.methods:
        for goal in args.goals:
            base = None
            for name, sweep in sweeps.items():
                r = train(sweep[f"goal{goal}_{method}"].config)
                base = base or r["rate"]
                print(f"| {method} | {goal} | {name} | {r['envs']} | {r['threads']} | {r['updates']} | {r['steps']:,} | "
                      f"{r['loop_s']:.1f} | {r['rate']:,.0f} | {r['rate'] / base:.2f} | {r['ppo_mm']:.3f} | "
                      f"{r['final_mm']:.3f} | {r['wall_s']:.0f} |", flush=True)


if __name__ == "__main__":
    main()

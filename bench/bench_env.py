"""Reaching environment throughput: environment steps per second on the exact model.

N = 3 joints, M = 2 winches (the paper design), torch CPU float64, random actions in
[-1, 1] ("increment" mode, max_step 0.25 rad, horizon 50, so auto-resets are included).
One step = winch command + exact equilibrium + forward kinematics + reward (+ reset).
For E = 1k, 16k, 64k environments, 1 and 2 torch threads, with one shared design and with
one design per environment (random designs within the design bounds), it prints a
markdown table of steps/s (best of a few timed runs of ``--steps`` steps each).

Target of the issue: >= 1e6 steps/s. Run: .venv/bin/python bench/bench_env.py
"""
from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import torch

from tentacle_model import TendonDesign
from tentacle_model.paths import DEFAULT_DESIGN
from tentacle_codesign import DesignSpace, ReachConfig, TentacleReachEnv, paper_goal_to_base

ROOT = Path(__file__).resolve().parents[1]


def rate(env: TentacleReachEnv, steps: int, repeats: int) -> float:
    gen = torch.Generator().manual_seed(0)
    actions = torch.rand(steps, env.num_envs, env.act_dim, generator=gen, dtype=torch.float64) * 2 - 1
    env.reset(seed=0)
    env.step(actions[0])   # warm-up
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for a in actions:
            env.step(a)
        best = min(best, time.perf_counter() - t0)
    return steps * env.num_envs / best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1024, 16384, 65536])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--steps", type=int, default=10, help="steps per timed run")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    design = TendonDesign.from_yaml(ROOT / DEFAULT_DESIGN)
    config = ReachConfig(goal=paper_goal_to_base(0.13, 0.3), horizon=50)
    space = DesignSpace(design)
    print(f"torch {torch.__version__}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs; N=3, M=2, float64, action_mode=increment\n")
    print("| envs E | threads | design | steps/s | µs per batch step |")
    print("|---:|---:|---|---:|---:|")
    for threads in args.threads:
        torch.set_num_threads(threads)
        for e in args.sizes:
            u = space.encode() + 0.5 * torch.randn(e, space.dim, generator=torch.Generator().manual_seed(1),
                                                   dtype=torch.float64)
            for label, d in (("shared", design), ("per env", space.tensors(u))):
                env = TentacleReachEnv(d, config, num_envs=e, seed=0)
                r = rate(env, args.steps, args.repeats)
                print(f"| {e} | {threads} | {label} | {r:,.0f} | {e / r * 1e6:,.0f} |", flush=True)


if __name__ == "__main__":
    main()

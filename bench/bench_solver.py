"""Equilibrium solver speed and accuracy: this product's exact solver vs the paper's SLSQP.

On the same random (design, command) pairs (seeded; random designs of
tentacle_model.sampling, commands over ±8 rad so many saturate) it prints, per size
(N joints, M winches): solves per second and the worst error of
  * the exact solver, numpy batched (every pair in one call) and one at a time,
  * the same in torch (CPU, 1 thread), batched and one at a time,
  * scipy SLSQP on the paper's literal formulation (product constraint, 500 iter,
    random start) and on the convex formulation (ftol 1e-15),
and the paper design's throughput with one shared design (1e6 commands).

Error is the largest joint-angle difference in rad against the exact minimiser
(face enumeration, for N ≤ 3 on a subset) or, where enumeration is too slow, the
largest KKT residual in rad (0 = exact; see tentacle_model.reference). SLSQP is run on
a subset (it is slow); its rate is per solve. Run: .venv/bin/python bench/bench_solver.py
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
import torch

from tentacle_model import TendonDesign, solve, solve_arrays
from tentacle_model.paths import DEFAULT_DESIGN
from tentacle_model.baseline import solve_slsqp_convex, solve_slsqp_literal
from tentacle_model.reference import enumerate_minimiser, kkt_residual
from tentacle_model.sampling import random_commands, random_design

PARAMS = ("flexion_radii", "winch_radii", "extension_radius", "pre_elongation", "joint_limits", "stiffness")
ROOT = Path(__file__).resolve().parents[1]


def best_time(fn, repeats=3):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def pairs(rng, m, n, count):
    designs = [random_design(rng, m, n) for _ in range(count)]
    commands = np.stack([random_commands(rng, d, 1)[0] for d in designs])
    stacked = {f: np.stack([np.asarray(getattr(d, f)) for d in designs]) for f in PARAMS}
    return designs, commands, stacked


def exact_error(designs, result, idx, n):
    """Worst error against enumeration (small N) or the worst KKT residual."""
    if n <= 3:
        return max(np.max(np.abs(result.joint_angles[i] - enumerate_minimiser(
            designs[i], result.effective_winch_angles[i]))) for i in idx), "vs enumeration"
    sub = [type(result)(**{f: getattr(result, f)[i] for f in result.__dataclass_fields__}) for i in idx]
    return max(float(kkt_residual(designs[i], r)) for i, r in zip(idx, sub)), "KKT residual"


def row(name, rate, err=None, note=""):
    shown = "—" if err is None else f"{err:.1e}"
    print(f"| {name:<38} | {rate:>14,.0f} | {shown:>10} | {note} |")


def bench_size(rng, m, n, count, slsqp_count, single_count):
    designs, commands, stacked = pairs(rng, m, n, count)
    print(f"\n### N={n} joints, M={m} winches: {count:,} random (design, command) pairs\n")
    print("| solver | solves/s | worst error (rad) | note |\n|---|---:|---:|---|")
    t, res = best_time(lambda: solve_arrays(**stacked, winch_angles=commands))
    idx = range(0, count, max(1, count // 300))
    err, how = exact_error(designs, res, idx, n)
    assert res.converged.all()
    row("exact, numpy, batched", count / t, err, f"{how}, {len(idx)} pairs; {res.saturated.mean():.0%} saturated")

    sub = range(single_count)
    t, singles = best_time(lambda: [solve(designs[i], commands[i]) for i in sub], repeats=2)
    diff = max(np.max(np.abs(s.joint_angles - res.joint_angles[i])) for i, s in zip(sub, singles))
    row("exact, numpy, one at a time", len(sub) / t, diff, "vs batched")

    torch.set_num_threads(1)
    t_stacked = {f: torch.tensor(v) for f, v in stacked.items()}
    t_cmd = torch.tensor(commands)
    t, tres = best_time(lambda: solve_arrays(**t_stacked, winch_angles=t_cmd))
    row("exact, torch CPU 1 thread, batched", count / t,
        float(np.max(np.abs(tres.joint_angles.numpy() - res.joint_angles))), "vs numpy")
    few = range(min(single_count, 200))
    t, _ = best_time(lambda: [solve_arrays(**{f: v[i] for f, v in t_stacked.items()}, winch_angles=t_cmd[i])
                              for i in few], repeats=1)
    row("exact, torch CPU, one at a time", len(few) / t, None, "graph-free torch ops are overhead-bound")

    sl = range(slsqp_count)
    rng_starts = np.random.default_rng(0)
    t0 = time.perf_counter()
    lit = [solve_slsqp_literal(designs[i], res.effective_winch_angles[i], rng=rng_starts) for i in sl]
    t_lit = time.perf_counter() - t0
    err_lit = [np.max(np.abs(r.joint_angles - res.joint_angles[i])) for i, r in zip(sl, lit)]
    row("SLSQP, paper's literal form, 500 it", len(sl) / t_lit, max(err_lit),
        f"mean {np.mean(err_lit):.2f} rad, {np.mean(np.array(err_lit) > 0.01):.0%} off by > 0.01 rad")
    t0 = time.perf_counter()
    cvx = [solve_slsqp_convex(designs[i], res.effective_winch_angles[i]) for i in sl]
    t_cvx = time.perf_counter() - t0
    err_cvx = [np.max(np.abs(r.joint_angles - res.joint_angles[i])) for i, r in zip(sl, cvx)]
    row("SLSQP, convex form, ftol 1e-15", len(sl) / t_cvx, max(err_cvx), f"{len(sl)} pairs")
    return count / t


def bench_shared(count):
    design = TendonDesign.from_yaml(ROOT / DEFAULT_DESIGN)
    commands = random_commands(np.random.default_rng(1), design, count)
    t, res = best_time(lambda: solve(design, commands))
    print(f"\n### Paper initial design, one design shared by {count:,} commands\n")
    print("| solver | solves/s | worst KKT residual (rad) | note |\n|---|---:|---:|---|")
    row("exact, numpy, batched", count / t, float(np.max(kkt_residual(design, res))),
        f"{res.saturated.mean():.0%} saturated")
    singles = commands[:5000]
    lat = []
    for c in singles:
        t0 = time.perf_counter()
        solve(design, c)
        lat.append(time.perf_counter() - t0)
    lat = np.array(lat) * 1e6
    print(f"\nOne command, paper design: median {np.median(lat):.0f} µs, p99 {np.percentile(lat, 99):.0f} µs "
          f"({len(lat)} commands)")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--pairs", type=int, default=10_000)
    parser.add_argument("--slsqp", type=int, default=200, help="pairs given to SLSQP (slow)")
    parser.add_argument("--single", type=int, default=2000, help="pairs solved one at a time")
    parser.add_argument("--shared", type=int, default=1_000_000)
    args = parser.parse_args()
    print(f"bench_solver: numpy {np.__version__}, torch {torch.__version__}, "
          f"{os.cpu_count()} CPUs (numpy/torch single-threaded paths)")
    rng = np.random.default_rng(0)
    for m, n in [(2, 3), (4, 10)]:
        bench_size(rng, m, n, args.pairs, args.slsqp, args.single)
    bench_shared(args.shared)


if __name__ == "__main__":
    main()

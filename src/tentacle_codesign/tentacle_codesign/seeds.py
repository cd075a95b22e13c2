"""An experiment over seeds: one run of it per seed, then the statistics (:mod:`tentacle_codesign.stats`).

``tentacle-codesign experiment e2 --config C --run-dir D --seeds 0-4 --jobs 2`` runs
``tentacle-codesign experiment e2 --config C --run-dir D/seedS --seed S`` for each seed S in
local worker processes (a finished seed is reused, an interrupted one resumed, as a single
run is), then reads every seed's results and writes ``D/seeds_report.md``, ``D/seeds.json``
and ``D/profile.png``: per method, over all runs (tasks × seeds; a task is an E1 goal, an E2
stage, the E3 goal disk), the mean, the interquartile mean, 95 % stratified bootstrap
intervals of both, success rates within 1 / 2 / 5 mm and the performance profile, beside
the paper's single numbers. Every seed uses the config's torch thread count (default 1).
"""
from __future__ import annotations

import json
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import yaml

from tentacle_model.stats import SUCCESS_MM, parse_seeds, plot_profiles, summarize  # noqa: F401 (parse_seeds: cli)


def scores(name: str, seed_dir: Path) -> dict:
    """{method: {task: final distance mm}} of one seed's finished experiment directory."""
    if name == "e3":
        m = json.loads((seed_dir / "metrics.json").read_text())
        return {m["method"]: {"goal disk (mean over goals)": m["evaluation"]["mean_final_distance_mm"]}}
    r = json.loads((seed_dir / "results.json").read_text())
    if name == "e2":
        return {r["method"]: {s["stage"]: s["final_distance_mm"] for s in r["stages"]}}
    return {m: {f"goal {g['goal']}": g[m] for g in r["goals"]} for m in r["methods"]}


def _argv(name: str, config: Path, seed_dir: Path, seed: int, method: str | None, threads: int | None) -> list[str]:
    base = [sys.executable, "-m", "tentacle_codesign.cli"]
    if name == "e3":
        args = base + ["train", "--config", str(config), "--run-dir", str(seed_dir), "--seed", str(seed)]
        if (seed_dir / "checkpoint.pt").exists():
            args.append("--resume")
    else:
        # the seed statistics use the exact final distances; the as-built columns are a single run's report
        args = base + ["experiment", name, "--config", str(config), "--run-dir", str(seed_dir), "--seed", str(seed),
                       "--builds", "0"]
        if method:
            args += ["--method", method]
    return args + (["--threads", str(threads)] if threads is not None else [])


def _finished(name: str, seed_dir: Path) -> bool:
    return (seed_dir / ("metrics.json" if name == "e3" else "results.json")).exists()


def run_seeds(name: str, config: str | Path, run_dir: str | Path, seeds: list[int], jobs: int = 1,
              method: str | None = None, threads: int | None = None, log=print) -> dict:
    """Run the experiment once per seed (parallel local processes) and write the seed report."""
    config, run_dir = Path(config), Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    if jobs < 1:
        raise ValueError(f"--jobs: must be >= 1, got {jobs}")
    t0 = time.perf_counter()

    def one(seed: int) -> float:
        seed_dir = run_dir / f"seed{seed}"
        if _finished(name, seed_dir):
            log(f"seed {seed}: finished earlier, reusing {seed_dir}")
            return 0.0
        seed_dir.mkdir(parents=True, exist_ok=True)
        start = time.perf_counter()
        with open(run_dir / f"seed{seed}.log", "w") as out:
            code = subprocess.run(_argv(name, config, seed_dir, seed, method, threads), stdout=out,
                                  stderr=subprocess.STDOUT).returncode
        if code != 0:
            raise RuntimeError(f"seed {seed} failed (exit {code}); its log: {run_dir / f'seed{seed}.log'}")
        log(f"seed {seed}: done in {time.perf_counter() - start:.0f} s")
        return time.perf_counter() - start

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        list(pool.map(one, seeds))
    wall = time.perf_counter() - t0
    per_seed = {s: scores(name, run_dir / f"seed{s}") for s in seeds}
    methods = sorted({m for sc in per_seed.values() for m in sc})
    table = {}
    for m in methods:
        tasks = sorted({t for sc in per_seed.values() for t in sc.get(m, {})})
        by_task = {t: [per_seed[s][m][t] for s in seeds if t in per_seed[s].get(m, {})] for t in tasks}
        table[m] = {"summary": summarize(by_task), "by_task": by_task}
    cfg = yaml.safe_load(config.read_text()) or {}
    result = {"experiment": name, "config_file": str(config), "seeds": seeds, "jobs": jobs, "wall_seconds": wall,
              "threads": threads if threads is not None else cfg.get("threads", 1),
              "interval": "95 % stratified percentile bootstrap, scipy.stats.bootstrap (2000 resamples, seeds "
                          "resampled within each task)", "methods": table,
              "paper_result_mm": cfg.get("paper_result_mm")}
    (run_dir / "seeds.json").write_text(json.dumps(result, indent=1))
    plot_profiles({m: np.concatenate([np.asarray(v) for v in t["by_task"].values()]) for m, t in table.items()},
                  run_dir / "profile.png")
    (run_dir / "seeds_report.md").write_text(seeds_markdown(result))
    log(f"wrote {run_dir / 'seeds_report.md'} ({wall:.0f} s for {len(seeds)} seeds, {jobs} job(s))")
    return result


def seeds_markdown(result: dict) -> str:
    seeds = result["seeds"]
    lines = [f"# {result['experiment'].upper()} over seeds {seeds[0]}-{seeds[-1]} ({len(seeds)} seeds)", "",
             f"Config `{result['config_file']}`, torch threads {result['threads']}, {result['jobs']} job(s), "
             f"wall {result['wall_seconds'] / 60:.1f} min. Final distance of the deterministic policy at the end of "
             f"training (never a selected checkpoint) on the exact model, mm. Interval: {result['interval']}.", "",
             "| method | runs | mean [95 % CI] | IQM [95 % CI] | median | "
             + " | ".join(f"≤ {t:g} mm" for t in SUCCESS_MM) + " |",
             "|---|---:|---|---|---:|" + "---:|" * len(SUCCESS_MM)]
    for m, t in result["methods"].items():
        s = t["summary"]
        lines.append(f"| {m} | {s['runs']} | {s['mean_mm']:.3f} [{s['mean_ci_mm'][0]:.3f}, {s['mean_ci_mm'][1]:.3f}] | "
                     f"{s['iqm_mm']:.3f} [{s['iqm_ci_mm'][0]:.3f}, {s['iqm_ci_mm'][1]:.3f}] | {s['median_mm']:.3f} | "
                     + " | ".join(f"{100 * s[f'within_{x:g}mm']:.0f} %" for x in SUCCESS_MM) + " |")
    lines += ["", "Per task (each alone; each seed's final distance in mm after the colon):", ""]
    for m, t in result["methods"].items():
        for task, values in t["by_task"].items():
            s = summarize({task: values})
            lines.append(f"- {m}, {task}: mean {s['mean_mm']:.3f} [{s['mean_ci_mm'][0]:.3f}, {s['mean_ci_mm'][1]:.3f}], "
                         f"IQM {s['iqm_mm']:.3f} [{s['iqm_ci_mm'][0]:.3f}, {s['iqm_ci_mm'][1]:.3f}]: "
                         + ", ".join(f"{v:.3f}" for v in values))
    if result.get("paper_result_mm"):
        lines += ["", f"The paper (one run): {result['paper_result_mm']}"]
    lines += ["", "![performance profile](profile.png)", ""]
    return "\n".join(lines)

"""Baseline (c): CMA-ES over the design, a policy trained from scratch for every candidate.

Read top to bottom:

1. the free design fields (``free``) live in the unit box of their DesignBounds
   (:meth:`DesignSpace.to_unit`); CMA-ES (``cma.CMAEvolutionStrategy``, bounds [0, 1],
   ``popsize``, ``sigma``) starts at the base design;
2. every candidate x of a generation is a design φ(x); a fixed-design PPO run
   (:class:`tentacle_codesign.training.Run`, method ``fixed``) trains a policy for it on
   ``candidate_steps`` environment steps in ``RUN_DIR/candidates/gGG_cKK``;
3. its fitness is the run's final distance, the deterministic policy on the exact model
   of that design (m; lower is better), told to CMA-ES;
4. after ``generations`` generations the best candidate's ``design.yaml``, ``policy.pt``
   and ``metrics.json`` are copied to RUN_DIR (so ``evaluate`` and ``export`` take it like
   any run; ``metrics.json`` then counts the environment steps and seconds of the whole
   search), with ``cmaes.json``, ``summary.md`` and ``cmaes.png``.

CMA-ES with a fixed seed asks the same candidates again after the same tells, so repeating
the command reuses every finished candidate run (an interrupted one is resumed).
"""
from __future__ import annotations

import copy
import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np

from .design_space import DesignSpace
from .method import OuterLoop
from .training import Run, RunConfig, same_config
from tentacle_model import TendonDesign
from tentacle_model.checks import check_number
from .config_fields import check_fields


@dataclasses.dataclass
class CMAESConfig:
    """popsize >= 2 candidates per generation, generations >= 1, sigma > 0 (unit box),
    candidate_steps >= 1 PPO environment steps per candidate."""

    popsize: int = 6
    generations: int = 4
    sigma: float = 0.2
    candidate_steps: int = 50_000

    def __post_init__(self):
        for name, least in (("popsize", 2), ("generations", 1), ("candidate_steps", 1)):
            check_number(f"cmaes.{name}", getattr(self, name), int, minimum=least)
        check_number("cmaes.sigma", self.sigma, positive=True)

    @classmethod
    def from_dict(cls, data: dict) -> "CMAESConfig":
        check_fields(cls, data, "cmaes")
        return cls(**data)


def _candidate(run_cfg: RunConfig, design_path: Path, run_dir: Path, log) -> dict:
    cfg = dataclasses.replace(run_cfg, design=str(design_path))
    metrics_path = run_dir / "metrics.json"
    if metrics_path.exists():
        return json.loads(metrics_path.read_text())
    run = Run(cfg, run_dir, log=lambda s: None)
    run.train(resume=run.checkpoint_path.exists())
    return json.loads(metrics_path.read_text())


def parse_config(config: dict) -> tuple[RunConfig, CMAESConfig]:
    """A baseline (c) config mapping: RunConfig fields (``method`` and ``budget_steps`` ignored:
    each candidate trains ``fixed`` on ``cmaes.candidate_steps``) plus ``cmaes:``."""
    data = copy.deepcopy(config)
    cm = CMAESConfig.from_dict(data.pop("cmaes", None) or {})
    data.pop("budget_steps", None)
    data.update(method="fixed", budget_steps=cm.candidate_steps)
    return RunConfig.from_dict(data), cm


def same_run(stored: dict, config: dict) -> bool:
    """Whether a finished run's ``cmaes.json`` (``stored``) is a run of the config mapping."""
    run_cfg, cm = parse_config(config)
    return stored.get("cmaes") == dataclasses.asdict(cm) and same_config(stored["config"], run_cfg)


def run_cmaes(config: dict, run_dir: str | Path, log=print) -> dict:
    """Baseline (c) from a config mapping (:func:`parse_config`)."""
    run_cfg, cm = parse_config(config)
    base = TendonDesign.from_yaml(run_cfg.design)
    space = DesignSpace(base, run_cfg.bounds, run_cfg.free)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    import cma  # here, not at the top: it takes 2 s to import, and most processes never search

    es = cma.CMAEvolutionStrategy(space.to_unit(), cm.sigma, {"bounds": [0.0, 1.0], "popsize": cm.popsize,
                                                               "seed": run_cfg.seed + 1, "verbose": -9})
    generations, best = [], None
    for g in range(cm.generations):
        xs = es.ask()
        fitness = []
        for k, x in enumerate(xs):
            cdir = run_dir / "candidates" / f"g{g:02d}_c{k:02d}"
            cdir.mkdir(parents=True, exist_ok=True)
            space.decode_unit(x).to_yaml(cdir / "design_start.yaml", meta={"generation": g, "candidate": k})
            m = _candidate(run_cfg, cdir / "design_start.yaml", cdir, log)
            d = m["evaluation"]["mean_final_distance_mm"] / 1e3
            fitness.append(d)
            if best is None or d < best[0]:
                best = (d, cdir)
        es.tell(xs, fitness)
        generations.append({"generation": g, "final_distance_mm": [f * 1e3 for f in fitness],
                            "best_so_far_mm": best[0] * 1e3})
        log(f"generation {g + 1}/{cm.generations}: best {min(fitness) * 1e3:.2f} mm, "
            f"best so far {best[0] * 1e3:.2f} mm ({best[1].name})")
    for name in ("design.yaml", "policy.pt", "metrics.json", "learning_curve.png"):
        shutil.copyfile(best[1] / name, run_dir / name)
    metrics = json.loads((run_dir / "metrics.json").read_text())
    candidates = [json.loads((p / "metrics.json").read_text()) for p in sorted((run_dir / "candidates").iterdir())
                  if (p / "metrics.json").exists()]
    env_steps = sum(m["env_steps"] for m in candidates)
    # RUN_DIR/metrics.json is the best candidate's, with the cost of the whole search
    metrics.update(method="cmaes", best_candidate=best[1].name, env_steps=env_steps,
                   train_seconds=sum(m["train_seconds"] for m in candidates))
    (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=1))
    result = {"method": "cmaes", "cmaes": dataclasses.asdict(cm), "config": run_cfg.to_dict(),
              "generations": generations, "best_candidate": best[1].name, "best_final_distance_mm": best[0] * 1e3,
              "total_env_steps": env_steps, "best_design": metrics["design"]}
    (run_dir / "cmaes.json").write_text(json.dumps(result, indent=1))
    _plot(generations, run_dir / "cmaes.png")
    (run_dir / "summary.md").write_text(
        f"# Baseline (c): CMA-ES over the design, a policy per candidate\n\n"
        f"- free: {', '.join(run_cfg.free)}; popsize {cm.popsize}, {cm.generations} generations, "
        f"{cm.candidate_steps:,} PPO steps per candidate ({env_steps:,} in all), seed {run_cfg.seed}\n"
        f"- best candidate {best[1].name}: final distance on the true model **{best[0] * 1e3:.2f} mm** "
        f"(its design and policy are `design.yaml`, `policy.pt` here)\n\n"
        "| generation | best, mm | median, mm | best so far, mm |\n|---:|---:|---:|---:|\n"
        + "".join(f"| {g['generation'] + 1} | {min(g['final_distance_mm']):.2f} | "
                  f"{np.median(g['final_distance_mm']):.2f} | {g['best_so_far_mm']:.2f} |\n" for g in generations)
        + "\n![cmaes](cmaes.png)\n")
    log(f"best final distance on the true model {best[0] * 1e3:.2f} mm; wrote {run_dir}")
    return result


def _plot(generations: list, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    for g in generations:
        ax.semilogy([g["generation"] + 1] * len(g["final_distance_mm"]), g["final_distance_mm"], "o", color="0.6", ms=4)
    ax.semilogy([g["generation"] + 1 for g in generations], [g["best_so_far_mm"] for g in generations], "-k",
                label="best so far")
    ax.set(xlabel="generation", ylabel="final distance, mm (true model)", title="baseline (c): CMA-ES")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


class CMAES(OuterLoop):
    """Baseline (c) in the method registry (``tentacle-codesign cmaes``, a sweep's ``cmaes`` job)."""

    name = "cmaes"
    record = "cmaes.json"
    parse = staticmethod(parse_config)
    run = staticmethod(run_cmaes)
    same_run = staticmethod(same_run)

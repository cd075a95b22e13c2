"""The paper's experiments as one command each, writing markdown, PNG and JSON to a run directory.

E2, goal reaching via online hardware updates (paper Sec. IV-A and V-A):

1. stage 1 co-designs the parameters that need re-fabrication (``stage1.free``) and a
   policy for the first goal (paper (0.13, 0.3));
2. stage 2 freezes everything stage 1 produced except the pre-elongations l_pre (the
   lead-screw sliders) and co-designs those and a new policy for the second goal
   (paper (0.16, −0.08)), starting from stage 1's design.

Each stage is an ordinary training run (:class:`tentacle_codesign.training.Run`) in
``RUN_DIR/stage1`` and ``RUN_DIR/stage2``; a finished stage is reused and an interrupted
one resumed when the command is repeated. Reported distances are the deterministic policy
on the exact model of the stage's design, read back from its YAML.
"""
from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import torch

from tentacle_model import TendonDesign, forward_kinematics, solve

from . import registry
from .design_space import design_tensors
from .env import TentacleReachEnv, paper_goal_to_base, rollout
from .sweep import Job, run_sweep
from .robust import as_built
from .training import Run, RunConfig, load_config, load_policy, same_config

#: E2's config fields besides the config sections of the methods it can run (:func:`e2_keys`)
E2_FIELDS = {"experiment", "method", "design", "seed", "num_envs", "checkpoint_every", "task", "ppo", "stages",
             "bounds", "by_method", "stage1", "stage2", "paper_result_mm", "notes"}
STAGE_KEYS = {"paper_goal", "free", "budget_steps"}


def _sections(methods) -> set:
    """The config sections (``direct``, ``cmaes``, ...) of the registered methods named."""
    return {s.section for s in registry.methods() if s.name in methods and s.section is not None}


def e2_methods() -> tuple[str, ...]:
    """The methods E2 can run: it co-designs, so the inner methods whose runs move their design."""
    return tuple(s.name for s in registry.methods("inner") if s.moves_design)


def e2_keys() -> set:
    return E2_FIELDS | _sections(e2_methods())


def _check_experiment(cfg: dict, experiment: str, known: set) -> None:
    """Every experiment config: only known fields, and meant for this experiment."""
    unknown = sorted(set(cfg) - known)
    if unknown:
        raise ValueError(f"config: unknown field(s) {unknown}; known fields are {sorted(known)}")
    if cfg.get("experiment") != experiment:
        raise ValueError(f"experiment: this config is for {cfg.get('experiment')!r}, not {experiment!r}")


def _check_e2(cfg: dict) -> dict:
    _check_experiment(cfg, "e2", e2_keys())
    for name in ("stage1", "stage2"):
        stage = cfg.get(name)
        if not isinstance(stage, dict):
            raise ValueError(f"{name}: required mapping with paper_goal, free, budget_steps")
        bad = sorted(set(stage) - STAGE_KEYS)
        missing = sorted(STAGE_KEYS - set(stage))
        if bad or missing:
            raise ValueError(f"{name}: unknown field(s) {bad} / missing {missing}; fields are {sorted(STAGE_KEYS)}")
    if list(cfg["stage2"]["free"]) != ["pre_elongation"]:
        raise ValueError("stage2.free: E2's second stage frees only the pre-elongations: [pre_elongation]")
    if "pre_elongation" in cfg["stage1"]["free"]:
        raise ValueError("stage1.free: the pre-elongations belong to stage 2 (leave them out of stage 1)")
    return cfg


BUILDS = 1000   # builds per as-built evaluation in the E1 and E2 reports


def run_keys() -> tuple[str, ...]:
    """The fields of an experiment config that every run gets: the shared ones and the sections
    every run records (registry ``always_recorded``: direct's, morph's); :func:`_method_data`
    adds a method's own section."""
    recorded = tuple(s.section for s in registry.methods("inner") if s.always_recorded)
    return ("design", "free", "seed", "num_envs", "budget_steps", "checkpoint_every", "task", "ppo", *recorded,
            "stages", "bounds", "threads")


def _override(cfg: dict, threads: int | None, seed: int | None) -> None:
    """Command-line overrides of an experiment config's torch thread count and seed."""
    if threads is not None:
        cfg["threads"] = int(threads)
    if seed is not None:
        cfg["seed"] = int(seed)


def _method_data(cfg: dict, method: str) -> dict:
    """An experiment config's run fields for one method: the shared ones (:func:`run_keys`;
    ``stages`` only for the methods whose runs move a design), the method's own config section
    (``cmaes`` for baseline (c)), then that method's ``by_method`` entries merged in."""
    spec = registry.get(method)
    data = {k: copy.deepcopy(cfg[k]) for k in run_keys() if k in cfg and (k != "stages" or spec.moves_design)}
    if spec.section is not None and not spec.always_recorded:
        data[spec.section] = copy.deepcopy(cfg.get(spec.section) or {})
    for key, value in (cfg.get("by_method") or {}).get(method, {}).items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    data["method"] = method
    return data


def _stage_config(cfg: dict, method: str, stage: str, design: str) -> RunConfig:
    data = _method_data(cfg, method)
    s = cfg[stage]
    data.update(design=design, free=list(s["free"]), budget_steps=s["budget_steps"])
    data["task"] = {**(data.get("task") or {}), "paper_goal": list(s["paper_goal"])}
    return RunConfig.from_dict(data)


def _run_stage(config: RunConfig, run_dir: Path, log) -> dict:
    """Train a stage (or reuse a finished one / resume an interrupted one); its metrics."""
    metrics_path = run_dir / "metrics.json"
    if metrics_path.exists():
        metrics = json.loads(metrics_path.read_text())
        if not same_config(metrics["config"], config):
            raise ValueError(f"--run-dir: {run_dir} holds a finished stage with a different configuration; "
                             "use a new --run-dir")
        log(f"{run_dir.name}: finished earlier, reusing it")
        return metrics
    run = Run(config, run_dir, log=lambda s: log(f"{run_dir.name}: {s}"))
    run.train(resume=run.checkpoint_path.exists())
    return json.loads(metrics_path.read_text())


@torch.no_grad()
def final_state(run_dir: Path) -> dict:
    """The deterministic policy rolled out on the exact model of the stage's design: final
    joint angles (N,) rad, winch angles (M,) rad, tip (2,) m and the tip path (T + 1, 2) m."""
    design = TendonDesign.from_yaml(run_dir / "design.yaml")
    agent, task, _ = load_policy(run_dir / "policy.pt")
    env = TentacleReachEnv(design, task, num_envs=1)
    start = env.initial_state()
    out = rollout(design_tensors(design), task, lambda o: agent(o).double(), start["goal"], start["winch_angles"])
    wa = out["winch_angles"][-1, 0].numpy()
    return {"design": design, "goal": np.array(task.goal), "winch_angles": wa,
            "joint_angles": solve(design, wa).joint_angles, "tip": out["end_effector"][-1, 0].numpy(),
            "tip_path": out["end_effector"][:, 0].numpy()}


def _plot_e2(states: dict, histories: dict, path: Path, method: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(14, 4.4))
    for a, (stage, st), color in zip(ax[:2], states.items(), ("tab:blue", "tab:orange")):
        d = st["design"]
        pts = forward_kinematics(st["joint_angles"], d.link_lengths)
        straight = forward_kinematics(np.zeros(d.num_joints), d.link_lengths)
        a.plot(straight[:, 0], straight[:, 1], ":", color="0.6", label="straight chain")
        a.plot(st["tip_path"][:, 0], st["tip_path"][:, 1], "-", color="0.5", lw=0.8, label="tip path")
        a.plot(pts[:, 0], pts[:, 1], "-o", color=color, lw=3, ms=5, label="final pose (true model)")
        a.plot(*st["goal"], "*", color="gold", mec="k", ms=15, label="goal")
        dist = np.linalg.norm(st["tip"] - st["goal"]) * 1e3
        a.set_title(f"{stage}: final distance {dist:.2f} mm", fontsize=10)
        a.set_aspect("equal", adjustable="datalim")
        a.grid(alpha=0.3)
        a.set_xlabel("x (m), base frame")
        a.set_ylabel("y (m)")
        a.legend(fontsize=7, loc="best")
    for (stage, hist), color in zip(histories.items(), ("tab:blue", "tab:orange")):
        steps = [h["global_step"] for h in hist if "design_final_distance" in h]
        dist = [h["design_final_distance"] * 1e3 for h in hist if "design_final_distance" in h]
        ax[2].semilogy(steps, dist, color=color, label=f"{stage}: deterministic policy, true model")
        ax[2].semilogy([h["global_step"] for h in hist], [h.get("final_distance", np.nan) * 1e3 for h in hist],
                       color=color, alpha=0.35, lw=0.8, label=f"{stage}: training episodes")
    ax[2].axhline(2.0, color="k", ls=":", lw=0.8, label="2 mm bonus radius")
    ax[2].set(xlabel="environment steps (per stage)", ylabel="final distance, mm", title=f"learning curves ({method})")
    ax[2].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run_e2(config_path: str | Path, run_dir: str | Path, method: str | None = None, log=print,
           threads: int | None = None, seed: int | None = None, builds: int = BUILDS) -> dict:
    """Run E2 (see the module docstring); writes report.md, e2.png and results.json in run_dir.
    ``threads`` and ``seed`` override the config's (torch thread count, default 1; seed)."""
    cfg = _check_e2(load_config(config_path))
    _override(cfg, threads, seed)
    method = method or cfg.get("method")
    if method not in e2_methods():
        raise ValueError(f"method: E2 co-designs, so it must be one of {e2_methods()}, got {method!r}")
    if int(builds) < 0:
        raise ValueError(f"--builds: must be >= 0, got {builds}")
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    stage1 = _stage_config(cfg, method, "stage1", cfg["design"])
    m1 = _run_stage(stage1, run_dir / "stage1", log)
    stage2 = _stage_config(cfg, method, "stage2", str(run_dir / "stage1" / "design.yaml"))
    m2 = _run_stage(stage2, run_dir / "stage2", log)

    d0 = TendonDesign.from_yaml(cfg["design"])
    d1 = TendonDesign.from_yaml(run_dir / "stage1" / "design.yaml")
    d2 = TendonDesign.from_yaml(run_dir / "stage2" / "design.yaml")
    frozen = {f: bool(np.array_equal(getattr(d1, f), getattr(d2, f)))
              for f in ("flexion_radii", "link_lengths", "winch_radii", "extension_radius", "stiffness")}
    if not all(frozen.values()):
        raise RuntimeError(f"stage 2 changed frozen fields: {frozen}")
    states = {"stage 1": final_state(run_dir / "stage1"), "stage 2": final_state(run_dir / "stage2")}
    _plot_e2(states, {"stage 1": m1["history"], "stage 2": m2["history"]}, run_dir / "e2.png", method)
    paper = cfg.get("paper_result_mm") or {}
    stages = []
    for name, key, m in (("stage 1", "stage1", m1), ("stage 2", "stage2", m2)):
        ev = m["evaluation"]
        agent, task, _ = load_policy(run_dir / key / "policy.pt")
        built = (as_built(agent, TendonDesign.from_yaml(run_dir / key / "design.yaml"), task, builds, seed=int(key[-1]))
                 if builds else None)
        stages.append({"as_built": built, "stage": key, "paper_goal": list(cfg[key]["paper_goal"]),
                       "goal_base_frame_m": list(paper_goal_to_base(*cfg[key]["paper_goal"])),
                       "free": list(cfg[key]["free"]), "env_steps": m["env_steps"], "train_seconds": m["train_seconds"],
                       "final_distance_mm": ev["mean_final_distance_mm"], "success": ev["success_rate"] > 0,
                       "paper_final_distance_mm": paper.get(key), "design": m["design"]})
    results = {"experiment": "e2", "method": method, "config_file": str(config_path), "stages": stages,
               "frozen_in_stage2": frozen, "initial_design": d0.to_dict(), "seed": cfg.get("seed", 0), "builds": int(builds),
               "threads": stage1.threads}
    (run_dir / "results.json").write_text(json.dumps(results, indent=1))
    (run_dir / "report.md").write_text(_e2_markdown(results, cfg, d0, d1, d2))
    for s in stages:
        log(f"{s['stage']}: final distance on the true model {s['final_distance_mm']:.2f} mm "
            f"(paper {s['paper_final_distance_mm']} mm)")
    log(f"wrote {run_dir / 'report.md'}")
    return results


def _mm(x) -> str:
    return "[" + ", ".join(f"{v * 1e3:.2f}" for v in np.ravel(x)) + "]"


def _e2_markdown(results: dict, cfg: dict, d0, d1, d2) -> str:
    rows = "\n".join(
        f"| {s['stage'][-1]} | ({s['paper_goal'][0]:g}, {s['paper_goal'][1]:g}) | "
        f"({s['goal_base_frame_m'][0]:g}, {s['goal_base_frame_m'][1]:g}) | {', '.join(s['free'])} | "
        f"{s['env_steps']:,} | {s['train_seconds']:.0f} s | **{s['final_distance_mm']:.2f} mm** | "
        f"{s['paper_final_distance_mm']} mm | " + (" | ".join(_cell('built', s['as_built'][k]) for k in
                                                             ("built", "sensed", "floor")) if s["as_built"] else "– | – | –")
        + " |" for s in results["stages"])
    design_rows = "\n".join(
        f"| {label} | {_mm(d.flexion_radii[0])} / {_mm(d.flexion_radii[1])} | {_mm(d.link_lengths)} | "
        f"{_mm(d.pre_elongation)} |" for label, d in (("initial", d0), ("after stage 1", d1), ("after stage 2", d2)))
    notes = cfg.get("notes", "").strip()
    return f"""# E2: goal reaching via online hardware updates ({results['method']})

Config `{results['config_file']}`, seed {results['seed']}, {results.get('threads', 1)} torch thread(s). Stage 1 co-designs the
parameters that need re-fabrication and a policy for the first goal; stage 2 keeps them
(frozen: {', '.join(f for f, v in results['frozen_in_stage2'].items() if v)}) and co-designs
only the pre-elongations and a new policy for the second goal. Distances: the deterministic
policy on the exact model of the stage's design (`stageK/design.yaml`), never a proxy.

| stage | goal, paper (a, b) m | goal, base frame (x, y) m | free | env steps | training | final distance | paper (simulation) | as built, median / p95 mm | as built + rig sensing | build floor |
|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|
{rows}

*As built*: the stage's policy on {results['builds']} fresh builds of its design (every pulley radius and link
length within ±0.1 mm, every pre-elongation within ±0.2 mm, uniform); *+ rig sensing*: sensed as
the rig senses (`robust.RIG_SENSING`); *build floor*: the closest each build's exact model gets
to the goal over the whole winch range (`floor.reach_floor`).

## Designs (mm)

| | R^F winch 1 / winch 2 | L | l_pre |
|---|---|---|---|
{design_rows}

{notes}

![E2](e2.png)

Stage directories: `stage1/`, `stage2/` (each a full training run: `summary.md`,
`metrics.json`, `design.yaml`, `policy.pt`; export one with
`tentacle-codesign export RUN_DIR/stage2 --name NAME --pitch MM_PER_TURN`).
"""


# -- E1: one co-designed run per goal (and the fixed-design baseline), as a local process sweep

#: E1's config fields besides the config sections of the registered methods (:func:`e1_keys`)
E1_FIELDS = {"experiment", "method", "baselines", "design", "free", "seed", "num_envs", "budget_steps", "threads",
             "checkpoint_every", "task", "ppo", "stages", "by_method", "bounds", "paper_goals", "paper_result_mm",
             "notes"}


def e1_keys() -> set:
    """E1 runs any registered method, so it takes every method's section."""
    return E1_FIELDS | _sections(registry.names())


def _e1_methods(cfg: dict) -> list[str]:
    """E1's methods: the co-design method, then the baselines."""
    return [cfg.get("method", "direct")] + list(cfg.get("baselines") or [])


def e1_runs(cfg: dict) -> dict[str, Job]:
    """The sweep of E1: ``goalK_METHOD`` -> its job (K from 1). A method is any registered one: a
    training method, or an outer loop such as ``cmaes``, baseline (c) (config section ``cmaes:``)."""
    _check_experiment(cfg, "e1", e1_keys())
    goals = cfg.get("paper_goals")
    if not isinstance(goals, list) or not goals:
        raise ValueError("paper_goals: required list of [a, b] goals in the paper's coordinates, m")
    methods = _e1_methods(cfg)
    bad = [m for m in methods if registry.find(m) is None]
    if bad or len(set(methods)) != len(methods):
        raise ValueError(f"method, baselines: distinct names from {list(registry.names())}, got {methods}")
    runs = {}
    for k, goal in enumerate(goals, 1):
        for method in methods:
            data = _method_data(cfg, method)
            data["task"] = {**(data.get("task") or {}), "paper_goal": list(goal)}
            runs[f"goal{k}_{method}"] = Job.of(data)
    return runs


def run_e1(config_path: str | Path, run_dir: str | Path, jobs: int = 1, log=print, ray_address: str | None = None,
           threads: int | None = None, seed: int | None = None, builds: int = BUILDS) -> dict:
    """Run E1 (all goals, the co-design method and the baselines) as a sweep (local processes, or
    Ray tasks at ``ray_address``; :mod:`tentacle_codesign.sweep`) and write report.md, e1.png,
    results.json. ``builds``: builds per as-built evaluation (0: no as-built columns)."""
    if int(builds) < 0:
        raise ValueError(f"--builds: must be >= 0, got {builds}")
    cfg = load_config(config_path)
    _override(cfg, threads, seed)
    runs = e1_runs(cfg)
    run_dir = Path(run_dir)
    metrics = run_sweep(runs, run_dir, jobs, log, ray_address=ray_address)
    methods = _e1_methods(cfg)
    goals = cfg["paper_goals"]
    table = []
    for k, goal in enumerate(goals, 1):
        row = {"goal": k, "paper_goal": list(goal), "goal_base_frame_m": list(paper_goal_to_base(*goal))}
        for m in methods:
            mt = metrics[f"goal{k}_{m}"]
            row[m] = mt["evaluation"]["mean_final_distance_mm"]
            row[f"{m}_seconds"] = mt["train_seconds"]
            refine = (mt.get("stages") or {}).get("refine")
            if refine is not None:   # the same deterministic rollout, before the design refinement
                row[f"{m}_before_refine"] = refine["rms_final_distance_before_m"] * 1e3
            agent, task, _ = load_policy(run_dir / f"goal{k}_{m}" / "policy.pt")
            design = TendonDesign.from_yaml(run_dir / f"goal{k}_{m}" / "design.yaml")
            if builds:
                row.update({f"{m}_{key}": value for key, value in as_built(agent, design, task, builds, seed=k).items()})
        table.append(row)
    summary = {m: {"mean_final_distance_mm": float(np.mean([r[m] for r in table])),
                   "median_final_distance_mm": float(np.median([r[m] for r in table])),
                   "max_final_distance_mm": float(np.max([r[m] for r in table])),
                   "goals_within_2mm": int(sum(r[m] < 2.0 for r in table)),
                   "mean_seconds_per_goal": float(np.mean([r[f"{m}_seconds"] for r in table])),
                   **(_built_summary(table, m) if builds else {})}
               for m in methods}
    results = {"experiment": "e1", "config_file": str(config_path), "methods": methods, "goals": table,
               "summary": summary, "paper_result_mm": cfg.get("paper_result_mm"), "seed": cfg.get("seed", 0),
               "threads": cfg.get("threads", 1), "builds": int(builds)}
    _e1_report(run_dir, config_path, cfg, results, metrics, builds)
    log(f"wrote {run_dir / 'report.md'}")
    return results


def _built_summary(table: list, m: str) -> dict:
    """Method ``m``'s as-built figures over E1's goals, and how many goals meet issue 11's targets."""
    return {"built_median_of_medians_mm": float(np.median([r[f"{m}_built"]["median_mm"] for r in table])),
            "sensed_median_of_medians_mm": float(np.median([r[f"{m}_sensed"]["median_mm"] for r in table])),
            "goals_meeting_build_targets": int(sum(r[f"{m}_built"]["median_mm"] <= 0.5
                                                   and r[f"{m}_built"]["p95_mm"] <= 2.0
                                                   and r[f"{m}_sensed"]["median_mm"] <= 1.0 for r in table))}


def _e1_report(run_dir: Path, config_path, cfg: dict, results: dict, metrics: dict, builds: int) -> None:
    table, methods, goals, summary = results["goals"], results["methods"], cfg["paper_goals"], results["summary"]
    (run_dir / "results.json").write_text(json.dumps(results, indent=1))
    _plot_e1(run_dir, table, methods, metrics)
    cols = []   # (header, row key, format)
    for m in methods:
        if f"{m}_before_refine" in table[0]:
            cols.append((f"{m} before refinement, mm", f"{m}_before_refine", "{:.2f}"))
        cols.append((f"{m}, mm", m, "{:.3f}"))
        if builds:
            cols += [(f"{m} as built, median / p95 mm", f"{m}_built", "built"),
                     (f"{m} as built + rig sensing, median / p95 mm", f"{m}_sensed", "built"),
                     (f"{m} build floor, median / p95 mm", f"{m}_floor", "built")]
        cols.append((f"{m}, s", f"{m}_seconds", "{:.0f}"))
    head = "| goal | paper (a, b) | base (x, y) | " + " | ".join(c[0] for c in cols) + " |"
    sep = "|---:|---|---|" + "---:|" * len(cols)
    rows = "\n".join(f"| {r['goal']} | ({r['paper_goal'][0]:g}, {r['paper_goal'][1]:g}) | "
                     f"({r['goal_base_frame_m'][0]:g}, {r['goal_base_frame_m'][1]:g}) | "
                     + " | ".join(_cell(c[2], r[c[1]]) for c in cols) + " |" for r in table)
    built = lambda v: ("" if not builds else  # noqa: E731
                       f"; as built (median over goals of the median) {v['built_median_of_medians_mm']:.2f} mm, "
                       f"with the rig's sensing {v['sensed_median_of_medians_mm']:.2f} mm; "
                       f"{v['goals_meeting_build_targets']}/{len(goals)} goals meet median ≤ 0.5 mm, p95 ≤ 2 mm as "
                       f"built and median ≤ 1 mm with the sensing")
    lines = "\n".join(f"- {m}: mean {v['mean_final_distance_mm']:.3f} mm, median {v['median_final_distance_mm']:.3f} mm, "
                      f"max {v['max_final_distance_mm']:.3f} mm; {v['goals_within_2mm']}/{len(goals)} goals within 2 mm; "
                      f"{v['mean_seconds_per_goal']:.0f} s of one core per goal{built(v)}" for m, v in summary.items())
    as_built_text = ("" if not builds else
        f"*As built*: the same policy on {builds} fresh builds of the design with every pulley radius and link "
        f"length off by up to ±0.1 mm and every pre-elongation by up to ±0.2 mm (uniform; "
        f"`robust.build_evaluation`): what a simulated precision is worth at a printer's and a slider's "
        f"tolerance; *+ rig sensing*: the same builds sensed as the rig senses (`robust.RIG_SENSING`: joint "
        f"noise 1 mrad, tip noise 0.2 mm per axis, winch noise 0.5 mrad, servo error ±0.01 rad, a camera lag "
        f"of up to 10 % of the step); *build floor*: the closest each build's exact model brings the tip to "
        f"the goal over the whole winch range (`floor.reach_floor`), what the design loses before any "
        f"policy. ")
    (run_dir / "report.md").write_text(
        f"# E1: goal reaching via re-fabrication\n\nConfig `{config_path}`, seed {results['seed']}, "
        f"{results['threads']} torch thread(s); one run per goal and method "
        f"(`goalK_METHOD/`), final distances of the deterministic policy on the exact model of each run's "
        f"design (read back from its YAML); seconds are each run's training time on one core. "
        f"Paper: {cfg.get('paper_result_mm')} mm mean (simulation), the initial design reaching 1 of 9 goals. "
        f"{as_built_text}*Before refinement*: "
        f"the refinement's starting value, the rms final distance over its rollouts (the exact design for a "
        f"fixed goal; `stages.refine_batch` builds when the task has fabrication tolerances)."
        f"\n\n{head}\n{sep}\n{rows}\n\n{lines}\n\n![E1](e1.png)\n")


def _cell(fmt: str, value) -> str:
    if fmt == "built":
        return f"{value['median_mm']:.2f} / {value['p95_mm']:.2f}"
    return fmt.format(value)


def _plot_e1(run_dir: Path, table: list, methods: list, metrics: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(16, 4.5))
    colors = plt.cm.tab10(np.arange(len(table)) % 10)
    for r, color in zip(table, colors):
        st = final_state(run_dir / f"goal{r['goal']}_{methods[0]}")
        pts = forward_kinematics(st["joint_angles"], st["design"].link_lengths)
        ax[0].plot(pts[:, 0], pts[:, 1], "-o", color=color, lw=2, ms=3)
        ax[0].plot(*st["goal"], "*", color=color, mec="k", ms=12)
    ax[0].set(title=f"{methods[0]}: each goal's design at its final pose (true model)", xlabel="x (m), base frame",
              ylabel="y (m)")
    ax[0].set_aspect("equal", adjustable="datalim")
    ax[0].grid(alpha=0.3)
    width = 0.8 / len(methods)
    for i, m in enumerate(methods):
        ax[1].bar(np.arange(len(table)) + 1 + i * width, [r[m] for r in table], width, label=m)
    ax[1].axhline(2.0, color="k", ls=":", lw=0.8, label="2 mm")
    ax[1].set_yscale("log")
    ax[1].set(xlabel="goal", ylabel="final distance, mm", title="final distance per goal")
    ax[1].legend(fontsize=8)
    # the paper's rewards figure: mean training episode return per goal (solid: first method)
    for r, color in zip(table, colors):
        for m, ls in zip(methods, ("-", "--", ":")):
            h = metrics[f"goal{r['goal']}_{m}"]["history"]
            ax[2].plot([x["global_step"] for x in h], [x["episode_return"] for x in h], ls, color=color, lw=1,
                       label=f"goal {r['goal']}" if m == methods[0] else None)
    ax[2].set(xlabel="environment steps", ylabel="mean training episode return",
              title="returns (" + ", ".join(f"{m} {ls}" for m, ls in zip(methods, ("solid", "dashed", "dotted"))) + ")")
    ax[2].set_yscale("symlog", linthresh=1e-2)
    ax[2].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(run_dir / "e1.png", dpi=100)
    plt.close(fig)


# -- manifold analysis (paper Sec. V-C): initial vs optimised designs

MANIFOLD_KEYS = {"experiment", "designs", "num_actions", "max_iter", "seed", "winch_angles", "notes"}


def run_manifold(config_path: str | Path, run_dir: str | Path, log=print) -> dict:
    """For each design of the config: the paper's SLSQP-from-a-random-start error against the
    exact model (:func:`tentacle_model.baseline.manifold_error`), its energy-manifold slice at
    ``winch_angles`` and its workspace; writes report.md, PNGs and results.json."""
    import time

    from tentacle_model.baseline import manifold_error
    from tentacle_model.plots import plot_energy_manifold, plot_workspace

    cfg = load_config(config_path)
    _check_experiment(cfg, "manifold", MANIFOLD_KEYS)
    designs = cfg.get("designs")
    if not isinstance(designs, dict) or not designs:
        raise ValueError("designs: required mapping label -> design YAML")
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    rows = {}
    for label, path in designs.items():
        design = TendonDesign.from_yaml(path)
        t0 = time.perf_counter()
        res = manifold_error(design, num_actions=int(cfg.get("num_actions", 100)),
                             max_iter=int(cfg.get("max_iter", 500)), seed=int(cfg.get("seed", 0)))
        res["total_time_s"] = time.perf_counter() - t0
        wa = np.asarray(cfg.get("winch_angles", [2.0] * design.num_winches), dtype=np.float64)
        plot_energy_manifold(design, wa, run_dir / f"manifold_{label}.png")
        plot_workspace(design, run_dir / f"workspace_{label}.png", samples_per_winch=120)
        rows[label] = {"design_file": str(path), "digest": design.digest(), **res}
        log(f"{label}: SLSQP mean |joint error| {res['mean_abs_error']:.3f} rad, "
            f"{100 * res['fraction_wrong']:.0f} % of commands off by > 0.01 rad")
    results = {"experiment": "manifold", "config_file": str(config_path), "designs": rows,
               "winch_angles": cfg.get("winch_angles")}
    (run_dir / "results.json").write_text(json.dumps(results, indent=1))
    table = "\n".join(f"| {k} | `{r['design_file']}` | {r['mean_abs_error']:.3f} | {r['max_abs_error']:.3f} | "
                      f"{100 * r['fraction_wrong']:.0f} % | {100 * r['fraction_reported_success']:.0f} % | "
                      f"{1e3 * r['mean_time_s']:.1f} ms |" for k, r in rows.items())
    figs = "\n".join(f"![{k} manifold](manifold_{k}.png) ![{k} workspace](workspace_{k}.png)" for k in rows)
    (run_dir / "report.md").write_text(
        f"# Manifold analysis (paper Sec. V-C)\n\nConfig `{config_path}`. SLSQP on the paper's literal "
        f"problem (eqs. 5-7) from a random start, {cfg.get('max_iter', 500)} iterations, on "
        f"{cfg.get('num_actions', 100)} followable random commands, against the exact solver. The paper reports "
        f"mean errors 0.42 (initial) and 0.18 (optimised) without units.\n\n"
        "| design | file | mean abs joint error, rad | max, rad | commands off > 0.01 rad | SLSQP reported success "
        "| time per solve |\n|---|---|---:|---:|---:|---:|---:|\n"
        f"{table}\n\n{cfg.get('notes', '').strip()}\n\n{figs}\n")
    log(f"wrote {run_dir / 'report.md'}")
    return results

"""Training runs: configuration, the loop (fixed design, direct co-design, MORPH: any inner method
of :mod:`tentacle_codesign.registry`), checkpoints, evaluation on the true model and the run directory.

A run directory holds

- ``config.json``: the resolved run configuration (what a resume must match);
- ``checkpoint.pt``: policy, optimiser, design parameters and their optimiser, environment
  and RNG state, history; written every ``checkpoint_every`` updates, on Ctrl-C and at the end;
- at the end: ``design.yaml`` (the design, :meth:`TendonDesign.to_yaml`), ``policy.pt``
  (:func:`save_policy`), ``metrics.json``, ``summary.md``, ``learning_curve.png``.

Final numbers always come from the deterministic policy on the exact model with the
explicit, validated design read back from its YAML form.
"""
from __future__ import annotations

import dataclasses
import json
import os
import random
import time
from pathlib import Path

import numpy as np
import torch
import yaml

from tentacle_model import TendonDesign
from tentacle_model.checks import check_number

from . import registry
from .design_space import DesignBounds, DesignSpace, design_tensors
from .direct import StagesConfig, refine_design, static_search
from .env import ReachConfig, TentacleReachEnv, paper_goal_to_base, rollout
from .ppo import PPO, Agent, PPOConfig
from .robust import build_evaluation, disk_evaluation, disk_points, refine_policy
from .config_fields import check_fields

#: PPO defaults for the reach (rewards are m², so scaled by 100: 0.1 m off is −1 per step).
REACH_PPO = {"num_steps": 30, "num_minibatches": 16, "update_epochs": 5, "learning_rate": 1e-3,
             "gamma": 0.95, "reward_scale": 100.0}


@dataclasses.dataclass
class RunConfig:
    """Everything a training run depends on (with the seed, it fixes the run).

    ``method`` is an inner method of :mod:`tentacle_codesign.registry`. ``sections`` holds the
    config sections the run records (:func:`registry.run_sections`: ``direct`` and ``morph``
    for every method, then the method's own), section name -> its dataclass, in that order; a
    mapping given there is parsed, a missing section takes its defaults. A method reads its
    section as an attribute, ``config.direct``."""

    method: str
    design: str                       # base design YAML (initial design; fixed fields)
    task: ReachConfig
    ppo: PPOConfig
    sections: dict = dataclasses.field(default_factory=dict)
    stages: StagesConfig = dataclasses.field(default_factory=StagesConfig)
    free: tuple = ("flexion_radii", "pre_elongation", "link_lengths")
    bounds: DesignBounds = dataclasses.field(default_factory=DesignBounds)
    seed: int = 0
    budget_steps: int = 1_000_000     # environment steps
    num_envs: int = 512
    checkpoint_every: int = 10        # updates
    eval_episodes: int = 1            # >1 only matters with random goals or initial states
    # torch CPU threads: part of the result (a float sum's order follows the thread split), so it
    # is fixed by the config, whatever the machine's core count or OMP_NUM_THREADS
    threads: int = 1
    # a goal disk only: also evaluate on this many fresh goals and the paper's 20 goals × 10
    # executions, each beside its floor (robust.disk_evaluation; about a minute per 1,000); 0: not
    fresh_eval_goals: int = 0

    def __post_init__(self):
        spec = registry.find(self.method)
        if spec is not None and spec.kind == "outer":
            raise ValueError(f"method: {self.method!r} is an outer loop over training runs, not a training method; "
                             f"run it with `tentacle-codesign {self.method}`")
        spec = registry.get(self.method, kind="inner")
        self.sections = self._build_sections(dict(self.sections))
        for name in ("budget_steps", "num_envs", "checkpoint_every", "eval_episodes", "threads"):
            setattr(self, name, check_number(name, getattr(self, name), int, minimum=1))
        self.fresh_eval_goals = check_number("fresh_eval_goals", self.fresh_eval_goals, int, minimum=0)
        self.free = tuple(self.free)
        if not spec.moves_design and self.stages.active:
            raise ValueError(f"stages: the static search and the refinements of the design move it; method "
                             f"{self.method!r} keeps it (policy_refine_steps with policy_refine_design_lr 0 is "
                             "allowed)")
        if self.stages.warm_start_builds > 0 and not any(v > 0 for v in self.task.build_tolerances.values()):
            raise ValueError("stages.warm_start_builds: builds need fabrication tolerances (task.radius_error, "
                             "length_error or pre_elongation_error > 0)")

    def _build_sections(self, given: dict) -> dict:
        """``sections`` in the recorded order, each section's dataclass (see the class docstring)."""
        recorded = registry.run_sections(self.method)
        for name in given:
            if name not in {s.section for s in recorded}:
                owner = next((s.name for s in registry.methods() if s.section == name), None)
                raise ValueError(f"{name}: " + (f"the config section of method {owner!r}; this run's method is "
                                                f"{self.method!r} (remove the section or set method: {owner})"
                                                if owner else "not a method's config section"))
        built = {}
        for s in recorded:
            value = given.get(s.section)
            built[s.section] = value if isinstance(value, s.config) else s.parse_section(value or {})
        return built

    def __getattr__(self, name: str):
        # only for names that are not fields: a method's section, config.direct
        sections = self.__dict__.get("sections") or {}
        if name in sections:
            return sections[name]
        raise AttributeError(f"RunConfig has no field or config section {name!r}")

    def to_dict(self) -> dict:
        return {"method": self.method, "design": str(self.design), "task": self.task.to_dict(),
                "ppo": dataclasses.asdict(self.ppo),
                **{name: registry.MethodSpec.section_dict(section) for name, section in self.sections.items()},
                "stages": dataclasses.asdict(self.stages),
                "free": list(self.free), "bounds": self.bounds.to_dict(), "seed": self.seed,
                "budget_steps": self.budget_steps, "num_envs": self.num_envs,
                "checkpoint_every": self.checkpoint_every, "eval_episodes": self.eval_episodes,
                "threads": self.threads, "fresh_eval_goals": self.fresh_eval_goals}

    @classmethod
    def from_dict(cls, data: dict) -> "RunConfig":
        """From a config file's mapping. ``task.paper_goal: [a, b]`` is the paper's
        coordinates, converted with :func:`paper_goal_to_base`; ``task.goal`` is our frame."""
        data = dict(data)
        # the methods' sections by their names (direct:, morph:, ...); RunConfig checks which belong
        named = [s.section for s in registry.methods("inner") if s.section is not None]
        sections = {name: data.pop(name) for name in named if name in data}
        check_fields(cls, data, "config", known={f.name for f in dataclasses.fields(cls)} - {"sections"})
        task = dict(data.pop("task", None) or {})
        if "paper_goal" in task:
            if "goal" in task:
                raise ValueError("task: give goal (base frame) or paper_goal (paper's coordinates), not both")
            pg = task.pop("paper_goal")
            if not (isinstance(pg, (list, tuple)) and len(pg) == 2):
                raise ValueError(f"task.paper_goal: must be [a, b] in m, got {pg!r}")
            task["goal"] = paper_goal_to_base(*pg)
        if "paper_goal_center" in task:
            task["goal_center"] = paper_goal_to_base(*task.pop("paper_goal_center"))
        if "method" not in data or "design" not in data:
            raise ValueError("config: method and design are required")
        return cls(task=ReachConfig.from_dict(task),
                   ppo=PPOConfig.from_dict({**REACH_PPO, **(data.pop("ppo", None) or {})}), sections=sections,
                   stages=StagesConfig.from_dict(data.pop("stages", None) or {}),
                   bounds=DesignBounds.from_dict(data.pop("bounds", None)), **data)


def progress_bar(done: int, total: int, width: int = 20) -> str:
    """``[#######.............]  35%``: a text bar that reads the same on a terminal and in a log."""
    filled = int(width * done / max(total, 1))
    return f"[{'#' * filled}{'.' * (width - filled)}] {100 * done / max(total, 1):3.0f}%"


def same_config(stored: dict, config: RunConfig) -> bool:
    """Whether a run written with configuration ``stored`` (its ``to_dict()``) is a run of
    ``config``. Fields added to the code since then take their defaults, so a finished run is
    not orphaned by a new option it never used; a stored config that no longer parses is not."""
    try:
        again = RunConfig.from_dict(json.loads(json.dumps(stored))).to_dict()
    except (ValueError, TypeError):
        return False
    return json.loads(json.dumps(again)) == json.loads(json.dumps(config.to_dict()))


def load_config(path: str | Path) -> dict:
    with open(path, encoding="utf-8") as fh:
        data = yaml.safe_load(fh)
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping")
    return data


# -- policies on disk

def save_policy(path: Path, agent: Agent, task: ReachConfig, design: TendonDesign, meta: dict | None = None) -> None:
    """The deterministic policy and what it needs: observation layout (task) and the design it
    was trained for (digest)."""
    torch.save({"agent": agent.state_dict(), "obs_dim": agent.obs_mean.numel(),
                "act_dim": agent.actor_logstd.numel(),
                "hidden": [m.out_features for m in agent.actor_mean if isinstance(m, torch.nn.Linear)][:-1],
                "obs_norm": agent.obs_norm, "task": task.to_dict(), "design_digest": design.digest(),
                "meta": meta or {}}, path)


def load_policy(path: str | Path) -> tuple[Agent, ReachConfig, dict]:
    try:
        data = torch.load(path, map_location="cpu", weights_only=False)
    except FileNotFoundError:
        raise
    except Exception as exc:   # torch raises many types for a file that is not a checkpoint
        raise ValueError(f"{path}: not a policy file ({type(exc).__name__}); use one written by "
                         "tentacle-codesign train") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: not a policy file; use one written by tentacle-codesign train")
    for key in ("agent", "obs_dim", "act_dim", "hidden", "task"):
        if key not in data:
            raise ValueError(f"{path}: not a policy file (no {key!r}); use one written by tentacle-codesign train")
    agent = Agent(data["obs_dim"], data["act_dim"], tuple(data["hidden"]), obs_norm=data["obs_norm"])
    agent.load_state_dict(data["agent"])
    agent.eval()
    return agent, ReachConfig.from_dict(data["task"]), data


# -- evaluation on the true model

@torch.no_grad()
def evaluate(agent: Agent, design: TendonDesign, task: ReachConfig, episodes: int = 1, seed: int = 12345) -> dict:
    """Deterministic rollouts on the exact model of an explicit design.

    Goals and initial states are drawn as the task draws them (seeded). Returns final
    distances (m) per episode and their summary, and the success rate within the bonus radius.
    """
    if task.multi_goal is False and task.init_winch_noise == 0:
        episodes = 1   # fully deterministic: one episode says everything
    env = TentacleReachEnv(design, task, num_envs=episodes, seed=seed)
    start = env.initial_state()
    out = rollout(design_tensors(design), task, lambda o: agent(o).double(), start["goal"], start["winch_angles"])
    d = out["final_distance"].numpy()
    return {"episodes": int(episodes), "final_distance_m": d.tolist(),
            "mean_final_distance_mm": float(d.mean() * 1e3), "median_final_distance_mm": float(np.median(d) * 1e3),
            "max_final_distance_mm": float(d.max() * 1e3),
            "success_rate": float((d < task.bonus_radius).mean()), "mean_return": float(out["return"].mean()),
            "goals_m": start["goal"].numpy().tolist(),
            "tip_path_m": out["end_effector"][:, 0].numpy().tolist()}


def tolerance_evaluation(agent: Agent, design: TendonDesign, task: ReachConfig, samples: int = 200,
                         radius_tol: float = 1e-4, length_tol: float = 1e-4, pre_elongation_tol: float = 2e-4,
                         seed: int = 0) -> dict:
    """Final distances of the deterministic policy on ``samples`` builds of a design, each
    R^F_ij and L_j off by uniform errors within ±``radius_tol`` / ±``length_tol`` (m) and each
    l_pre_j within ±``pre_elongation_tol`` (m; clipped at 0, a band cannot push), from θ_A = 0:
    :func:`tentacle_codesign.robust.build_evaluation` without the floors, as the fabrication
    sheet quotes it. Returns the distances' median, 95th percentile and max in mm."""
    if task.multi_goal:
        raise ValueError("tolerance_evaluation: needs a fixed task.goal")
    tolerances = {"flexion_radii": radius_tol, "link_lengths": length_tol, "pre_elongation": pre_elongation_tol}
    r = build_evaluation(agent, design, task, builds=samples, tolerances=tolerances, seed=seed, floor=False)
    return {"samples": int(samples), "radius_tol_m": radius_tol, "length_tol_m": length_tol,
            "pre_elongation_tol_m": pre_elongation_tol, "median_mm": r["median_mm"], "p95_mm": r["p95_mm"],
            "max_mm": r["max_mm"]}


# -- the training loop

class Run:
    """One training run in a run directory (see the module docstring)."""

    def __init__(self, config: RunConfig, run_dir: str | Path, log=print):
        self.cfg, self.dir, self.log = config, Path(run_dir), log
        c = config
        torch.set_num_threads(c.threads)  # before anything computes: the config's, not the machine's
        random.seed(c.seed)
        np.random.seed(c.seed)
        self.base = TendonDesign.from_yaml(c.design)
        self.space = DesignSpace(self.base, c.bounds, c.free)
        ppo_cfg = dataclasses.replace(c.ppo, seed=c.seed)
        self.method = registry.get(c.method).cls(c, self.space, self.base, ppo_cfg)
        self.env = self.method.env
        self.ppo = PPO(self.env, ppo_cfg, total_steps=c.budget_steps, agent=self.method.agent,
                       aux_loss=self.method.aux_loss)
        self.method.bind(self.ppo)
        self.history: list[dict] = []
        self.stages: dict = {}            # results of the static search and the refinement (StagesConfig)
        self.elapsed = 0.0

    @property
    def checkpoint_path(self) -> Path:
        return self.dir / "checkpoint.pt"

    def design(self) -> TendonDesign:
        return self.method.design()

    def policy(self) -> Agent:
        """The motor policy (observation -> action in [-1, 1]^M) that is saved and evaluated."""
        return self.method.policy(self.ppo.agent)

    def save_checkpoint(self) -> None:
        data = {"config": self.cfg.to_dict(), "ppo": self.ppo.state_dict(), "history": self.history,
                "stages": self.stages, "elapsed": self.elapsed,
                # the method's part under its name (older checkpoints also hold "direct" / "morph": None)
                self.cfg.method: self.method.state_dict(),
                "python_rng": random.getstate(), "numpy_rng": np.random.get_state()}
        tmp = self.checkpoint_path.with_suffix(".tmp")
        torch.save(data, tmp)
        os.replace(tmp, self.checkpoint_path)   # never a half-written checkpoint

    def load_checkpoint(self) -> None:
        data = torch.load(self.checkpoint_path, map_location="cpu", weights_only=False)
        if not same_config(data["config"], self.cfg):
            diff = sorted(k for k in self.cfg.to_dict() if data["config"].get(k) != self.cfg.to_dict()[k])
            raise ValueError(f"--resume: {self.checkpoint_path} was written with a different configuration "
                             f"(differs in {diff}); resume with the same options or use a new --run-dir")
        self.ppo.load_state_dict(data["ppo"])
        if data.get(self.cfg.method) is not None:
            self.method.load_state_dict(data[self.cfg.method])
        self.history, self.elapsed, self.stages = data["history"], data["elapsed"], data["stages"]
        random.setstate(data["python_rng"])
        np.random.set_state(data["numpy_rng"])

    def train(self, resume: bool = False, stop_after: int | None = None) -> str:
        """Train to the budget; returns "done" or "stopped" (checkpoint written, --resume continues)."""
        self.dir.mkdir(parents=True, exist_ok=True)
        if resume:
            if not self.checkpoint_path.exists():
                raise ValueError(f"--resume: no checkpoint in {self.dir}")
            self.load_checkpoint()
            self.log(f"resumed at update {self.ppo.iteration}/{self.ppo.num_iterations}")
        elif self.checkpoint_path.exists():
            raise ValueError(f"--run-dir: {self.dir} already holds a run; pass --resume or choose a new directory")
        (self.dir / "config.json").write_text(json.dumps(self.cfg.to_dict(), indent=2))
        if self.cfg.stages.warm_start > 0 and not resume:
            self._warm_start()   # before MORPH's pre-training: the proxy starts on the searched design
        if not resume:
            t0 = time.perf_counter()
            line = self.method.start()
            self.elapsed += time.perf_counter() - t0
            if line:
                self.log(line)
        ppo, total = self.ppo, self.ppo.num_iterations
        every = max(1, total // 40)
        done_here = 0
        try:
            while ppo.iteration < total:
                t0 = time.perf_counter()
                self.method.before_rollout()
                stats = ppo.iterate()
                stats.update(self.method.after_update(ppo.iteration, ppo.agent))
                stats["update_wall_s"] = time.perf_counter() - t0   # rollout, PPO and the method's step
                self.elapsed += stats["update_wall_s"]
                stats["elapsed_s"] = self.elapsed
                self.history.append(stats)
                done_here += 1
                if ppo.iteration % every == 0 or ppo.iteration == total:
                    extra = (f", true-model rollout {stats['design_final_distance'] * 1e3:.1f} mm"
                             if "design_final_distance" in stats else "")
                    if "proxy_error" in stats:
                        extra += f", proxy error {stats['proxy_error']:.1e}"
                    self.log(f"{progress_bar(ppo.iteration, total)} update {ppo.iteration}/{total}  steps {ppo.global_step:,}  "
                             f"return {stats['episode_return']:.4f}  final distance "
                             f"{stats.get('final_distance', float('nan')) * 1e3:.1f} mm{extra}  "
                             f"({ppo.global_step / max(self.elapsed, 1e-9):,.0f} steps/s)")
                if ppo.iteration % self.cfg.checkpoint_every == 0:
                    self.save_checkpoint()
                if stop_after is not None and done_here >= stop_after and ppo.iteration < total:
                    self.save_checkpoint()
                    self.log(f"stopped after {done_here} updates; continue with --resume")
                    return "stopped"
        except KeyboardInterrupt:
            self.save_checkpoint()
            self.log(f"interrupted at update {ppo.iteration}; checkpoint written, continue with --resume")
            raise
        if self.cfg.stages.refine_steps > 0 and "refine" not in self.stages:
            self._refine()
        if self.cfg.stages.policy_refine_steps > 0 and "policy_refine" not in self.stages:
            self._refine_policy()
        self.save_checkpoint()
        self.finish()
        return "done"

    def _warm_start(self) -> None:
        task = self.cfg.task
        goal = task.goal
        if goal is None:   # a goal disk: one design that reaches its centre, 8 inner and 16 rim points
            goal = disk_points(task.goal_center, task.goal_radius)
        t0 = time.perf_counter()
        u, info = static_search(self.space, goal, self.cfg.stages.warm_start,
                                self.cfg.stages.warm_start_iters, seed=self.cfg.seed,
                                builds=self.cfg.stages.warm_start_builds, tolerances=task.build_tolerances)
        self.method.set_design_u(u)
        seconds = time.perf_counter() - t0
        self.elapsed += seconds
        self.stages["static_search"] = {**info, "seconds": seconds}
        self.log(f"static search: {info['reached']}/{info['candidates']} designs hold the tip within "
                 f"{info['tolerance_m'] * 1e3:g} mm of the goal; starting from one {info['distance_m'] * 1e3:.3f} mm off")

    def _refine(self) -> None:
        """The exact refinement of the final design, policy frozen (see tentacle_codesign.direct)."""
        t0 = time.perf_counter()
        c = self.cfg
        env = TentacleReachEnv(self.design(), c.task, num_envs=c.stages.refine_batch, seed=c.seed + 1)
        start = env.initial_state()
        policy = self.policy()
        u0 = self.method.design_u()
        u, result = refine_design(self.space, c.task, lambda o: policy(o).double(), u0, start["goal"],
                                  start["winch_angles"], c.stages.refine_steps, c.stages.refine_lr,
                                  env.build_errors_of(start))
        self.method.set_design_u(u)
        seconds = time.perf_counter() - t0
        self.elapsed += seconds
        self.stages["refine"] = {**result, "seconds": seconds}
        self.log(f"design refined on the final distance: {result['rms_final_distance_before_m'] * 1e3:.3f} mm -> "
                 f"{result['rms_final_distance_after_m'] * 1e3:.3f} mm (rms over {c.stages.refine_batch} rollouts)")

    def _refine_policy(self) -> None:
        """The exact refinement of the policy over builds and the rig's sensing (tentacle_codesign.robust)."""
        t0 = time.perf_counter()
        c, s = self.cfg, self.cfg.stages
        joint = s.policy_refine_design_lr > 0
        u0 = self.method.design_u() if joint else None
        result = refine_policy(self.policy(), self.design(), c.task, s.policy_refine_steps, s.policy_refine_batch,
                               s.policy_refine_lr, seed=c.seed, space=self.space if joint else None, u=u0,
                               design_lr=s.policy_refine_design_lr, loss=s.policy_refine_loss, log=self.log)
        if joint:
            self.method.set_design_u(result.pop("u"))
        seconds = time.perf_counter() - t0
        self.elapsed += seconds
        self.stages["policy_refine"] = {**result, "seconds": seconds}

    def finish(self) -> dict:
        """Export the design and policy, evaluate on the true model, write metrics and summary."""
        design_path = self.dir / "design.yaml"
        self.design().to_yaml(design_path, meta={
            "name": f"{self.cfg.method}-{self.dir.name}", "method": self.cfg.method,
            "goal_base_frame_m": list(self.cfg.task.goal) if self.cfg.task.goal else None,
            "seed": self.cfg.seed, "free": list(self.cfg.free)})
        design = TendonDesign.from_yaml(design_path)   # evaluate what a builder would read
        save_policy(self.dir / "policy.pt", self.policy(), self.cfg.task, design,
                    meta={"method": self.cfg.method, "seed": self.cfg.seed})
        result = evaluate(self.policy(), design, self.cfg.task, self.cfg.eval_episodes, seed=self.cfg.seed + 1)
        metrics = {"method": self.cfg.method, "config": self.cfg.to_dict(), "env_steps": self.ppo.global_step,
                   "updates": self.ppo.iteration, "train_seconds": self.elapsed,
                   "steps_per_second": self.ppo.global_step / max(self.elapsed, 1e-9),
                   "design": design.to_dict(), "initial_design": self.base.to_dict(),
                   "evaluation": result, "last_evaluations": last_evaluations(self.history),
                   "stages": self.stages, "history": self.history, **self.method.metrics()}
        if self.cfg.task.multi_goal and self.cfg.fresh_eval_goals > 0:   # goals never seen, beside their floors
            metrics["disk_evaluation"] = disk_evaluation(self.policy(), design, self.cfg.task, seed=self.cfg.seed,
                                                         fresh_goals=self.cfg.fresh_eval_goals)
        (self.dir / "metrics.json").write_text(json.dumps(metrics, indent=1))
        self._plot()
        (self.dir / "summary.md").write_text(summary_markdown(metrics))
        self.log(f"final distance on the true model: {result['mean_final_distance_mm']:.2f} mm "
                 f"(median {result['median_final_distance_mm']:.2f}, max {result['max_final_distance_mm']:.2f}); "
                 f"wrote {self.dir}")
        return metrics

    def _plot(self) -> None:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        steps = [h["global_step"] for h in self.history]
        fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
        ax[0].plot(steps, [h["episode_return"] for h in self.history])
        ax[0].set(xlabel="environment steps", ylabel="mean episode return", title="training return")
        ax[1].semilogy(steps, [h.get("final_distance", np.nan) * 1e3 for h in self.history], label="training episodes")
        if any("design_final_distance" in h for h in self.history):
            ax[1].semilogy(steps, [h.get("design_final_distance", np.nan) * 1e3 for h in self.history],
                           label="deterministic policy, true model (design step)")
        ax[1].axhline(self.cfg.task.bonus_radius * 1e3, color="k", ls=":", lw=0.8, label="bonus radius")
        ax[1].set(xlabel="environment steps", ylabel="final distance, mm", title="distance to goal")
        ax[1].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(self.dir / "learning_curve.png", dpi=110)
        plt.close(fig)


def last_evaluations(history: list[dict], n: int = 10) -> dict | None:
    """Spread of the true-model deterministic rollout (``design_final_distance``, logged by the
    co-design methods every update) over the last ``n`` updates, mm; None when not logged."""
    values = [h["design_final_distance"] for h in history if "design_final_distance" in h][-n:]
    if not values:
        return None
    mm = 1e3 * np.asarray(values, dtype=np.float64)
    return {"n": len(mm), "min_mm": float(mm.min()), "median_mm": float(np.median(mm)), "max_mm": float(mm.max()),
            "last_mm": float(mm[-1])}


def summary_markdown(metrics: dict) -> str:
    ev, cfg = metrics["evaluation"], metrics["config"]
    d0, d1 = metrics["initial_design"], metrics["design"]
    rows = "\n".join(f"| {k} | {d0[k]} | {_round(d1[k])} |" for k in ("flexion_radii", "pre_elongation", "link_lengths"))
    st = metrics.get("stages") or {}
    stage_lines = ""
    if "static_search" in st:
        ss = st["static_search"]
        stage_lines += (f"- static search before training: {ss['reached']}/{ss['candidates']} candidate designs hold the "
                        f"tip within {ss['tolerance_m'] * 1e3:g} mm of the goal; started from one "
                        f"{ss['distance_m'] * 1e3:.4f} mm off "
                        f"({ss['seconds']:.1f} s)\n")
    spread = last_evaluations(metrics.get("history") or [])
    if spread:
        stage_lines += (f"- the deterministic true-model rollout over the last {spread['n']} updates (the reported "
                        f"policy is the last one, not a selected one): min {spread['min_mm']:.2f}, median "
                        f"{spread['median_mm']:.2f}, max {spread['max_mm']:.2f} mm\n")
    if "refine" in st:
        rf = st["refine"]
        stage_lines += (f"- design refinement after training ({rf['steps']} steps, policy frozen): final distance "
                        f"{rf['rms_final_distance_before_m'] * 1e3:.3f} mm -> {rf['rms_final_distance_after_m'] * 1e3:.3f} mm\n")
    return f"""# Training run: {metrics['method']}

- goal (base frame, m): {cfg['task']['goal'] or ('disk ' + str(cfg['task']['goal_center']) + ' r ' + str(cfg['task']['goal_radius']))}
- budget: {metrics['env_steps']:,} environment steps, {metrics['updates']} PPO updates, {metrics['train_seconds']:.0f} s
  ({metrics['steps_per_second']:,.0f} steps/s incl. learning), seed {cfg['seed']}, {cfg.get('threads', 1)} torch
  thread(s), {cfg['num_envs']} environments
- task: horizon {cfg['task']['horizon']}, actions {cfg['task']['action_mode']}
  (max step {cfg['task']['max_step']} rad), bonus {cfg['task']['bonus']} within {cfg['task']['bonus_radius'] * 1e3:g} mm
{stage_lines}
## Result on the true model (deterministic policy, explicit design from design.yaml)

| episodes | mean final distance, mm | median, mm | max, mm | within bonus radius |
|---:|---:|---:|---:|---:|
| {ev['episodes']} | {ev['mean_final_distance_mm']:.2f} | {ev['median_final_distance_mm']:.2f} | {ev['max_final_distance_mm']:.2f} | {ev['success_rate']:.0%} |

{_disk_lines(metrics.get("disk_evaluation"))}
## Design (m)

| field | initial | final |
|---|---|---|
{rows}

![learning curve](learning_curve.png)
"""


def _disk_lines(disk: dict | None) -> str:
    """The summary's section on a multi-goal policy's unseen goals and their floors."""
    if not disk:
        return ""
    p, f = disk["paper_protocol"], disk["fresh_goals"]
    row = lambda name, r: (f"| {name} | {r['median_mm']:.2f} | {r['mean_mm']:.2f} | {r['p95_mm']:.2f} | "  # noqa: E731
                           f"{r['within_2mm']:.0%} | {r['within_5mm']:.0%} |")
    return f"""
## Unseen goals, and the floor the design allows there

The paper's protocol ({p['goals']} goals × {p['executions']} executions, each execution sensed as the rig
senses; per-goal mean; spread between executions {p['std_over_executions_mm']:.2f} mm) and {f['goals']} fresh goals
uniform in the disk. *Floor*: the closest the design's exact model gets to each goal over the whole
winch range, what the design loses before any policy (median policy loss above it on the fresh
goals: {f['policy_loss_median_mm']:.2f} mm). Targets: median ≤ 2 mm, mean ≤ 4 mm, ≥ 80 % within 5 mm.

| goals | median, mm | mean, mm | p95, mm | within 2 mm | within 5 mm |
|---|---:|---:|---:|---:|---:|
{row("paper protocol: policy", p)}
{row("paper protocol: floor", p["floor"])}
{row("fresh goals: policy", f)}
{row("fresh goals: policy, rig sensing", f["sensed"])}
{row("fresh goals: floor", f["floor"])}
"""


def _round(x):
    return np.round(np.asarray(x), 5).tolist()

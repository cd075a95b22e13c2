"""Export a finished run for the robot: design file, stand-alone policy, fabrication sheet.

``export_run(run_dir, name, root, pitch)`` writes, under ``root``:

- ``config/designs/<name>.yaml``: the run's design (:meth:`TendonDesign.to_yaml`, with meta);
- ``config/designs/<name>_fabrication.md``: the fabrication sheet (mm; lead-screw turns of
  the pre-tension sliders = l_pre / pitch when a pitch in mm per turn is given);
- ``config/policies/<name>/policy.pt``: the deterministic policy as TorchScript
  (``torch.jit.load`` alone runs it: no tentacle_codesign import); input a float tensor
  (B, obs_dim) of *raw* observations (SI units, layout below), output (B, M) float32
  actions in [-1, 1]; the observation normalisation is inside;
- ``config/policies/<name>/policy.json`` (format 2): what a policy node needs to use it:
  observation layout, action semantics and limits, normalisation (for information; baked
  in), the design inline with its digest and the digest's algorithm, the start state, the
  frame, what the final distance means, the stall rule as a formula, the goal or goal
  region (with the evaluation goals of a multi-goal policy), the training configuration
  and seed. ``tentacle_policy.artifact.PolicyArtifact`` reads and checks it.
"""
from __future__ import annotations

import copy
import json
import re
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from tentacle_model import TendonDesign
from tentacle_model.paths import POLICY_FORMAT as FORMAT

from .training import load_policy, tolerance_evaluation

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


class ExportedPolicy(nn.Module):
    """Raw observation (B, obs_dim) -> action (B, M) in [-1, 1]: normalise, MLP mean, clip."""

    def __init__(self, agent):
        super().__init__()
        self.obs_norm = bool(agent.obs_norm)
        self.register_buffer("obs_mean", agent.obs_mean.detach().clone().float())
        self.register_buffer("obs_std", torch.sqrt(agent.obs_var.detach().clone().float() + 1e-8))
        self.mlp = copy.deepcopy(agent.actor_mean).float()

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs.float()
        if self.obs_norm:
            x = ((x - self.obs_mean) / self.obs_std).clamp(-10.0, 10.0)
        return self.mlp(x).clamp(-1.0, 1.0)


def observation_layout(design: TendonDesign, multi_goal: bool) -> list[dict]:
    n, m = design.num_joints, design.num_winches
    layout = [{"name": "joint_angles", "symbol": "θ_J", "start": 0, "size": n, "unit": "rad",
               "meaning": "joint angles, joint 1 at the base"},
              {"name": "winch_angles", "symbol": "θ_A", "start": n, "size": m, "unit": "rad",
               "meaning": "winch angles the chain follows (effective angles: a stalled winch reports where it stalled)"},
              {"name": "end_effector", "symbol": "x_ee", "start": n + m, "size": 2, "unit": "m",
               "meaning": "tip position (x, y) in the base frame"}]
    if multi_goal:
        layout.append({"name": "goal", "symbol": "x_goal", "start": n + m + 2, "size": 2, "unit": "m",
                       "meaning": "goal position (x, y) in the base frame"})
    return layout


DIGEST_ALGORITHM = ("SHA-256 (hex) of json.dumps(design.to_dict(), sort_keys=True, separators=(',', ':')) "
                    "encoded as UTF-8; to_dict maps every TendonDesign field (the design file's keys) to a "
                    "float or a nested list of floats, SI units (tentacle_model.TendonDesign.digest)")


def rig_contract(design: TendonDesign, task, evaluation_goals=None) -> dict:
    """The format-2 fields of ``policy.json`` that say how to run the policy on the rig.

    Args:
        design: the design the policy was trained for (written inline, so the artifact
            is self-contained).
        task: its :class:`~tentacle_codesign.env.ReachConfig`.
        evaluation_goals: (K, 2) m, the goals of a multi-goal policy's evaluation.
    """
    m = design.num_winches
    hi = (design.flexion_radii @ design.joint_limits[:, 1]).tolist()
    return {
        "start_state": {
            "winch_angles_rad": [0.0] * m,
            "meaning": "θ_A = 0 on every winch: the flexion tendons just taut and the chain straight "
                       "(at rest under its pre-elongations). Every episode starts there.",
            "rig_procedure": "before each episode command θ_A = 0 and wait until winch_states are within "
                             "the settle tolerance and joint_states are still; the driver's zero offsets "
                             "(~/home) define θ_A = 0",
        },
        "frame": {
            "name": "base",
            "origin": "the axis of joint 1",
            "axes": "x along the straight chain, y to its left (the flexion side), z up towards the camera "
                    "(REP 103); the chain moves in the z = 0 plane",
            "angles": "positive joint angles turn counter-clockwise about z; winding a winch (positive θ_A) "
                      "flexes the chain towards +y",
            "applies_to": ["goal_base_frame_m", "goal_region_base_frame_m", "evaluation_goals_m",
                           "observation.end_effector", "observation.goal"],
        },
        "distance": {
            "definition": "d = ‖x_ee − x_goal‖ (m) after exactly `horizon` control steps from the start "
                          "state; no early stop: the policy keeps acting (and holding) until the last step",
            "horizon": task.horizon,
            "success_radius_m": task.bonus_radius,
        },
        "stall": {
            "formula": "θ_A,eff,i = min(θ_A,cmd,i, (R^F θ_J,max)_i / R^A_i), θ_J,max the joints' upper stops: "
                       "a winch wound beyond what the chain gives up at its stops stalls there, and the "
                       "observation's winch_angles are θ_A,eff",
            "stall_angles_rad": [h / r for h, r in zip(hi, design.winch_radii.tolist())],
        },
        "design": {"file": None, "digest": design.digest(), "digest_algorithm": DIGEST_ALGORITHM,
                   "fields": design.to_dict()},
        "evaluation_goals_m": (None if evaluation_goals is None else
                               [[float(x), float(y)] for x, y in np.asarray(evaluation_goals).tolist()]),
    }


def evaluation_goals(design: TendonDesign, task, episodes: int, seed: int):
    """The (episodes, 2) goals, m, that :func:`training.evaluate` drew for a multi-goal task
    (its sampler seeded with ``seed``), or None for a single goal."""
    if not task.multi_goal:
        return None
    from .env import TentacleReachEnv

    return TentacleReachEnv(design, task, num_envs=episodes, seed=seed).initial_state()["goal"].numpy()


def upgrade_metadata(policy_dir: str | Path, root: str | Path = ".") -> dict:
    """Rewrite an exported ``policy.json`` of format 1 as format 2 (adds :func:`rig_contract`);
    the policy file is untouched. Returns the new metadata."""
    from .env import ReachConfig

    path = Path(policy_dir) / "policy.json"
    meta = json.loads(path.read_text())
    if meta.get("format") == FORMAT:
        return meta
    if meta.get("format") != "tentacle_codesign.policy/1":
        raise ValueError(f"{path}: format must be tentacle_codesign.policy/1 to upgrade, got {meta.get('format')!r}")
    design = TendonDesign.from_yaml(Path(root) / meta["design"]["file"])
    if design.digest() != meta["design"]["digest"]:
        raise ValueError(f"{path}: design file {meta['design']['file']} no longer has the digest the policy was trained for")
    task = ReachConfig.from_dict(meta["task"])
    train = meta["training"]
    goals = evaluation_goals(design, task, int(train["config"].get("eval_episodes", 1)), int(train["seed"]) + 1)
    contract = rig_contract(design, task, goals)
    contract["design"]["file"] = meta["design"]["file"]
    meta = {"format": FORMAT, **{k: v for k, v in meta.items() if k != "format"}, **contract}
    path.write_text(json.dumps(meta, indent=1, ensure_ascii=False))
    return meta


def fabrication_sheet(design: TendonDesign, name: str, pitch_mm: float | None = None,
                      tolerance: dict | None = None, exact_mm: float | None = None) -> str:
    """Markdown fabrication sheet of a design (lengths in mm); with ``tolerance``
    (:func:`tolerance_evaluation` of the exported policy) and ``exact_mm`` (its distance on
    the exact design) a section on what build errors cost at the goal."""
    mm = lambda v: f"{v * 1e3:.2f}"  # noqa: E731
    n, m = design.num_joints, design.num_winches
    head = "| winch \\ joint | " + " | ".join(f"joint {j + 1}" for j in range(n)) + " |"
    sep = "|---|" + "---:|" * n
    rows = [f"| winch {i + 1} | " + " | ".join(mm(r) for r in design.flexion_radii[i]) + " |" for i in range(m)]
    pre_head = "| joint | pre-elongation l_pre, mm |" + (" lead-screw turns |" if pitch_mm else "")
    pre_sep = "|---|---:|" + ("---:|" if pitch_mm else "")
    pre = []
    for j, lp in enumerate(design.pre_elongation):
        row = f"| joint {j + 1} | {mm(lp)} |"
        if pitch_mm:
            row += f" {lp * 1e3 / pitch_mm:.2f} |"
        pre.append(row)
    turns = (f"Lead screw pitch {pitch_mm:g} mm per turn: turns = l_pre / pitch, counted from the slider "
             "position where the band is just taut at θ_J = 0." if pitch_mm else
             "No lead-screw pitch given (`--pitch MM_PER_TURN` adds the slider turns).")
    return f"""# Fabrication sheet: {name}

Design digest (TendonDesign.digest): `{design.digest()}`

## Flexion pulley radii R^F (mm)

{head}
{sep}
{chr(10).join(rows)}

## Links and drums

| part | value, mm |
|---|---:|
{chr(10).join(f"| link {j + 1} length L | {mm(v)} |" for j, v in enumerate(design.link_lengths))}
{chr(10).join(f"| winch {i + 1} drum radius | {mm(v)} |" for i, v in enumerate(design.winch_radii))}
| extension pulley radius R_e | {mm(design.extension_radius)} |

Extension band stiffness k = {design.stiffness:g} N/m.

## Pre-tension sliders

{pre_head}
{pre_sep}
{chr(10).join(pre)}

{turns}
{_tolerance_section(tolerance, exact_mm)}"""


def _tolerance_section(tol: dict | None, exact_mm: float | None) -> str:
    if tol is None:
        return ""
    return f"""
## Build tolerance

The exported policy ends {exact_mm:.3f} mm from its goal on this exact design. On
{tol['samples']} simulated builds with every pulley radius within ±{tol['radius_tol_m'] * 1e3:g} mm,
every link length within ±{tol['length_tol_m'] * 1e3:g} mm and every pre-elongation within
±{tol['pre_elongation_tol_m'] * 1e3:g} mm (uniform) it ends a median {tol['median_mm']:.2f} mm away
(95th percentile {tol['p95_mm']:.2f} mm, worst {tol['max_mm']:.2f} mm): build to these tolerances
or better, or close the loop on the camera.
"""


def training_distributions(task, metrics: dict) -> dict:
    """What the policy was trained on, beyond its goal: the builds (fabrication errors hidden from
    the observation), the sensing and actuation, the start states and the exact-gradient stages
    (tentacle_codesign.robust). All zero: trained on the exact design, sensed exactly."""
    stages = metrics.get("stages") or {}
    refine = stages.get("policy_refine")
    return {
        "builds": {"radius_error_m": task.radius_error, "length_error_m": task.length_error,
                   "pre_elongation_error_m": task.pre_elongation_error,
                   "rule": "per episode every R^F_ij, L_j, l_pre_j off by a uniform error within ± these "
                           "(l_pre clipped at 0), hidden from the observation"},
        "sensing": {"joint_noise_rad": task.joint_noise, "tip_noise_m": task.tip_noise,
                    "winch_noise_rad": task.winch_noise, "servo_error_rad": task.servo_error,
                    "obs_lag": task.obs_lag,
                    "rule": "observed θ_J, θ_A, x_ee = true + Gaussian noise of these stds, θ_J and x_ee lagging "
                            "by a uniform fraction in [0, obs_lag] of the step's motion; each winch ends uniform "
                            "within ±servo_error of its command"},
        "start": {"init_winch_noise_rad": task.init_winch_noise},
        "stepping": "one quasi-static equilibrium per action (the policy node's settle rule)",
        "static_search_builds": (metrics.get("config") or {}).get("stages", {}).get("warm_start_builds", 0),
        "policy_refinement": None if refine is None else {
            "steps": refine.get("steps"), "batch": refine.get("batch"), "loss": refine.get("loss", "squared"),
            "rms_final_distance_before_m": refine.get("rms_before_m"),
            "rms_final_distance_after_m": refine.get("rms_after_m")},
    }


def export_run(run_dir: str | Path, name: str, root: str | Path = ".", pitch_mm: float | None = None,
               force: bool = False) -> dict:
    """Write the design, TorchScript policy + metadata and fabrication sheet of a finished run.

    Returns the paths written. Raises ValueError on a bad name or pitch, an unfinished run,
    or (without ``force``) existing output files.
    """
    run_dir, root = Path(run_dir), Path(root)
    if not _NAME.match(name or ""):
        raise ValueError(f"--name: must be letters, digits, '_', '-', '.' (not starting with a symbol), got {name!r}")
    if pitch_mm is not None and not (np.isfinite(pitch_mm) and pitch_mm > 0):
        raise ValueError(f"--pitch: must be a finite lead-screw pitch > 0 in mm per turn, got {pitch_mm!r}")
    for f in ("design.yaml", "policy.pt", "metrics.json"):
        if not (run_dir / f).exists():
            raise ValueError(f"RUN_DIR: {run_dir} has no {f}; export a finished run (tentacle-codesign train)")
    design = TendonDesign.from_yaml(run_dir / "design.yaml")
    agent, task, data = load_policy(run_dir / "policy.pt")
    if data.get("design_digest") != design.digest():
        raise ValueError(f"RUN_DIR: {run_dir}/policy.pt was not trained for {run_dir}/design.yaml (digest differs)")
    metrics = json.loads((run_dir / "metrics.json").read_text())
    paths = {"design": root / "config" / "designs" / f"{name}.yaml",
             "fabrication": root / "config" / "designs" / f"{name}_fabrication.md",
             "policy": root / "config" / "policies" / name / "policy.pt",
             "metadata": root / "config" / "policies" / name / "policy.json"}
    existing = [str(p) for p in paths.values() if p.exists()]
    if existing and not force:
        raise ValueError(f"--name: {name} already exported ({', '.join(existing)}); choose another name or --force")

    design.to_yaml(paths["design"], meta={
        "name": name, "source_run": str(run_dir), "method": metrics.get("method"),
        "goal_base_frame_m": list(task.goal) if task.goal else None,
        "goal_region_base_frame_m": ({"center": list(task.goal_center), "radius": task.goal_radius}
                                     if task.multi_goal else None),
        "final_distance_true_model_mm": metrics["evaluation"]["mean_final_distance_mm"],
        "seed": metrics["config"]["seed"], "policy": f"config/policies/{name}/policy.pt"})
    tolerance = None if task.multi_goal else tolerance_evaluation(agent, design, task)
    paths["fabrication"].write_text(fabrication_sheet(design, name, pitch_mm, tolerance,
                                                      metrics["evaluation"]["mean_final_distance_mm"]))

    paths["policy"].parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        # TorchScript is what the policy node loads without this package; torch 2.x flags it as legacy
        warnings.simplefilter("ignore", FutureWarning)
        scripted = torch.jit.script(ExportedPolicy(agent).eval())
    scripted.save(str(paths["policy"]))
    lo, hi = design.winch_limits[:, 0], design.winch_limits[:, 1]
    if task.action_mode == "increment":
        semantics = (f"θ_A,cmd = clip(θ_A + {task.max_step:g} · a, winch_limits): a moves each winch by at most "
                     f"max_step rad per control step from the observed winch angle")
    else:
        semantics = "θ_A,cmd = lo + (a + 1) / 2 · (hi − lo) within winch_limits"
    meta = {
        "format": FORMAT, "name": name,
        "policy_file": "policy.pt", "loader": "torch.jit.load(path); actions = module(obs)",
        "input": {"dtype": "float32 or float64", "shape": ["B", agent.obs_mean.numel()]},
        "observation": observation_layout(design, task.multi_goal),
        "action": {"size": design.num_winches, "range": [-1.0, 1.0], "mode": task.action_mode,
                   "max_step_rad": task.max_step, "winch_limits_rad": np.stack([lo, hi], -1).tolist(),
                   "semantics": semantics, "deterministic": True,
                   "control_step": "one action per quasi-static equilibrium (the training environment's step)"},
        "normalisation": {"baked_in": True, "mean": agent.obs_mean.tolist(),
                          "std": torch.sqrt(agent.obs_var + 1e-8).tolist(), "clip": 10.0,
                          "rule": "(obs - mean) / std, clipped to ±clip"},
        "design": {"file": f"config/designs/{name}.yaml", "digest": design.digest()},
        "goal_base_frame_m": list(task.goal) if task.goal else None,
        "goal_region_base_frame_m": ({"center": list(task.goal_center), "radius": task.goal_radius}
                                     if task.multi_goal else None),
        "task": task.to_dict(),
        "training": {"method": metrics.get("method"), "config": metrics["config"],
                     "seed": metrics["config"]["seed"], "env_steps": metrics.get("env_steps"),
                     "source_run": str(run_dir)},
        "evaluation_true_model": {k: v for k, v in metrics["evaluation"].items()
                                  if k not in ("final_distance_m", "goals_m", "tip_path_m")},
        "training_distributions": training_distributions(task, metrics),
        "hidden": data["hidden"], "torch_version": torch.__version__,
    }
    contract = rig_contract(design, task, evaluation_goals(design, task, int(metrics["config"].get(
        "eval_episodes", 1)), int(metrics["config"]["seed"]) + 1))
    contract["design"]["file"] = f"config/designs/{name}.yaml"
    meta.update(contract)
    paths["metadata"].write_text(json.dumps(meta, indent=1, ensure_ascii=False))
    return {k: str(v) for k, v in paths.items()}

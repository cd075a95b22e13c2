"""``tentacle-codesign finetune``: continue a policy's training on the robot that was built.

The identified build (``identify``'s ``identified.yaml``: a TendonDesign plus, in its meta,
each parameter's uncertainty) replaces the drawing the policy was trained for. Training
continues from the exported policy with its own task and PPO settings, except:

* method ``fixed`` on the identified design (the hardware exists: nothing is co-designed);
* the build noise of every episode (``task.radius_error``, ``length_error``,
  ``pre_elongation_error``: uniform ±e on every R^F/R^A, L, l_pre, hidden from the
  observation) is ``uncertainty_scale`` (default 3) × the largest identified uncertainty of
  that group, so the policy is robust to what identification left open and no more;
* optionally a narrower start-state noise (``init_winch_noise``, rad): the rig starts every
  episode at θ_A = 0 within the settle tolerance, so a policy for a known build can trade the
  robustness to far starts for precision from the start state;
* the actor and its observation normaliser start from the exported policy (the critic starts
  fresh: it is not exported), exploration starts narrow (``init_log_std`` −1.5, std 0.22 of
  the action range) and the learning rate is 3e-4, so training refines the policy instead
  of relearning it.

After the PPO stage the actor is refined by exact gradients (the run's ``policy_refine`` stage,
:func:`tentacle_codesign.robust.refine_policy`, on a batch of 32): the
deterministic rollout through the identified model is differentiable in the policy's
weights, so Adam descends the mean squared final distance over a batch of rollouts (the
start state on the identified build, plus builds and starts drawn from the noise above).
PPO alone plateaus at the millimetre its reward shaping allows; this is what the exact,
differentiable model adds over the paper's proxy.

The result is exported (``export_run``) under ``--root`` as NAME, its design the identified
build, so the rig must be told it has that design (``design_file``); ``tentacle-experiment
--policy DIR --build-file BUILD.yaml`` runs it on the same emulated robot.
"""
from __future__ import annotations

import json
from pathlib import Path

import torch
import yaml

from tentacle_model import TendonDesign

from .export import export_run
from .training import Run, RunConfig

FINETUNE_PPO = {"init_log_std": -1.5, "learning_rate": 3e-4}
_GROUP_OF = {"R^F": "radius_error", "R^A": "radius_error", "L": "length_error", "l_pre": "pre_elongation_error"}


def build_noise(identified_yaml: str | Path, scale: float) -> dict:
    """{task error field: scale × largest uncertainty of its parameters, m} from identified.yaml's
    meta ``uncertainty_si`` (labels such as ``R^F[1,2]``); groups without one are left out.

    Raises ValueError when identify left parameters unidentified (``meta.unidentified``, a run
    forced past its rules): their uncertainty is unknown, not small, and a noise built without
    them would train on a build more certain than the data say."""
    meta = (yaml.safe_load(Path(identified_yaml).read_text()) or {}).get("meta") or {}
    if meta.get("unidentified"):
        raise ValueError(f"{identified_yaml}: meta.unidentified: {', '.join(map(str, meta['unidentified']))} were not "
                         "identified (identify was forced past its rules: "
                         f"{', '.join(map(str, meta.get('forced_past') or [])) or 'see its report'}); their uncertainty "
                         "is unknown, so no training noise can be built: identify again from an excitation bag")
    out: dict = {}
    for label, value in (meta.get("uncertainty_si") or {}).items():
        field = _GROUP_OF.get(label.split("[")[0])
        if field is not None:
            out[field] = max(out.get(field, 0.0), scale * float(value))
    return out


def _warm_start_actor(agent, policy_pt: Path) -> None:
    """Copy the exported actor MLP and observation normaliser into a fresh agent."""
    module = torch.jit.load(str(policy_pt), map_location="cpu")
    state = {k[len("mlp."):]: v for k, v in module.state_dict().items() if k.startswith("mlp.")}
    try:
        agent.actor_mean.load_state_dict(state)
    except RuntimeError as exc:
        raise ValueError(f"--policy: {policy_pt} does not match the training network ({exc})") from None
    with torch.no_grad():
        agent.obs_mean.copy_(module.obs_mean)
        agent.obs_var.copy_(module.obs_std.double().pow(2).float() - 1e-8)
        agent.obs_count.fill_(1e6)  # the exported statistics weigh as a million samples


def finetune(policy_dir: str | Path, identified_yaml: str | Path, run_dir: str | Path, name: str,
             root: str | Path, budget_steps: int = 300_000, uncertainty_scale: float = 3.0,
             seed: int | None = None, init_winch_noise: float | None = None, refine_steps: int = 200,
             threads: int = 1, log=print) -> dict:
    """Fine-tune the exported policy in ``policy_dir`` on ``identified_yaml`` (module docstring);
    returns export_run's paths plus ``metrics`` (the run's metrics.json as a dict)."""
    policy_dir = Path(policy_dir)
    if not (policy_dir / "policy.json").exists() or not (policy_dir / "policy.pt").exists():
        raise ValueError(f"--policy: {policy_dir} is not an exported policy (policy.json + policy.pt)")
    if not (uncertainty_scale > 0):
        raise ValueError(f"--uncertainty-scale: must be > 0, got {uncertainty_scale!r}")
    TendonDesign.from_yaml(identified_yaml)  # a clear DesignError before any training
    meta = json.loads((policy_dir / "policy.json").read_text())
    config = dict(meta["training"]["config"])
    task = {**config["task"], **build_noise(identified_yaml, uncertainty_scale)}
    if init_winch_noise is not None:
        task["init_winch_noise"] = float(init_winch_noise)
    config.update({"method": "fixed", "design": str(identified_yaml), "task": task, "budget_steps": int(budget_steps),
                   "stages": {"policy_refine_steps": int(refine_steps), "policy_refine_batch": 32},
                   "ppo": {**config["ppo"], **FINETUNE_PPO}})
    if seed is not None:
        config["seed"] = int(seed)
    config["threads"] = int(threads)
    run = Run(RunConfig.from_dict(config), run_dir, log=log)
    _warm_start_actor(run.ppo.agent, policy_dir / "policy.pt")
    log(f"finetune: {meta['name']} on {identified_yaml}, build noise "
        + ", ".join(f"{k} ±{1e3 * task[k]:.4f} mm" for k in ("radius_error", "length_error", "pre_elongation_error")))
    run.train()   # the policy_refine stage runs before the export: the refined actor is what is exported
    paths = export_run(run_dir, name, root=root, force=False)
    return {**paths, "metrics": json.loads((Path(run_dir) / "metrics.json").read_text())}

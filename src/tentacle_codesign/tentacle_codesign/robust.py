"""Policies for the robot that gets built: exact-gradient refinement over builds and the rig's
sensing, and the evaluation over many builds.

A policy trained on one exact design learns where that design's tip goes, not how to correct
an error it observes. Two things make it correct what it observes:

* training episodes on builds (``task.radius_error``, ``length_error``, ``pre_elongation_error``:
  every R^F, L, l_pre off by a uniform error, hidden from the observation) sensed as the rig
  senses them (``joint_noise``, ``tip_noise``, ``winch_noise``, ``obs_lag``, ``servo_error``;
  :class:`~tentacle_codesign.env.ReachConfig`), one equilibrium per step as the policy node's
  settle rule steps;
* :func:`refine_policy`: the deterministic rollout on the exact model is differentiable in the
  policy's weights (and the design), so Adam descends the mean squared final distance over a
  batch of such builds, starts and goals. PPO plateaus at the millimetre its exploration
  noise allows; this is what the exact, differentiable model adds over the paper's proxy.

:func:`build_evaluation` is the other side: the final distances of a policy on fresh builds
(and fresh sensor noise), with the floor each build allows (:mod:`tentacle_codesign.floor`).
"""
from __future__ import annotations

import numpy as np
import torch

from tentacle_model import TendonDesign

from .design_space import DesignSpace, design_tensors
from .env import ReachConfig, build_errors, built, rollout, sample_goals
from .floor import reach_floor


def _batch(design: dict, task: ReachConfig, batch: int, seed: int) -> tuple[dict, torch.Tensor, torch.Tensor]:
    """(build errors, goals (B, 2) m, starts (B, M) rad) of a refinement batch. Rollout 0 plays on
    the design itself from θ_A = 0; the others on builds with the task's tolerances, from starts
    within its ``init_winch_noise`` (wound in, never out: the rig's start state) and, for a goal
    disk, goals drawn as the task draws them."""
    g = torch.Generator().manual_seed(int(seed))
    errors = build_errors(task.build_tolerances, design, batch, g)
    for f in errors:
        errors[f][0] = 0.0
    m = design["flexion_radii"].shape[-2]
    init = task.init_winch_noise * (2 * torch.rand(batch, m, generator=g, dtype=torch.float64) - 1)
    init[0] = 0.0
    init = torch.maximum(init, torch.zeros_like(init))
    return errors, _goals(task, batch, int(seed) + 7), init


def _goals(task: ReachConfig, count: int, seed: int) -> torch.Tensor:
    """(count, 2) m: goals drawn as an environment seeded ``seed`` draws its first ones."""
    return sample_goals(task, count, torch.Generator().manual_seed(int(seed)))


#: Objectives of :func:`refine_policy` over a batch's final distances d (m).
REFINE_LOSSES = ("squared", "distance")
#: m: the "distance" objective is mean sqrt(d² + ε²), smooth where a goal is hit exactly.
DISTANCE_SMOOTHING = 1e-4


def refine_policy(agent, design: TendonDesign | dict, task: ReachConfig, steps: int = 200, batch: int = 32,
                  lr: float = 1e-3, seed: int = 0, space: DesignSpace | None = None, u: torch.Tensor | None = None,
                  design_lr: float = 0.0, loss: str = "squared", log=print) -> dict:
    """Adam on the actor's weights (and, with ``space``, ``u`` and ``design_lr`` > 0, on the design
    u jointly) along the exact gradient of the final distances over ``batch`` rollouts
    (:func:`_batch`), sensed as the task senses when it is noisy.

    ``loss``: "squared", the mean squared final distance (rms: a far goal weighs as its
    distance squared); "distance", the mean final distance (smoothed by
    :data:`DISTANCE_SMOOTHING`): every goal weighs alike, so goals of a disk that the design
    cannot reach do not drown the gradient of the many it can.

    The batch, its builds and its sensor noise are drawn once (the noise generator is re-seeded
    every step), so the loss is one deterministic function of the weights and the weights of
    the lowest loss are kept: the batch is the training data; nothing is selected on an
    evaluation. Returns {"rms_before_m", "rms_after_m", "steps", "batch"} and, when the design
    moved, ``u`` (the design of the kept weights).
    """
    if int(steps) < 0 or int(batch) < 1 or not lr > 0 or design_lr < 0:
        raise ValueError(f"refine_policy: steps >= 0, batch >= 1, lr > 0, design_lr >= 0; got "
                         f"{steps}, {batch}, {lr}, {design_lr}")
    if loss not in REFINE_LOSSES:
        raise ValueError(f"refine_policy: loss must be one of {REFINE_LOSSES}, got {loss!r}")
    joint = design_lr > 0
    if joint and (space is None or u is None):
        raise ValueError("refine_policy: design_lr > 0 needs the design space and its u")
    base = design_tensors(design) if isinstance(design, TendonDesign) else design
    if joint:
        base = space.tensors(u.detach())
    errors, goals, init = _batch(base, task, int(batch), seed)
    params = [{"params": list(agent.actor_mean.parameters()), "lr": lr}]
    if joint:
        u = u.detach().clone().double().requires_grad_(True)
        params.append({"params": [u], "lr": design_lr})
    optimizer = torch.optim.Adam(params)
    noise = torch.Generator().manual_seed(int(seed) + 1)
    best, best_state, best_u, first, kept = float("inf"), None, None, None, None
    for k in range(int(steps) + 1):
        tensors = space.tensors(u) if joint else base
        out = rollout(built(tensors, errors), task, lambda o: agent(o).double(), goals, init,
                      generator=noise.manual_seed(int(seed) + 1) if task.noisy else None)
        sq = ((out["end_effector"][-1] - goals) ** 2).sum(-1)   # m², not the sqrt: finite at 0
        objective = sq.mean() if loss == "squared" else (sq + DISTANCE_SMOOTHING ** 2).sqrt().mean()
        with torch.no_grad():
            now = (float(sq.mean().sqrt()), float(sq.sqrt().mean()))   # rms and mean final distance, m
        first = now if first is None else first
        value = float(objective.detach())
        if value < best:
            best, kept = value, now
            best_state = {n: v.detach().clone() for n, v in agent.actor_mean.state_dict().items()}
            best_u = u.detach().clone() if joint else None
        if k == steps:
            break
        optimizer.zero_grad()
        (objective * (1e6 if loss == "squared" else 1e3)).backward()  # mm² or mm: readable grads (Adam is scale free)
        optimizer.step()
        if k % max(1, int(steps) // 5) == 0:
            log(f"policy refinement: step {k}/{steps}, final distance rms {now[0] * 1e3:.3f} mm, "
                f"mean {now[1] * 1e3:.3f} mm")
    agent.actor_mean.load_state_dict(best_state)
    log(f"policy refinement ({loss}): final distance over the batch, rms {first[0] * 1e3:.3f} -> "
        f"{kept[0] * 1e3:.3f} mm, mean {first[1] * 1e3:.3f} -> {kept[1] * 1e3:.3f} mm")
    out = {"rms_before_m": first[0], "rms_after_m": kept[0], "mean_before_m": first[1], "mean_after_m": kept[1],
           "loss": loss, "steps": int(steps), "batch": int(batch)}
    if joint:
        out["u"] = best_u
    return out


#: The fabrication tolerances the reports build with, m: a printer's ±0.1 mm on every pulley
#: radius and link length, a slider's ±0.2 mm on every pre-elongation.
AS_BUILT = {"flexion_radii": 1e-4, "link_lengths": 1e-4, "pre_elongation": 2e-4}
#: The rig's sensing (bench/bench_vision.py's camera figures, the XM430 encoder, the settle rule).
RIG_SENSING = {"joint_noise": 0.001, "tip_noise": 0.0002, "winch_noise": 0.0005, "servo_error": 0.01,
               "obs_lag": 0.1}


def distance_stats(d_mm: np.ndarray) -> dict:
    """Median, 95th percentile, mean, max (mm) and the fractions within 1 / 2 / 5 mm."""
    d = np.asarray(d_mm, dtype=np.float64)
    return {"median_mm": float(np.median(d)), "p95_mm": float(np.percentile(d, 95)), "mean_mm": float(d.mean()),
            "max_mm": float(d.max()), **{f"within_{r}mm": float((d <= r).mean()) for r in (1, 2, 5)}}


@torch.no_grad()
def build_evaluation(agent, design: TendonDesign, task: ReachConfig, builds: int = 1000,
                     tolerances: dict | None = None, sensing: dict | None = None, seed: int = 0,
                     goals: torch.Tensor | None = None, floor: bool = True) -> dict:
    """The deterministic policy on ``builds`` fresh builds of a design.

    Args:
        tolerances: field -> ± uniform fabrication error (m), default :data:`AS_BUILT`; zeros
            give the exact design every time.
        sensing: ReachConfig sensing fields (:data:`RIG_SENSING`) to roll out with, or None
            (exact observations, the winch at its command).
        goals: (builds, 2) m for a goal disk (default: drawn as the task draws them); a
            fixed-goal task uses its goal.
        floor: also compute each build's floor for its goal (:func:`reach_floor`).

    Returns :func:`distance_stats` of the final distances plus ``floor`` (its stats, and
    ``search_missed``: the fraction of builds where the policy itself ended nearer than the
    floor search found, whose floor is then the policy's distance) and the raw ``final_mm`` /
    ``floor_mm`` lists.
    """
    tolerances = AS_BUILT if tolerances is None else tolerances
    gen = torch.Generator().manual_seed(int(seed))
    base = design_tensors(design)
    tensors = built(base, build_errors(tolerances, base, builds, gen))
    if goals is None:
        goals = _goals(task, builds, int(seed) + 1)
    start = torch.zeros(builds, design.num_winches, dtype=torch.float64)   # the rig's start state
    run_task = task if sensing is None else ReachConfig(**{**task.to_dict(), **sensing})
    noise = torch.Generator().manual_seed(int(seed) + 2) if sensing else None
    d = rollout(tensors, run_task, lambda o: agent(o).double(), goals, start, generator=noise)["final_distance"]
    d_mm = d.numpy() * 1e3
    out = {"builds": int(builds), "tolerances_m": dict(tolerances), "sensing": sensing, **distance_stats(d_mm),
           "final_mm": d_mm.tolist()}
    if floor:
        f_mm = reach_floor(tensors, goals)["distance_m"].numpy() * 1e3
        # where the policy ended is a command of the same build: a floor above it is a miss of the search
        missed = f_mm > d_mm
        f_mm = np.minimum(f_mm, d_mm)
        out["floor"] = {**distance_stats(f_mm), "search_missed": float(missed.mean())}
        out["floor_mm"] = f_mm.tolist()
    return out


def as_built(agent, design: TendonDesign, task: ReachConfig, builds: int = 1000, seed: int = 0) -> dict:
    """{"built", "sensed", "floor"}: :func:`build_evaluation` stats of a policy on ``builds`` fresh
    builds (:data:`AS_BUILT`), sensed exactly and as the rig senses (:data:`RIG_SENSING`), and the
    builds' floors (the raw lists left out)."""
    b = build_evaluation(agent, design, task, builds=builds, seed=seed)
    s = build_evaluation(agent, design, task, builds=builds, seed=seed, sensing=RIG_SENSING, floor=False)
    strip = lambda r: {k: v for k, v in r.items() if k not in ("final_mm", "floor_mm", "floor")}  # noqa: E731
    return {"built": strip(b), "sensed": strip(s), "floor": b["floor"]}


def disk_points(center, radius: float) -> np.ndarray:
    """(25, 2) m: a goal disk's centre, 8 points at half its radius and 16 on its rim, the goals
    one shared design must reach (the static search of a multi-goal task)."""
    pts = [np.asarray(center, dtype=np.float64)]
    for r, n, turn in ((0.5, 8, np.pi / 8), (1.0, 16, 0.0)):
        phi = np.linspace(0, 2 * np.pi, n, endpoint=False) + turn
        pts += list(np.asarray(center) + r * radius * np.stack([np.cos(phi), np.sin(phi)], -1))
    return np.array(pts)


@torch.no_grad()
def disk_evaluation(agent, design: TendonDesign, task: ReachConfig, seed: int = 0, protocol_goals: int = 20,
                    executions: int = 10, fresh_goals: int = 1000) -> dict:
    """A multi-goal policy on goals it never saw, beside the floor its design allows there.

    * ``paper_protocol``: the paper's ``protocol_goals`` goals × ``executions`` executions: each
      execution on the exact design sensed as the rig senses (:data:`RIG_SENSING`, fresh
      noise per execution), so repeats differ as on hardware; per-goal mean over executions
      and the stats over goals, with each goal's floor;
    * ``fresh_goals``: ``fresh_goals`` goals uniform (by area) in the disk, exact sensing, and
      with the rig's sensing, with each goal's floor (:func:`reach_floor`).

    Goals are drawn from generators seeded apart from training's (``seed`` + 1000, + 2000).
    """
    if not task.multi_goal:
        raise ValueError("disk_evaluation: needs a goal disk (task.goal_center)")
    zero = {k: 0.0 for k in AS_BUILT}
    goals = _goals(task, protocol_goals, int(seed) + 1000)
    runs = [build_evaluation(agent, design, task, builds=protocol_goals, tolerances=zero, sensing=RIG_SENSING,
                             seed=int(seed) + 1000 + 7 * k, goals=goals, floor=False)["final_mm"]
            for k in range(int(executions))]
    per_goal = np.mean(runs, axis=0)
    floors = reach_floor(design_tensors(design), goals)["distance_m"].numpy() * 1e3
    protocol = {"goals": int(protocol_goals), "executions": int(executions), **distance_stats(per_goal),
                "std_over_executions_mm": float(np.std(runs, axis=0).mean()), "floor": distance_stats(floors),
                "per_goal": [{"goal_m": g, "mean_mm": float(d), "floor_mm": float(f)}
                             for g, d, f in zip(goals.tolist(), per_goal, floors)]}
    fresh = _goals(task, fresh_goals, int(seed) + 2000)
    exact = build_evaluation(agent, design, task, builds=fresh_goals, tolerances=zero, goals=fresh, seed=0)
    sensed = build_evaluation(agent, design, task, builds=fresh_goals, tolerances=zero, goals=fresh,
                              sensing=RIG_SENSING, seed=0, floor=False)
    return {"paper_protocol": protocol,
            "fresh_goals": {"goals": int(fresh_goals), **{k: exact[k] for k in distance_stats([0.0])},
                            "floor": exact["floor"], "sensed": {k: sensed[k] for k in distance_stats([0.0])},
                            "policy_loss_median_mm": float(np.median(np.subtract(exact["final_mm"], exact["floor_mm"])))}}

"""Baseline (b): direct gradient co-design through the differentiable exact solver.

The paper could not do this: its SLSQP model gave no gradients. Ours does, so the design
parameters u (unconstrained; φ = lo + (hi − lo) σ(u), :class:`DesignSpace`) are torch leaf
tensors optimised with the policy, no proxy. The scheme alternates, per round:

1. ``ppo_updates`` PPO updates of the policy on the current design φ(u) (detached);
2. one Adam step on u along the analytic gradient of the return of the *deterministic*
   policy rolled out for the full horizon through the exact model: J(u) = mean over
   ``batch`` rollouts of Σ_t −‖x_ee,t − x_goal‖² (the 2 mm bonus is a step function and
   carries no gradient). The gradient flows through every equilibrium, the forward
   kinematics and the policy's dependence on the observed state; the policy's own weights
   are held fixed in this step (PPO owns them).

Both use the same reward and horizon, so the design climbs the task return the policy is
trained on; PPO keeps the policy adapted to the slowly moving design.

Two optional stages (:class:`StagesConfig`, config section ``stages``; for direct and MORPH
runs alike) use the same differentiable model outside the loop:

- before training, a *static search* (:func:`static_search`) minimises the tip's
  distance to a fixed goal jointly over design and one winch command, batched over the
  designs: it answers "which buildable chain can hold its tip there at all?" in seconds,
  which a policy gradient only finds by luck when the goal needs, say, a chain pre-bent
  backwards by its elastic bands;
- after training, a *refinement* (:func:`refine_design`) moves the design along the gradient of
  the deterministic policy's final distance, the policy frozen: the design absorbs the last
  millimetres that a stochastic-policy gradient resolves slowly.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import torch

from tentacle_model.checks import check_number

from .design_space import DesignSpace
from .env import ReachConfig, build_errors, built, rollout, settle
from .config_fields import check_fields
from .method import Method
from .robust import REFINE_LOSSES


@dataclasses.dataclass
class DirectConfig:
    """Hyperparameters of the design step.

    Attributes:
        design_lr: Adam learning rate on u (unconstrained; 0.05 moves a parameter in the
            middle of its range by about 1 % of the range per step).
        ppo_updates: PPO updates between design steps, >= 1.
        batch: rollouts per design gradient (goals and initial states as the task samples
            them), >= 1.
        start_inset: a free parameter of the start design on (or nearer than this to) a bound
            starts this fraction of its range inside, in [0, 0.5). At a bound the sigmoid map
            has slope ~1e-4 and Adam's steps of ~design_lr in u take hundreds of updates to
            get off it (E2's pre-elongations start at their bound, 0).

    """

    design_lr: float = 0.05
    ppo_updates: int = 1
    batch: int = 16
    start_inset: float = 0.0

    def __post_init__(self):
        check_number("direct.design_lr", self.design_lr, positive=True)
        # an open upper bound, which check_number does not write
        if not 0 <= self.start_inset < 0.5:
            raise ValueError(f"direct.start_inset: must be in [0, 0.5), got {self.start_inset}")
        for name in ("ppo_updates", "batch"):
            check_number(f"direct.{name}", getattr(self, name), int, minimum=1)

    @classmethod
    def from_dict(cls, data: dict) -> "DirectConfig":
        check_fields(cls, data, "direct")
        return cls(**data)


class DirectDesign:
    """The design leaf tensor u, its Adam state and the gradient step of the scheme above."""

    def __init__(self, space: DesignSpace, task: ReachConfig, config: DirectConfig, u0: torch.Tensor | None = None):
        self.space, self.task, self.cfg = space, task, config
        self.u = (space.encode(inset=config.start_inset) if u0 is None else u0.detach().clone().double()).requires_grad_(True)
        self.optimizer = torch.optim.Adam([self.u], lr=config.design_lr)

    def tensors(self) -> dict:
        """Design tensors of the current u (detached: for the environment)."""
        with torch.no_grad():
            return self.space.tensors(self.u)

    def step(self, agent, env) -> dict:
        """One Adam step on u from the deterministic rollout's return; env samples the goals
        and initial states (its generator advances, so a resumed run repeats them)."""
        with torch.no_grad():
            start = env.initial_state()
        b = min(self.cfg.batch, env.num_envs)
        goals, init = start["goal"][:b], start["winch_angles"][:b]
        # Parameters of the policy take no gradient here: only u is a leaf we ask about.
        out = rollout(self.space.tensors(self.u), self.task, lambda o: agent(o).double(), goals, init)
        loss = -out["return"].mean()
        (grad,) = torch.autograd.grad(loss, [self.u])
        self.optimizer.zero_grad()
        self.u.grad = grad
        self.optimizer.step()
        return {"design_return": out["return"].mean().item(),
                "design_final_distance": out["final_distance"].mean().item(), "design_grad_norm": grad.norm().item()}

    def state_dict(self) -> dict:
        return {"u": self.u.detach().clone(), "optimizer": self.optimizer.state_dict()}

    def load_state_dict(self, data: dict) -> None:
        with torch.no_grad():
            self.u.copy_(data["u"])
        self.optimizer.load_state_dict(data["optimizer"])

    def reset(self, u: torch.Tensor) -> None:
        """Restart from another design (fresh Adam state)."""
        with torch.no_grad():
            self.u.copy_(u)
        self.optimizer = torch.optim.Adam([self.u], lr=self.cfg.design_lr)


@dataclasses.dataclass
class StagesConfig:
    """The exact-model stages around training (config section ``stages``), for the methods
    that optimise a design (direct and MORPH; see the module docstring).

    Attributes:
        warm_start: random designs of the static search before training (0: none). The
            search also starts from the base design; its goal is the task's goal, or the
            centre of the goal disk.
        warm_start_iters: Adam iterations of the static search, >= 1.
        refine_steps: design-gradient steps on the final distance after training (0: none).
        refine_lr: Adam learning rate on u of the refinement, > 0.
        refine_batch: rollouts per refinement gradient, >= 1 (1 for a fixed goal and start).
        warm_start_builds: builds of each candidate the static search must also reach the goal
            on (the task's fabrication tolerances; 0: the design alone), >= 0.
        policy_refine_steps: exact-gradient steps on the policy after the design refinement
            (:func:`tentacle_codesign.robust.refine_policy`, over builds and the rig's sensing
            as the task draws them; 0: none), >= 0.
        policy_refine_batch: its rollouts, >= 1; policy_refine_lr: its Adam step, > 0.
        policy_refine_design_lr: > 0 moves the design with the policy in that stage (Adam
            step on u), 0 keeps it.
        policy_refine_loss: its objective over the final distances, "squared" (their mean
            square) or "distance" (their mean; :data:`tentacle_codesign.robust.REFINE_LOSSES`).
    """

    warm_start: int = 0
    warm_start_iters: int = 300
    refine_steps: int = 0
    refine_lr: float = 0.01
    refine_batch: int = 1
    warm_start_builds: int = 0
    policy_refine_steps: int = 0
    policy_refine_batch: int = 256
    policy_refine_lr: float = 1e-3
    policy_refine_design_lr: float = 0.0
    policy_refine_loss: str = "squared"

    def __post_init__(self):
        check_number("stages.refine_lr", self.refine_lr, positive=True)
        check_number("stages.policy_refine_lr", self.policy_refine_lr, positive=True)
        if self.policy_refine_loss not in REFINE_LOSSES:
            raise ValueError(f"stages.policy_refine_loss: must be one of {REFINE_LOSSES}, got {self.policy_refine_loss!r}")
        check_number("stages.policy_refine_design_lr", self.policy_refine_design_lr, minimum=0)
        for name, least in (("warm_start", 0), ("warm_start_iters", 1), ("refine_steps", 0), ("refine_batch", 1),
                            ("warm_start_builds", 0), ("policy_refine_steps", 0), ("policy_refine_batch", 1)):
            setattr(self, name, check_number(f"stages.{name}", getattr(self, name), int, minimum=least))

    @property
    def active(self) -> bool:
        """Whether a stage moves the design (which method ``fixed`` may not)."""
        return self.warm_start > 0 or self.refine_steps > 0 or (self.policy_refine_steps > 0
                                                                 and self.policy_refine_design_lr > 0)

    @classmethod
    def from_dict(cls, data: dict) -> "StagesConfig":
        check_fields(cls, data, "stages")
        return cls(**data)


def refine_design(space: DesignSpace, task: ReachConfig, policy, u: torch.Tensor, goals: torch.Tensor,
                  init_winch: torch.Tensor, steps: int, lr: float, errors: dict | None = None) -> tuple[torch.Tensor, dict]:
    """Adam on u along the gradient of the deterministic policy's mean squared final distance
    on the exact model, the policy frozen; returns the best u seen and the curve.

    Args:
        policy: observations (E, obs_dim) float64 -> actions (E, M) in [-1, 1].
        u: (D,) start design; goals (E, 2) m and init_winch (E, M) rad the rollouts' starts.
        errors: optional fabrication errors of E builds (:func:`~tentacle_codesign.env.build_errors`):
            rollout e plays on build e, so the design is refined for the builds, not for itself.
    """
    u = u.detach().clone().double().requires_grad_(True)
    optimizer = torch.optim.Adam([u], lr=lr)
    best, best_u, curve = float("inf"), u.detach().clone(), []
    for k in range(int(steps) + 1):
        design = space.tensors(u)
        out = rollout(design if errors is None else built(design, errors), task, policy, goals, init_winch)
        # from the tip, not final_distance: the sqrt's gradient at a distance of exactly 0 is NaN
        loss = ((out["end_effector"][-1] - goals) ** 2).sum(-1).mean()
        curve.append(loss.sqrt().item())
        if curve[-1] < best:
            best, best_u = curve[-1], u.detach().clone()
        if k == steps:
            break
        (grad,) = torch.autograd.grad(loss, [u])
        optimizer.zero_grad()
        u.grad = grad
        optimizer.step()
    return best_u, {"rms_final_distance_before_m": curve[0], "rms_final_distance_after_m": best,
                    "steps": int(steps), "curve_m": curve}


def static_search(space: DesignSpace, goal, samples: int, iters: int, seed: int = 0,
                  lr: float = 0.1, tolerance: float = 1e-4, builds: int = 0,
                  tolerances: dict | None = None) -> tuple[torch.Tensor, dict]:
    """Designs that can hold the tip at ``goal``: min over (φ, θ_A) of ‖x_ee(φ, θ_A) − goal‖².

    Multi-start Adam, batched: the base design and ``samples`` designs uniform in the bounds
    (seeded), each with its own winch command θ_A per goal inside the winch limits (a
    sigmoid map like the design's), all solved at once on the exact model; the learning rate
    decays to 1 % by a cosine schedule. A candidate's distance is its worst over the goals.
    Of the candidates that end within ``tolerance`` (m), the one nearest the base design
    (unit coordinates of :meth:`DesignSpace.to_unit`) wins: the least re-fabrication.
    Without any, the one with the smallest distance.

    With ``builds`` > 0 a candidate must also hold the tip at each goal on that many builds of
    it (``tolerances``: field -> ± m, :func:`~tentacle_codesign.env.build_errors`; drawn once),
    each build with its own winch command, as a closed-loop policy would find it: a design
    that reaches a goal only on a fold of its workspace (a slack tendon, a winch at its limit)
    loses it on most builds, and its distance is then its worst build's.

    Args:
        goal: (2,) or (G, 2) m, base frame: one goal, or goals one design must reach each.
    Returns:
        (u (D,) of the chosen design, info with its ``distance_m``, ``winch_angles`` ((M,) or
        (G, M) rad, as ``goal``), ``reached`` (candidates within tolerance), ``candidates``
        and ``tolerance_m``).
    """
    for name, value in (("samples", samples), ("iters", iters)):
        check_number(f"static_search.{name}", value, int, minimum=1)
    target = torch.as_tensor(np.array(goal, dtype=np.float64))
    single = target.dim() == 1
    target = target.reshape(-1, 2)
    n_goals, rows = target.shape[0], target.shape[0] * (int(builds) + 1)
    g = torch.Generator().manual_seed(int(seed))
    x = torch.rand(int(samples), space.dim, generator=g, dtype=torch.float64).clamp(0.01, 0.99)
    u = torch.cat([space.encode(inset=0.02)[None], x.log() - (-x).log1p()]).requires_grad_(True)
    lim = torch.tensor(np.array(space.base.winch_limits, dtype=np.float64))
    lo, hi = lim[:, 0], lim[:, 1]
    v = (0.5 * torch.randn(u.shape[0], rows, lim.shape[0], generator=g, dtype=torch.float64)).requires_grad_(True)
    errors = None
    if int(builds) > 0:   # row (goal j, build b): build 0 is the design itself
        errors = build_errors(tolerances or {}, space.tensors(u[0].detach()), int(builds) + 1, g)
        errors = {f: torch.cat([torch.zeros_like(e[:1]), e[1:]]).repeat((n_goals * u.shape[0],) + (1,) * (e.dim() - 1))
                  for f, e in errors.items()}
        target = target.repeat_interleave(int(builds) + 1, 0)
    optimizer = torch.optim.Adam([u, v], lr=lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=int(iters), eta_min=0.01 * lr)

    def squared_distances():   # (K, rows) m²; no sqrt: its gradient at a goal hit exactly is NaN
        design = space.tensors(u.repeat_interleave(rows, 0))
        if errors is not None:
            design = built(design, errors)
        _, _, ee = settle(design, (lo + (hi - lo) * torch.sigmoid(v)).reshape(-1, lim.shape[0]))
        return ((ee.reshape(u.shape[0], rows, 2) - target) ** 2).sum(-1)

    for _ in range(int(iters)):
        # a sum: each candidate's gradient is its own (Adam normalises the scale per entry)
        loss = squared_distances().sum()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        schedule.step()
    with torch.no_grad():
        d = squared_distances().max(-1).values.sqrt().nan_to_num(nan=torch.inf)
        change = ((torch.sigmoid(u) - torch.as_tensor(space.to_unit())) ** 2).sum(-1)
        ok = d < tolerance
        pick = int(torch.where(ok, change, torch.inf).argmin()) if bool(ok.any()) else int(d.argmin())
        wa = (lo + (hi - lo) * torch.sigmoid(v[pick]))[::int(builds) + 1]   # the design's own commands
    return u[pick].detach().clone(), {"distance_m": float(d[pick]), "winch_angles": (wa[0] if single else wa).tolist(),
                                      "reached": int(ok.sum()), "candidates": int(u.shape[0]),
                                      "tolerance_m": float(tolerance), "builds": int(builds)}


class DirectMethod(Method):
    """Method (b) for :class:`~tentacle_codesign.training.Run`: PPO on the current design φ(u),
    and every ``direct.ppo_updates`` updates one exact-gradient step on u (:class:`DirectDesign`)."""

    name = "direct"

    def __init__(self, config, space: DesignSpace, base, ppo_config):
        super().__init__(config, space, base, ppo_config)
        self.direct = DirectDesign(space, config.task, config.direct)

    def bind(self, ppo) -> None:
        self.env.set_design(self.direct.tensors())   # after PPO's reset: its first states are the base design's

    def after_update(self, iteration: int, agent) -> dict:
        if iteration % self.cfg.direct.ppo_updates:
            return {}
        stats = self.direct.step(agent, self.env)
        self.env.set_design(self.direct.tensors())
        return stats

    def design(self):
        return self.space.decode(self.direct.u)

    def design_u(self) -> torch.Tensor:
        return self.direct.u

    def set_design_u(self, u: torch.Tensor) -> None:
        self.direct.reset(u)
        self.env.set_design(self.direct.tensors())

    def state_dict(self) -> dict:
        return self.direct.state_dict()

    def load_state_dict(self, data: dict) -> None:
        self.direct.load_state_dict(data)
        self.env.set_design(self.direct.tensors())

"""The reaching task as a vectorised torch environment on the exact model (paper Sec. III-C).

MDP of one environment (units SI):

- state / observation, float64, shape (obs_dim,) = (N + M + 2 [+ 2],):
  θ_J joint angles (N, rad), θ_A winch angles (M, rad), x_ee end-effector position in the
  base frame (2, m) and, for a multi-goal task only, the goal x_goal (2, m).
  θ_A is the winch angle the chain actually follows: a winch commanded beyond what the
  chain can give up within its stops stalls there (the model's effective winch angle),
  as a real servo stalls against a taut tendon.
- action a ∈ [-1, 1]^M (clipped), mapped per :attr:`ReachConfig.action_mode`:
  ``"absolute"``: θ_A = lo + (a + 1)/2 (hi − lo) within the design's winch_limits;
  ``"increment"``: θ_A ← clip(θ_A + max_step · a, lo, hi), at most ``max_step`` rad per
  step, as a position-controlled servo moves.
- transition: the quasi-static equilibrium θ_J = f_φ(θ_A) of the exact solver
  (:func:`tentacle_model.solve_arrays`), then x_ee by forward kinematics.
- reward: −‖x_ee − x_goal‖² (m²) + ``bonus`` when ‖x_ee − x_goal‖ < ``bonus_radius``
  (2 mm). The paper prints r = ‖·‖² + b; a reward that grows with the distance would
  drive the tip away, so the sign is taken as a misprint.
- episodes last ``horizon`` steps (no early termination: the policy must hold the tip at
  the goal); the final distance is the distance after the last step. Environments reset
  themselves when they end (auto-reset); the observation returned then is the first of the
  new episode and the last one of the old is in ``info["final_obs"]``.

The paper's goals (a, b) are (b, a) in our base frame: :func:`paper_goal_to_base`.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import torch

from tentacle_model import FIELDS, TendonDesign, end_effector, solve_arrays
from tentacle_model.checks import check_number

from .design_space import design_tensors
from .config_fields import check_fields

ACTION_MODES = ("absolute", "increment")


def paper_goal_to_base(a: float, b: float) -> tuple[float, float]:
    """A goal (a, b) as printed in the paper, in m, to our base frame (x, y) = (b, a).

    The paper's second coordinate runs along the straight chain (our x) and its first
    towards the flexion side (our y, to the chain's left); see README, "The model".
    """
    return (float(b), float(a))


# ReachConfig's number fields -> their rule (tentacle_model.checks), units as its docstring says
_NUMBER_RULES = {
    "max_step": dict(positive=True, unit="rad"), "bonus_radius": dict(positive=True, unit="m"),
    "bonus": dict(minimum=0), "goal_radius": dict(minimum=0, unit="m"),
    "init_winch_noise": dict(minimum=0, unit="rad"), "radius_error": dict(minimum=0, unit="m"),
    "length_error": dict(minimum=0, unit="m"), "pre_elongation_error": dict(minimum=0, unit="m"),
    "joint_noise": dict(minimum=0, unit="rad"), "tip_noise": dict(minimum=0, unit="m"),
    "winch_noise": dict(minimum=0, unit="rad"), "servo_error": dict(minimum=0, unit="rad"),
    "obs_lag": dict(minimum=0, maximum=1),  # a fraction of the step
}


@dataclasses.dataclass(frozen=True)
class ReachConfig:
    """Task parameters of the reaching environment.

    Attributes:
        goal: (x, y) fixed goal in the base frame, m. Exactly one of ``goal`` and
            ``goal_center`` is set.
        goal_center: (x, y) centre of the multi-goal disk, m; each episode samples its goal
            uniformly in the disk of radius ``goal_radius`` and the goal joins the observation.
        goal_radius: radius of that disk, m (E3: 0.05).
        horizon: steps per episode, > 0.
        action_mode: "absolute" or "increment" (see the module docstring).
        max_step: largest winch move per step in "increment" mode, rad, > 0.
        bonus: reward bonus b within ``bonus_radius`` of the goal, >= 0.
        bonus_radius: m, > 0 (the paper: 2 mm).
        init_winch_noise: initial winch angles are uniform in ±this (clipped to the winch
            limits), rad, >= 0; 0 starts every episode from the straight, unwound chain.
        radius_error, length_error, pre_elongation_error: fabrication errors, m, >= 0. Each
            episode is played on its own build of the design: every R^F_ij, L_j and l_pre_j
            off by a uniform error within ± these (l_pre clipped at 0), hidden from the
            observation, so a policy learns to reach on the builds a printer and a slider
            make (:func:`build_errors`). 0 (default): every episode on the exact design.
        joint_noise: std of the observed θ_J, rad (the camera estimator: about 0.001,
            ``bench/bench_vision.py``'s p95 of 0.002 rad), >= 0.
        tip_noise: std of each observed coordinate of x_ee, m (the camera: about 0.0002), >= 0.
        winch_noise: std of the observed θ_A, rad (the XM430 encoder's 0.0015 rad step:
            about 0.0005), >= 0.
        servo_error: every winch ends uniform within ± this of its command (clipped to
            the winch limits), rad, >= 0: the servo's tracking error under the tendon load
            (the policy node's settle rule accepts 0.02 rad).
        obs_lag: the observed θ_J and x_ee come from a camera frame that lags the end of
            the step by a uniform fraction in [0, obs_lag] of the step's motion, in [0, 1].
        The last five are the rig's sensing and actuation (:func:`sense`, :func:`servo`);
        0 (default): the policy observes the exact state and the winch reaches its command.
    """

    goal: tuple[float, float] | None = None
    goal_center: tuple[float, float] | None = None
    goal_radius: float = 0.0
    horizon: int = 50
    action_mode: str = "increment"
    max_step: float = 0.25
    bonus: float = 0.01
    bonus_radius: float = 0.002
    init_winch_noise: float = 0.0
    radius_error: float = 0.0
    length_error: float = 0.0
    pre_elongation_error: float = 0.0
    joint_noise: float = 0.0
    tip_noise: float = 0.0
    winch_noise: float = 0.0
    servo_error: float = 0.0
    obs_lag: float = 0.0

    def __post_init__(self):
        if (self.goal is None) == (self.goal_center is None):
            raise ValueError("goal / goal_center: set exactly one (a fixed goal or a multi-goal disk)")
        for name in ("goal", "goal_center"):
            value = getattr(self, name)
            if value is not None:
                v = tuple(float(x) for x in value)
                if len(v) != 2 or not all(np.isfinite(v)):
                    raise ValueError(f"{name}: must be two finite numbers (x, y) in m, got {value!r}")
                object.__setattr__(self, name, v)
        object.__setattr__(self, "horizon", check_number("horizon", self.horizon, int, minimum=1))
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode: must be one of {ACTION_MODES}, got {self.action_mode!r}")
        for name, rule in _NUMBER_RULES.items():
            object.__setattr__(self, name, check_number(name, getattr(self, name), **rule))

    @property
    def multi_goal(self) -> bool:
        return self.goal_center is not None

    @property
    def build_tolerances(self) -> dict:
        """Field -> ± fabrication error (m) of :func:`build_errors`."""
        return {"flexion_radii": self.radius_error, "link_lengths": self.length_error,
                "pre_elongation": self.pre_elongation_error}

    @property
    def noisy(self) -> bool:
        """Whether the policy senses and actuates like the rig (noise, lag, servo error)."""
        return any(getattr(self, f) > 0 for f in SENSING_FIELDS)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "ReachConfig":
        check_fields(cls, data, "task")
        return cls(**data)


# -- the transition, as plain functions (shared by the environment and differentiable rollouts)

def settle(design: dict, winch_angles: torch.Tensor):
    """Equilibrium for winch commands (E, M) rad: (θ_J (E, N) rad, θ_A,eff (E, M) rad, x_ee (E, 2) m).

    Differentiable in the design tensors and the command.
    """
    eq = solve_arrays(design["flexion_radii"], design["winch_radii"], design["extension_radius"],
                      design["pre_elongation"], design["joint_limits"], design["stiffness"],
                      winch_angles)
    return eq.joint_angles, eq.effective_winch_angles, end_effector(eq.joint_angles, design["link_lengths"])


BUILT_FIELDS = ("flexion_radii", "link_lengths", "pre_elongation")


def build_errors(tolerances: dict, design: dict, count: int, generator: torch.Generator) -> dict:
    """Fabrication errors of ``count`` builds: field -> (count, *shape) m, uniform in
    ±``tolerances[field]`` for the fields of :data:`BUILT_FIELDS` (the shapes of ``design``'s
    shared tensors)."""
    out = {}
    for f in BUILT_FIELDS:
        shape = design[f].shape[-(2 if f == "flexion_radii" else 1):]
        u = torch.rand((count,) + tuple(shape), generator=generator, dtype=torch.float64, device=generator.device)
        out[f] = float(tolerances[f]) * (2 * u - 1)
    return out


def built(design: dict, errors: dict) -> dict:
    """Design tensors of builds: ``design`` plus :func:`build_errors` (per build; l_pre >= 0)."""
    out = dict(design)
    for f in BUILT_FIELDS:
        out[f] = design[f] + errors[f]
    out["pre_elongation"] = out["pre_elongation"].clamp(min=0.0)
    return out


def command(config: ReachConfig, design: dict, winch_angles: torch.Tensor, action: torch.Tensor):
    """The winch command (E, M) rad for actions (E, M) in [-1, 1] (clipped) from winch angles θ_A."""
    a = action.to(winch_angles.dtype).clamp(-1.0, 1.0)
    lo, hi = design["winch_limits"][..., 0], design["winch_limits"][..., 1]
    if config.action_mode == "absolute":
        return lo + 0.5 * (a + 1.0) * (hi - lo)
    return torch.minimum(torch.maximum(winch_angles + config.max_step * a, lo), hi)


def reward(config: ReachConfig, ee: torch.Tensor, goal: torch.Tensor):
    """(reward (E,), distance (E,) m) for tip positions and goals (E, 2) m."""
    sq = ((ee - goal) ** 2).sum(-1)
    dist = sq.sqrt()
    return -sq + config.bonus * (dist < config.bonus_radius).to(sq.dtype), dist


SENSING_FIELDS = ("joint_noise", "tip_noise", "winch_noise", "servo_error", "obs_lag")


def sense(config: ReachConfig, generator: torch.Generator, joint_angles, winch_angles, ee, previous=None):
    """What the rig's sensors report of a state: (θ_J, θ_A, x_ee) with the task's sensor noise,
    and the camera's lag towards ``previous`` = (θ_J, x_ee) before the step (None: no lag).
    Draws only for the nonzero fields, so a noise-free task leaves the generator as it was."""
    c, e = config, joint_angles.shape[0]
    kw = {"generator": generator, "dtype": joint_angles.dtype, "device": joint_angles.device}
    if c.obs_lag > 0 and previous is not None:
        lag = c.obs_lag * torch.rand(e, 1, **kw)
        joint_angles = joint_angles + lag * (previous[0] - joint_angles)
        ee = ee + lag * (previous[1] - ee)
    if c.joint_noise > 0:
        joint_angles = joint_angles + c.joint_noise * torch.randn(joint_angles.shape, **kw)
    if c.winch_noise > 0:
        winch_angles = winch_angles + c.winch_noise * torch.randn(winch_angles.shape, **kw)
    if c.tip_noise > 0:
        ee = ee + c.tip_noise * torch.randn(ee.shape, **kw)
    return joint_angles, winch_angles, ee


def servo(config: ReachConfig, generator: torch.Generator, design: dict, target: torch.Tensor) -> torch.Tensor:
    """Where the winches end for a command (E, M) rad: within ± ``servo_error`` of it, inside the limits."""
    if config.servo_error == 0:
        return target
    u = torch.rand(target.shape, generator=generator, dtype=target.dtype, device=target.device)
    lim = design["winch_limits"]
    return torch.minimum(torch.maximum(target + config.servo_error * (2 * u - 1), lim[..., 0]), lim[..., 1])


def observe(config: ReachConfig, joint_angles, winch_angles, ee, goal):
    parts = [joint_angles, winch_angles, ee] + ([goal] if config.multi_goal else [])
    return torch.cat(parts, -1)


#: Dimensions of each design field of one design (a leading batch axis adds one).
FIELD_DIMS = {"flexion_radii": 2, "winch_radii": 1, "extension_radius": 0, "pre_elongation": 1,
              "link_lengths": 1, "stiffness": 0, "joint_limits": 2, "winch_limits": 2}


def check_design(design, num_envs: int | None = None) -> dict:
    """Design tensors (float64, detached) from a TendonDesign or a dict; each field has its
    own shape (shared) or a leading axis of num_envs (one design per environment)."""
    if isinstance(design, TendonDesign):
        return design_tensors(design)
    if not isinstance(design, dict):
        raise TypeError(f"design: expected a TendonDesign or a dict of tensors, got {type(design).__name__}")
    missing = [f for f in FIELDS if f not in design]
    if missing:
        raise ValueError(f"design: missing field(s) {missing}")
    ref = FIELD_DIMS
    out = {}
    for f in FIELDS:
        t = torch.as_tensor(design[f]).detach().double()
        if t.dim() == ref[f] + 1 and num_envs is not None and t.shape[0] != num_envs:
            raise ValueError(f"design.{f}: leading axis must be num_envs={num_envs}, got shape {tuple(t.shape)}")
        if t.dim() not in (ref[f], ref[f] + 1):
            raise ValueError(f"design.{f}: expected {ref[f]} dims (shared) or {ref[f] + 1} (per env), "
                             f"got shape {tuple(t.shape)}")
        out[f] = t
    return out


def sample_goals(config: ReachConfig, count: int, generator: torch.Generator) -> torch.Tensor:
    """Goals (count, 2) m as the task draws them: its fixed goal, or uniform (by area) in its
    goal disk (draws from ``generator`` only then; on the generator's device)."""
    c, device = config, generator.device
    if not c.multi_goal:
        return torch.tensor(c.goal, dtype=torch.float64, device=device).expand(count, 2)
    # uniform in the disk: radius ∝ sqrt(u)
    u = torch.rand(count, 2, generator=generator, device=device, dtype=torch.float64)
    r, phi = c.goal_radius * u[:, 0].sqrt(), 2 * np.pi * u[:, 1]
    centre = torch.tensor(c.goal_center, dtype=torch.float64, device=device)
    return centre + torch.stack([r * phi.cos(), r * phi.sin()], -1)


class TentacleReachEnv:
    """E reaching environments on the exact model, batched in torch (float64).

    Args:
        design: a :class:`TendonDesign`, or design tensors (one shared design, or a leading
            axis E: one design per environment). See :meth:`set_design`.
        config: the task (:class:`ReachConfig`).
        num_envs: E.
        seed: seeds the goal and initial-state sampler (:attr:`generator`).
        device: torch device.

    Interface (shared with :class:`tentacle_codesign.ppo.GymVectorAdapter`):
    ``reset(seed=None) -> obs (E, obs_dim)``;
    ``step(action (E, act_dim)) -> obs, reward (E,), terminated (E,), truncated (E,), info``
    with ``info = {"final_obs": (E, obs_dim), "done": (E,) bool, "episode_return": (K,),
    "final_distance": (K,) m}`` (K the environments that just ended).
    """

    def __init__(self, design, config: ReachConfig, num_envs: int = 1, seed: int = 0, device="cpu"):
        check_number("num_envs", num_envs, int, minimum=1)
        self.config = config
        self.num_envs = int(num_envs)
        self.device = torch.device(device)
        self.generator = torch.Generator(self.device).manual_seed(int(seed))
        self.set_design(design)
        m, n = self.design["flexion_radii"].shape[-2:]
        self.num_winches, self.num_joints = int(m), int(n)
        self.obs_dim = n + m + 2 + (2 if config.multi_goal else 0)
        self.act_dim = int(m)
        self.state = None

    def set_design(self, design) -> None:
        """Swap the hardware (takes effect from the next step; detached from any graph)."""
        tensors = check_design(design, self.num_envs)
        self.design = {k: v.to(self.device) for k, v in tensors.items()}

    # -- state

    def initial_state(self, goals: torch.Tensor | None = None) -> dict:
        """A fresh state for all E environments (samples goals and initial winch angles)."""
        e, c = self.num_envs, self.config
        goals = sample_goals(c, e, self.generator) if goals is None else goals
        wa = torch.zeros(e, self.num_winches, dtype=torch.float64, device=self.device)
        if c.init_winch_noise > 0:
            wa = c.init_winch_noise * (2 * torch.rand(wa.shape, generator=self.generator, device=self.device,
                                                      dtype=torch.float64) - 1)
        lim = self.design["winch_limits"]
        wa = torch.minimum(torch.maximum(wa, lim[..., 0]), lim[..., 1])
        # a state entry per field (the auto-reset and checkpoints treat every entry alike)
        errors = {f"build_error_{f}": v for f, v in
                  build_errors(c.build_tolerances, self.design, e, self.generator).items()} if self.builds else {}
        theta, wa, ee = settle(self._design_of(errors), wa)
        state = {"joint_angles": theta, "winch_angles": wa, "end_effector": ee, "goal": goals.clone(),
                 "t": torch.zeros(e, dtype=torch.long, device=self.device),
                 "episode_return": torch.zeros(e, dtype=torch.float64, device=self.device), **errors}
        if c.noisy:   # what the policy sees, drawn once per state (a state entry like the others)
            state["observation"] = observe(c, *sense(c, self.generator, theta, wa, ee), goals)
        return state

    @property
    def builds(self) -> bool:
        """Whether episodes play on builds with fabrication errors (the task's tolerances)."""
        return any(v > 0 for v in self.config.build_tolerances.values())

    def build_errors_of(self, state: dict) -> dict | None:
        """The fabrication errors of each environment's build in a state (:func:`build_errors`),
        or None when episodes play on the exact design."""
        if not self.builds:
            return None
        return {f: state[f"build_error_{f}"] for f in BUILT_FIELDS}

    def _design_of(self, state: dict) -> dict:
        """The design each environment plays on: its episode's build, or the exact design."""
        errors = self.build_errors_of(state)
        return self.design if errors is None else built(self.design, errors)

    def observation(self) -> torch.Tensor:
        s = self.state
        if "observation" in s:
            return s["observation"]
        return observe(self.config, s["joint_angles"], s["winch_angles"], s["end_effector"], s["goal"])

    @torch.no_grad()
    def reset(self, seed: int | None = None) -> torch.Tensor:
        if seed is not None:
            self.generator.manual_seed(int(seed))
        self.state = self.initial_state()
        return self.observation()

    def transition(self, action: torch.Tensor):
        """Next (θ_J (E, N) rad, θ_A (E, M) rad, x_ee (E, 2) m) from the current state and an
        action: the exact equilibrium of the winch command (MORPH's proxy env overrides this)."""
        target = command(self.config, self.design, self.state["winch_angles"], action)
        if self.config.servo_error > 0:
            target = servo(self.config, self.generator, self.design, target)
        return settle(self._design_of(self.state), target)

    @torch.no_grad()
    def step(self, action: torch.Tensor):
        if self.state is None:
            raise RuntimeError("step before reset")
        action = torch.as_tensor(action, device=self.device)
        if tuple(action.shape) != (self.num_envs, self.act_dim):
            raise ValueError(f"action: expected shape ({self.num_envs}, {self.act_dim}), got {tuple(action.shape)}")
        s, c = self.state, self.config
        theta, wa, ee = self.transition(action)
        r, dist = reward(c, ee, s["goal"])
        t = s["t"] + 1
        ret = s["episode_return"] + r
        self.state = {**s, "joint_angles": theta, "winch_angles": wa, "end_effector": ee, "t": t,
                      "episode_return": ret}
        if c.noisy:
            previous = (s["joint_angles"], s["end_effector"])
            self.state["observation"] = observe(c, *sense(c, self.generator, theta, wa, ee, previous), s["goal"])
        final_obs = self.observation()
        done = t >= c.horizon
        info = {"final_obs": final_obs, "done": done, "episode_return": ret[done], "final_distance": dist[done],
                "distance": dist}
        obs = final_obs
        if bool(done.any()):
            fresh = self.initial_state()
            for k, v in fresh.items():
                mask = done.reshape((-1,) + (1,) * (v.dim() - 1))
                self.state[k] = torch.where(mask, v, self.state[k])
            obs = self.observation()
        terminated = torch.zeros_like(done)
        return obs, r, terminated, done, info

    # -- checkpointing

    def state_dict(self) -> dict:
        return {"state": None if self.state is None else {k: v.clone() for k, v in self.state.items()},
                "generator": self.generator.get_state()}

    def load_state_dict(self, data: dict) -> None:
        self.state = None if data["state"] is None else {k: v.to(self.device) for k, v in data["state"].items()}
        self.generator.set_state(data["generator"])


def rollout(design: dict, config: ReachConfig, policy, goals: torch.Tensor, init_winch: torch.Tensor | None = None,
            horizon: int | None = None, generator: torch.Generator | None = None) -> dict:
    """Roll a deterministic policy through the exact model, differentiably.

    Args:
        design: design tensors (may require grad: the rollout is differentiable in them).
        policy: maps observations (E, obs_dim) float64 to actions (E, M) in [-1, 1].
        goals: (E, 2) m.
        init_winch: (E, M) rad initial winch angles (default 0).
        horizon: steps (default ``config.horizon``).
        generator: with one, the policy senses and the winches move as on the rig (the
            task's noise, lag and servo error, :func:`sense`, :func:`servo`; the noise is a
            constant of the graph, so the rollout stays differentiable); None: exact.

    Returns:
        dict with ``return`` (E,), ``final_distance`` (E,) m, ``distances`` (T, E) m,
        ``end_effector`` (T + 1, E, 2) m, ``winch_angles`` (T + 1, E, M) rad.
    """
    e = goals.shape[0]
    m = design["flexion_radii"].shape[-2]
    wa = torch.zeros(e, m, dtype=torch.float64, device=goals.device) if init_winch is None else init_winch
    noisy = generator is not None and config.noisy
    theta, wa, ee = settle(design, wa)
    seen = sense(config, generator, theta, wa, ee) if noisy else (theta, wa, ee)
    total = torch.zeros(e, dtype=torch.float64, device=goals.device)
    dists, ees, was = [], [ee], [wa]
    for _ in range(horizon or config.horizon):
        target = command(config, design, wa, policy(observe(config, *seen, goals)))
        previous = (theta, ee)
        theta, wa, ee = settle(design, servo(config, generator, design, target) if noisy else target)
        seen = sense(config, generator, theta, wa, ee, previous) if noisy else (theta, wa, ee)
        r, d = reward(config, ee, goals)
        total = total + r
        dists.append(d)
        ees.append(ee)
        was.append(wa)
    return {"return": total, "final_distance": dists[-1], "distances": torch.stack(dists),
            "end_effector": torch.stack(ees), "winch_angles": torch.stack(was)}

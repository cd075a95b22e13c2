"""MORPH: co-design through a neural hardware proxy (He et al. 2023; paper Sec. III-C, Eqs. 8-9).

The hardware map is q_φ(θ_J, θ_A) = (f_φ(θ_A), FK_φ(f_φ(θ_A))): the exact equilibrium
joint angles θ_J' (N, rad) for a winch command θ_A (M, rad), and the end effector x_ee'
(2, m) by forward kinematics (our quasi-static model does not depend on the current θ_J;
the proxy still receives it, as in the paper). A neural proxy h_ψ(θ_J, θ_A) stands in
for it. Outputs are compared in *scaled units*: θ_J' in rad and x_ee' / ``ee_scale``
(default 0.1 m, so 1 mm of tip weighs like 0.01 rad).

Read top to bottom, a MORPH run is:

1. **Start.** φ̂ = the base design (x̂ its unit coordinates in the DesignBounds box, see
   :meth:`DesignSpace.to_unit`). h is pre-trained by regression on q_φ̂ at
   ``pretrain_samples`` random commands uniform in the winch limits (θ_J input uniform in
   the joint limits), so the policy starts on a proxy of the real hardware.
2. **Policy in the proxy loop** (:class:`ProxyReachEnv`, :class:`MorphAgent`). The
   combined policy (:class:`MorphDist`) samples a motor action a ~ N(μ_θ(o), σ_a) from the
   observation o = (θ_J, θ_A, x_ee[, goal]) (μ_θ: the MLP of
   :class:`~tentacle_codesign.ppo.Agent`), turns it into the winch command
   θ_A' = command(θ_A, clip(a)) (increment or absolute, as the task says), and samples the
   hardware's outcome from the proxy, y ~ N(h_ψ(θ_J, θ_A'), σ_y) in scaled units. PPO's
   action is the pair (a, y) with log π = log N(a; μ_θ, σ_a) + log N(y; h_ψ(θ_J, θ_A'), σ_y),
   so the policy gradient reaches the policy through a and the proxy through y (MORPH's task
   gradient on the hardware: outcomes that earned return become more likely). The
   environment's transition *is* that sample: next state (θ_J = y[:N], θ_A',
   x_ee = ee_scale · y[N:]) and reward −‖x_ee − x_goal‖² + bonus on the predicted tip; the
   next state is a function of the state and the sampled action alone, as PPO assumes.
   Episodes start from the exact rest state of φ̂ and reset as in
   :class:`~tentacle_codesign.env.TentacleReachEnv`.
3. **PPO + hardware constraint.** Each update is a PPO update (``ppo.py``) of θ, σ_a, ψ,
   σ_y and the critic (the proxy at ``proxy_lr_scale`` of PPO's learning rate) on the loss
   L = L_PPO + α · mean over the minibatch of ‖h_ψ(θ_J, θ_A') − q_φ̂(θ_J, θ_A')‖²,
   the visited inputs (θ_J, θ_A') of this rollout and the exact targets q_φ̂ computed once
   per rollout at the current extracted design in one batched solve. The paper writes
   "+ α‖·‖²" inside a max; a reward for a *larger* mismatch would undo the constraint, so
   (as with the reward) the sign is taken as a misprint: the mismatch is penalised.
   The task gradient pulls h towards outcomes that earn return; the constraint keeps h a
   hardware map.
4. **Extraction** every ``extract_every`` updates: CMA-ES (``cma.CMAEvolutionStrategy``,
   box [0, 1]^D = the DesignBounds of the free fields, ``popsize`` candidates,
   ``cma_iterations`` generations, start x̂, step ``cma_sigma``) minimises
   E‖h_ψ(θ_J, θ_A') − q_φ(x)(θ_J, θ_A')‖² over ``extract_batch`` visited inputs of the
   last rollout; the q_φ of all candidates × inputs is one ``solve_arrays`` call per
   generation. The best candidate replaces φ̂ only if it matches h better than φ̂ does
   (elitist), and from then on is the constraint's target and the rest state.
5. **Result.** The run's design is the last extracted φ̂ (``design.yaml``); the policy is
   the motor policy clip(μ_θ) alone (``policy.pt``) and is evaluated on the *true* model of that
   design (the proxy is never used for a reported number).

Differences from the real env the policy meets at evaluation: on the proxy, θ_A in the
observation is the command (a real winch past the chain's stall point stops at the
effective angle) and the predicted θ_J carries the proxy's noise σ_y.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import torch
from torch import nn
from torch.distributions import Normal

from tentacle_model import end_effector, solve_arrays
from tentacle_model.checks import check_number

from .design_space import DesignSpace
from .env import ReachConfig, TentacleReachEnv, command, rollout
from .ppo import Agent, PPOConfig
from .config_fields import check_fields
from .method import Method


@dataclasses.dataclass
class MorphConfig:
    """Hyperparameters of MORPH (see the module docstring for where each enters).

    Attributes:
        alpha: weight α of the hardware constraint, >= 0 (scaled units², see ee_scale).
        extract_every: PPO updates between CMA-ES extractions, >= 1.
        ee_scale: m per scaled unit of the end-effector outputs, > 0.
        hidden: widths of the proxy MLP's hidden layers.
        init_log_std: initial log σ_y of the outcome Gaussian (scaled units; -3: 0.05 rad, 5 mm).
            The motor σ_a starts at ``ppo.init_log_std``.
        proxy_lr_scale: the proxy's learning rate relative to PPO's, > 0 (a proxy that moves
            fast moves the outcome mean by many σ_y within one update: huge PPO ratios).
        pretrain_samples, pretrain_steps, pretrain_lr: step 1's regression of h on q_φ0.
        popsize, cma_iterations, cma_sigma: CMA-ES population, generations, initial step
            (unit box coordinates).
        extract_batch: visited inputs the extraction matches h on, >= 1.
        reuse_outcome: the constraint reads the outcome mean h_ψ(θ_J, θ_A') that the policy's
            log-probability of the same minibatch already computed (on the same inputs when the
            task senses exactly) instead of a second pass of h: the same loss with one forward
            and backward pass of the proxy fewer per minibatch (``bench/bench_training.py``).
            False (default) keeps the two passes, bit for bit as the runs recorded with them.
    """

    alpha: float = 10.0
    extract_every: int = 5
    ee_scale: float = 0.1
    hidden: tuple = (128, 128)
    init_log_std: float = -3.0
    proxy_lr_scale: float = 0.1
    pretrain_samples: int = 8192
    pretrain_steps: int = 2000
    pretrain_lr: float = 3e-3
    popsize: int = 10
    cma_iterations: int = 30
    cma_sigma: float = 0.1
    extract_batch: int = 256
    reuse_outcome: bool = False

    def __post_init__(self):
        self.hidden = tuple(int(h) for h in self.hidden)
        check_number("morph.alpha", self.alpha, minimum=0)
        for name in ("ee_scale", "pretrain_lr", "cma_sigma", "proxy_lr_scale"):
            check_number(f"morph.{name}", getattr(self, name), positive=True)
        # popsize: CMA-ES needs two candidates a generation
        for name, least in (("extract_every", 1), ("pretrain_samples", 1), ("popsize", 2), ("cma_iterations", 1),
                            ("extract_batch", 1)):
            setattr(self, name, check_number(f"morph.{name}", getattr(self, name), int, minimum=least))
        check_number("morph.pretrain_steps", self.pretrain_steps, int, minimum=0)

    @classmethod
    def from_dict(cls, data: dict) -> "MorphConfig":
        check_fields(cls, data, "morph")
        return cls(**data)


# -- the hardware map q_φ and its proxy h_ψ

def hardware_map(design: dict, winch_angles: torch.Tensor, ee_scale: float) -> torch.Tensor:
    """q_φ in scaled units, (..., N + 2): exact θ_J' (rad) and x_ee' / ee_scale for commands
    θ_A (..., M) rad; design tensors may carry the same leading axes (one design per row)."""
    eq = solve_arrays(design["flexion_radii"], design["winch_radii"], design["extension_radius"],
                      design["pre_elongation"], design["joint_limits"], design["stiffness"], winch_angles)
    ee = end_effector(eq.joint_angles, design["link_lengths"])
    return torch.cat([eq.joint_angles, ee / ee_scale], -1)


class Proxy(nn.Module):
    """h_ψ(θ_J (E, N) rad, θ_A (E, M) rad) -> (E, N + 2) scaled units (see hardware_map).

    Inputs are divided by the half-ranges of the joint and winch limits; SiLU MLP.
    """

    def __init__(self, joint_limits: torch.Tensor, winch_limits: torch.Tensor, hidden=(128, 128)):
        super().__init__()
        n, m = joint_limits.shape[0], winch_limits.shape[0]
        self.register_buffer("in_scale", torch.cat([(joint_limits[:, 1] - joint_limits[:, 0]) / 2,
                                                    (winch_limits[:, 1] - winch_limits[:, 0]) / 2]).float())
        layers, width = [], n + m
        for h in hidden:
            layers += [nn.Linear(width, h), nn.SiLU()]
            width = h
        self.net = nn.Sequential(*layers, nn.Linear(width, n + 2))

    def forward(self, joint_angles: torch.Tensor, winch_angles: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([joint_angles, winch_angles], -1).float() / self.in_scale)


def fit_proxy(proxy: Proxy, design: dict, cfg: MorphConfig, generator: torch.Generator) -> float:
    """Regress h on q_φ of one design at random inputs (step 1); returns the final mean
    squared error, scaled units²."""
    lim_j, lim_a = design["joint_limits"], design["winch_limits"]
    k = cfg.pretrain_samples

    def uniform(lim):
        u = torch.rand(k, lim.shape[0], generator=generator, dtype=torch.float64)
        return lim[:, 0] + u * (lim[:, 1] - lim[:, 0])

    theta, wa = uniform(lim_j), uniform(lim_a)
    with torch.no_grad():
        target = hardware_map(design, wa, cfg.ee_scale).float()
    opt = torch.optim.Adam(proxy.parameters(), lr=cfg.pretrain_lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(1, cfg.pretrain_steps))
    batch = min(1024, k)
    loss = torch.tensor(float("nan"))
    for _ in range(cfg.pretrain_steps):
        idx = torch.randint(k, (batch,), generator=generator)
        loss = ((proxy(theta[idx], wa[idx]) - target[idx]) ** 2).sum(-1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    with torch.no_grad():
        return float(((proxy(theta, wa) - target) ** 2).sum(-1).mean())


# -- the combined policy and the proxy environment (step 2)

class MorphDist:
    """The combined policy's distribution of step 2: a ~ N(μ_θ(o), σ_a), y ~ N(h_ψ(θ_J, θ_A'(a)), σ_y).

    A sample is the concatenation [a (M), y (N + 2)]; ``log_prob`` and ``entropy`` are per
    component, (B, M + N + 2), as PPO sums them.
    """

    def __init__(self, agent: "MorphAgent", nobs: torch.Tensor, obs: torch.Tensor):
        self.agent, self.obs = agent, obs
        mean = agent.policy.actor_mean(nobs)
        self.motor = Normal(mean, agent.policy.actor_logstd.expand_as(mean).exp())
        self.command = self.outcome_mean = None

    def _outcome(self, a: torch.Tensor) -> Normal:
        self.command = self.agent.command(self.obs, a).detach()
        self.outcome_mean = self.agent.proxy(self.obs[:, :self.agent.n], self.command)
        return Normal(self.outcome_mean, self.agent.proxy_logstd.expand_as(self.outcome_mean).exp())

    def sample(self) -> torch.Tensor:
        a = self.motor.sample()
        return torch.cat([a, self._outcome(a).sample()], -1)

    def log_prob(self, action: torch.Tensor) -> torch.Tensor:
        a, y = action[:, :self.agent.m], action[:, self.agent.m:]
        return torch.cat([self.motor.log_prob(a), self._outcome(a).log_prob(y)], -1)

    def entropy(self) -> torch.Tensor:
        e_y = Normal(torch.zeros(()), self.agent.proxy_logstd.exp()).entropy()
        return torch.cat([self.motor.entropy(), e_y.expand(self.motor.loc.shape[0], -1)], -1)


class MorphAgent(nn.Module):
    """Motor policy (an :class:`Agent`) + proxy h + outcome log σ_y, behind Agent's interface.

    ``forward(obs)`` is the motor policy alone, clip(μ_θ(o)) (what is exported and evaluated);
    ``dist(nobs, obs)`` is :class:`MorphDist`; ``env_action(sample)`` hands the proxy env the
    winch command θ_A' of the sampled motor action and the sampled outcome y: (E, M + N + 2).
    """

    uses_raw_obs = True   # the outcome's mean is h_ψ of the raw (θ_J, θ_A')

    def __init__(self, policy: Agent, proxy: Proxy, task: ReachConfig, design: dict, num_joints: int,
                 init_log_std: float, proxy_lr_scale: float = 1.0):
        super().__init__()
        self.policy, self.proxy, self.task, self.n = policy, proxy, task, int(num_joints)
        self.m = policy.actor_logstd.numel()
        self.winch_limits = design["winch_limits"]
        self.proxy_logstd = nn.Parameter(torch.full((self.n + 2,), float(init_log_std)))
        self.proxy_lr_scale = float(proxy_lr_scale)
        self._last = None

    def param_groups(self) -> list[dict]:
        """PPO's optimiser groups: the policy (and σ_y) at PPO's rate, the proxy at proxy_lr_scale of it."""
        return [{"params": list(self.policy.parameters()) + [self.proxy_logstd]},
                {"params": list(self.proxy.parameters()), "lr_scale": self.proxy_lr_scale}]

    def update_obs_stats(self, obs):
        self.policy.update_obs_stats(obs)

    def normalize(self, obs):
        return self.policy.normalize(obs)

    def value(self, nobs):
        return self.policy.value(nobs)

    def forward(self, obs):
        return self.policy(obs)

    def command(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """θ_A' (E, M) rad for motor actions (clipped to [-1, 1]) from the observed θ_A."""
        wa = obs[:, self.n:self.n + self.m].double()
        return command(self.task, {"winch_limits": self.winch_limits}, wa, action)

    def dist(self, nobs, obs=None):
        if obs is None:
            raise ValueError("MorphAgent.dist: needs the raw observations (θ_J, θ_A)")
        self._last = MorphDist(self, nobs, obs)
        return self._last

    def env_action(self, sample):
        return torch.cat([self._last.command, sample[:, self.m:].double()], -1)


class ProxyReachEnv(TentacleReachEnv):
    """The reaching task with h's sampled prediction as the transition (step 2).

    ``act_dim`` is M + N + 2: the winch command (rad) and the sampled outcome (scaled units),
    as :meth:`MorphAgent.env_action` gives them. Every step records the proxy's inputs
    (θ_J, θ_A'); :meth:`constraint_data` gives them with the exact targets q_φ̂ at the current
    design, flattened step-major like PPO's batch. :meth:`begin_rollout` clears the record.
    """

    def __init__(self, design, config: ReachConfig, num_envs: int, ee_scale: float, seed: int = 0):
        super().__init__(design, config, num_envs=num_envs, seed=seed)
        self.ee_scale = float(ee_scale)
        self.act_dim = self.num_winches + self.num_joints + 2
        self.begin_rollout()

    def begin_rollout(self) -> None:
        self._inputs, self._data = [], None

    def transition(self, action):
        m, n = self.num_winches, self.num_joints
        cmd, y = action[:, :m], action[:, m:]
        self._inputs.append((self.state["joint_angles"].clone(), cmd.clone()))
        return y[:, :n], cmd, y[:, n:] * self.ee_scale

    @torch.no_grad()
    def constraint_data(self):
        """(θ_J (K, N) rad, θ_A' (K, M) rad, q_φ̂ (K, N + 2) scaled) of the rollout so far."""
        if self._data is None:
            if not self._inputs:
                raise RuntimeError("constraint_data: no steps recorded since begin_rollout")
            theta = torch.cat([t for t, _ in self._inputs])
            cmd = torch.cat([c for _, c in self._inputs])
            self._data = (theta, cmd, hardware_map(self.design, cmd, self.ee_scale).float())
        return self._data


# -- extraction (step 4)

def extract_design(proxy: Proxy, space: DesignSpace, joint_angles: torch.Tensor, winch_angles: torch.Tensor,
                   x0: np.ndarray, cfg: MorphConfig, seed: int) -> dict:
    """CMA-ES over the unit box of ``space`` for the design whose q_φ best matches h.

    Args:
        joint_angles, winch_angles: (B, N), (B, M) rad: the proxy inputs to match on.
        x0: (D,) start (the current design's unit coordinates).
        seed: CMA-ES seed (>= 0; the run's seed and update make it reproducible).

    Returns:
        dict with ``x`` (D,) the better of the CMA-ES best and x0, ``loss`` its mismatch
        (mean of ‖h − q_φ‖², scaled units²), ``loss_start`` the mismatch at x0, ``evaluations``.
    """
    b = joint_angles.shape[0]
    with torch.no_grad():
        target = proxy(joint_angles, winch_angles).double()

    def mismatch(xs: np.ndarray) -> np.ndarray:
        xs = torch.as_tensor(np.asarray(xs), dtype=torch.float64)
        design = space.unit_tensors(xs.repeat_interleave(b, 0))
        q = hardware_map(design, winch_angles.repeat(len(xs), 1), cfg.ee_scale)
        return ((q - target.repeat(len(xs), 1)) ** 2).sum(-1).reshape(len(xs), b).mean(-1).numpy()

    x0 = np.clip(np.asarray(x0, dtype=np.float64), 0.0, 1.0)
    loss_start = float(mismatch(x0[None])[0])
    import cma  # here, not at the top: it takes 2 s to import, and most processes never search

    es = cma.CMAEvolutionStrategy(x0, cfg.cma_sigma, {"bounds": [0.0, 1.0], "popsize": cfg.popsize,
                                                      "maxiter": cfg.cma_iterations, "seed": int(seed) + 1,
                                                      "verbose": -9, "verb_disp": 0, "verb_log": 0})
    best_x, best = x0, loss_start
    evaluations = 1
    while not es.stop():
        xs = es.ask()
        losses = mismatch(np.array(xs))
        evaluations += len(xs)
        es.tell(xs, losses.tolist())
        i = int(np.argmin(losses))
        if losses[i] < best:
            best_x, best = np.asarray(xs[i], dtype=np.float64).copy(), float(losses[i])
    return {"x": best_x, "loss": best, "loss_start": loss_start, "evaluations": evaluations}


# -- the method as the training loop uses it

class Morph:
    """MORPH's state in a run: the extracted design x̂, the proxy env and agent, the constraint.

    Args:
        space: the design space (free fields and bounds; base = the start design).
        task: the reaching task.
        cfg: MORPH hyperparameters.
        ppo_cfg: PPO hyperparameters (the motor policy's MLP widths, observation norm).
        num_envs, seed: as the run's.
    """

    def __init__(self, space: DesignSpace, task: ReachConfig, cfg: MorphConfig, ppo_cfg: PPOConfig,
                 num_envs: int, seed: int):
        self.space, self.task, self.cfg, self.seed = space, task, cfg, int(seed)
        self.x = space.to_unit()
        self.env = ProxyReachEnv(space.unit_tensors(self.x), task, num_envs, cfg.ee_scale, seed=seed)
        torch.manual_seed(seed)
        d = self.env.design
        policy = Agent(self.env.obs_dim, self.env.num_winches, ppo_cfg.hidden, ppo_cfg.init_log_std,
                       ppo_cfg.obs_norm)
        proxy = Proxy(d["joint_limits"], d["winch_limits"], cfg.hidden)
        self.agent = MorphAgent(policy, proxy, task, d, self.env.num_joints, cfg.init_log_std,
                                cfg.proxy_lr_scale)
        self.extractions: list[dict] = []

    def design_tensors(self) -> dict:
        return self.space.unit_tensors(self.x)

    def design(self):
        return self.space.decode_unit(self.x)

    def restart_from(self, x) -> None:
        """Move x̂ to another design (unit coordinates): the constraint's target and rest state."""
        self.x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
        self.env.set_design(self.design_tensors())

    def pretrain(self) -> float:
        """Step 1: h ≈ q_φ̂ at the start design; returns the fit's mean squared error."""
        gen = torch.Generator().manual_seed(self.seed + 7)
        return fit_proxy(self.agent.proxy, self.design_tensors(), self.cfg, gen)

    def constraint_loss(self, batch: dict, mb: torch.Tensor, dist: MorphDist):
        """α‖h − q_φ̂‖² on the minibatch's visited inputs (step 3), and its statistics. ``dist``:
        the minibatch's policy distribution, whose log-probability PPO has just computed (its
        outcome mean is h on the same inputs when the task senses exactly: ``reuse_outcome``)."""
        theta, cmd, target = self.env.constraint_data()
        if self.cfg.reuse_outcome:
            h = dist.outcome_mean
        else:
            h = self.agent.proxy(theta[mb], cmd[mb])
        err = ((h - target[mb]) ** 2).sum(-1).mean()
        return self.cfg.alpha * err, {"proxy_error": err.item()}

    def extract(self, iteration: int) -> dict:
        """Step 4 on a random subset of the last rollout's inputs; moves the env to x̂."""
        theta, cmd, _ = self.env.constraint_data()
        gen = torch.Generator().manual_seed(self.seed * 100_003 + iteration)
        idx = torch.randperm(theta.shape[0], generator=gen)[:self.cfg.extract_batch]
        out = extract_design(self.agent.proxy, self.space, theta[idx], cmd[idx], self.x, self.cfg,
                             seed=self.seed * 100_003 + iteration)
        self.x = out["x"]
        self.env.set_design(self.design_tensors())
        record = {"iteration": iteration, "loss": out["loss"], "loss_start": out["loss_start"],
                  "evaluations": out["evaluations"], "x": self.x.tolist()}
        self.extractions.append(record)
        return {"extraction_mismatch": out["loss"], "extraction_mismatch_start": out["loss_start"]}

    @torch.no_grad()
    def true_rollout(self) -> dict:
        """The deterministic motor policy on the exact model of x̂ (monitoring only)."""
        true_env = TentacleReachEnv(self.design_tensors(), self.task, num_envs=1, seed=self.seed + 1)
        start = true_env.initial_state()
        out = rollout(true_env.design, self.task, lambda o: self.agent(o).double(), start["goal"],
                      start["winch_angles"])
        return {"design_final_distance": float(out["final_distance"].mean())}

    def state_dict(self) -> dict:
        return {"x": self.x.copy(), "extractions": list(self.extractions)}

    def load_state_dict(self, data: dict) -> None:
        self.x = np.asarray(data["x"], dtype=np.float64)
        self.extractions = list(data["extractions"])
        self.env.set_design(self.design_tensors())


class MorphMethod(Method):
    """MORPH for :class:`~tentacle_codesign.training.Run`: PPO trains the policy-plus-proxy agent in
    the proxy's loop with the hardware constraint as an extra loss; every ``morph.extract_every``
    updates the explicit design x̂ is extracted (CMA-ES) and the true model checked."""

    name = "morph"

    def __init__(self, config, space: DesignSpace, base, ppo_config):
        self.cfg, self.space, self.base = config, space, base
        if config.morph.reuse_outcome and config.task.noisy:
            raise ValueError("morph.reuse_outcome: the policy's outcome is h of the *observed* θ_J and the "
                             "constraint's of the true one; with the task's sensing noise or lag they differ "
                             "(set reuse_outcome false)")
        self.morph = Morph(space, config.task, config.morph, ppo_config, config.num_envs, config.seed)
        self.env, self.agent, self.aux_loss = self.morph.env, self.morph.agent, self.morph.constraint_loss

    def start(self) -> str:
        return (f"proxy pre-trained on the start design: mean squared error {self.morph.pretrain():.2e} "
                "(scaled units)")

    def before_rollout(self) -> None:
        self.env.begin_rollout()

    def after_update(self, iteration: int, agent) -> dict:
        if iteration % self.cfg.morph.extract_every:
            return {}
        return {**self.morph.extract(iteration), **self.morph.true_rollout()}

    def design(self):
        return self.morph.design()

    def policy(self, agent):
        return agent.policy

    def set_design_u(self, u: torch.Tensor) -> None:
        self.morph.restart_from(torch.sigmoid(u).numpy())

    def state_dict(self) -> dict:
        return self.morph.state_dict()

    def load_state_dict(self, data: dict) -> None:
        self.morph.load_state_dict(data)

    def metrics(self) -> dict:
        return {"extractions": self.morph.extractions}


__all__ = ["MorphConfig", "Morph", "MorphMethod", "MorphAgent", "Proxy", "ProxyReachEnv", "extract_design", "fit_proxy",
           "hardware_map"]

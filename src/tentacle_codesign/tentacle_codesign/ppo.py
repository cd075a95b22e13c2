"""PPO for continuous actions, CleanRL style, in one file (Schulman et al. 2017).

Works on any vectorised torch environment with the interface of
:class:`tentacle_codesign.env.TentacleReachEnv`: ``num_envs``, ``obs_dim``, ``act_dim``,
``reset(seed) -> obs (E, obs_dim)`` and ``step(action) -> obs, reward, terminated,
truncated, info`` with auto-reset and ``info["final_obs"]``; actions live in [-1, 1]^act_dim.
:class:`GymVectorAdapter` gives a gymnasium vector env (e.g. Pendulum-v1) that interface.

Read top to bottom, one update is:

1. collect ``num_steps`` steps from every environment with the stochastic policy;
   observations are normalised by running statistics first (optional, ``obs_norm``);
2. a truncated episode (time limit) is bootstrapped with γ V(final_obs): the time limit
   is not a terminal state of the task;
3. advantages by GAE(γ, λ), returns = advantages + values;
4. ``update_epochs`` passes over shuffled minibatches: clipped surrogate objective on
   per-minibatch normalised advantages, clipped value loss, entropy bonus, global
   gradient-norm clipping, Adam with a linearly annealed learning rate.

Policy: a diagonal Gaussian whose mean is an MLP of the observation and whose log std is
a state-independent parameter. Samples are *clipped* to [-1, 1] by the environment (the
clipped-Gaussian scheme of CleanRL/SB3: log-probabilities are those of the unclipped
sample); the deterministic action is the clipped mean. Orthogonal initialisation
(gain √2 hidden, 0.01 policy head, 1 value head).
"""
from __future__ import annotations

import collections
import dataclasses
import math
import time

import numpy as np
import torch
from torch import nn
from torch.distributions import Normal
from .config_fields import check_fields


@dataclasses.dataclass
class PPOConfig:
    """Every PPO hyperparameter (defaults: CleanRL's ppo_continuous_action)."""

    num_steps: int = 64            # steps per environment per update (rollout length)
    learning_rate: float = 3e-4
    anneal_lr: bool = True         # linear decay to 0 over the planned updates
    gamma: float = 0.99
    gae_lambda: float = 0.95
    num_minibatches: int = 32
    update_epochs: int = 10
    norm_adv: bool = True
    clip_coef: float = 0.2
    clip_vloss: bool = True
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    target_kl: float | None = None  # stop the epochs of an update early above this KL
    hidden: tuple = (64, 64)
    init_log_std: float = 0.0
    obs_norm: bool = True
    reward_scale: float = 1.0      # rewards are multiplied by this before GAE
    seed: int = 0

    @classmethod
    def from_dict(cls, data: dict) -> "PPOConfig":
        check_fields(cls, data, "ppo")
        data = dict(data)
        if "hidden" in data:
            data["hidden"] = tuple(int(h) for h in data["hidden"])
        return cls(**data)


def _layer(inp: int, out: int, gain: float) -> nn.Linear:
    layer = nn.Linear(inp, out)
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


def _mlp(inp: int, hidden, out: int, out_gain: float) -> nn.Sequential:
    layers, width = [], inp
    for h in hidden:
        layers += [_layer(width, h, math.sqrt(2)), nn.Tanh()]
        width = h
    return nn.Sequential(*layers, _layer(width, out, out_gain))


class Agent(nn.Module):
    """Actor-critic with the observation normaliser inside (so an exported policy carries it).

    ``forward(obs)`` is the deterministic policy: raw observations (E, obs_dim) to actions
    (E, act_dim) in [-1, 1] (float32).
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden=(64, 64), init_log_std: float = 0.0,
                 obs_norm: bool = True):
        super().__init__()
        self.obs_norm = obs_norm
        self.register_buffer("obs_mean", torch.zeros(obs_dim))
        self.register_buffer("obs_var", torch.ones(obs_dim))
        self.register_buffer("obs_count", torch.tensor(1e-4))
        self.critic = _mlp(obs_dim, hidden, 1, 1.0)
        self.actor_mean = _mlp(obs_dim, hidden, act_dim, 0.01)
        self.actor_logstd = nn.Parameter(torch.full((act_dim,), float(init_log_std)))

    @torch.no_grad()
    def update_obs_stats(self, obs: torch.Tensor) -> None:
        """Merge a batch into the running mean/variance (parallel Welford)."""
        if not self.obs_norm:
            return
        obs = obs.float()
        n = obs.shape[0]
        mean, var = obs.mean(0), obs.var(0, unbiased=False)
        total = self.obs_count + n
        delta = mean - self.obs_mean
        self.obs_mean += delta * n / total
        self.obs_var.copy_((self.obs_var * self.obs_count + var * n + delta ** 2 * self.obs_count * n / total) / total)
        self.obs_count.copy_(total)

    def normalize(self, obs: torch.Tensor) -> torch.Tensor:
        obs = obs.float()
        if not self.obs_norm:
            return obs
        return ((obs - self.obs_mean) / torch.sqrt(self.obs_var + 1e-8)).clamp(-10.0, 10.0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor_mean(self.normalize(obs)).clamp(-1.0, 1.0)

    def value(self, nobs: torch.Tensor) -> torch.Tensor:
        """V of normalised observations, (E,)."""
        return self.critic(nobs).squeeze(-1)

    #: Whether :meth:`dist` reads the raw observations (PPO's update then gathers them too).
    uses_raw_obs = False

    def dist(self, nobs: torch.Tensor, obs: torch.Tensor | None = None) -> Normal:
        """The stochastic policy at normalised observations ``nobs`` (``obs``: the raw ones,
        unused here; an agent whose action distribution needs raw quantities sets
        ``uses_raw_obs`` and reads them)."""
        mean = self.actor_mean(nobs)
        return Normal(mean, self.actor_logstd.expand_as(mean).exp())

    def env_action(self, sample: torch.Tensor) -> torch.Tensor:
        """What the environment receives for a sample of :meth:`dist`: clipped to [-1, 1]."""
        return sample.clamp(-1.0, 1.0)


#: The batch entries every minibatch loss reads ("raw_obs" too for an agent with ``uses_raw_obs``).
MINIBATCH_KEYS = ("obs", "actions", "logprobs", "advantages", "returns", "values")


class PPO:
    """PPO on a vectorised torch environment; one :meth:`iterate` is one update.

    Args:
        env: the vectorised environment (see the module docstring).
        config: hyperparameters.
        total_steps: planned environment steps (sets the learning-rate schedule).
        agent: an agent with :class:`Agent`'s interface (default: a new :class:`Agent`);
            MORPH passes its policy-plus-proxy agent.
        aux_loss: optional ``aux_loss(batch, minibatch_indices, dist) -> (loss, stats)`` added to
            every minibatch loss (MORPH's hardware constraint).
    """

    def __init__(self, env, config: PPOConfig, total_steps: int, agent: nn.Module | None = None, aux_loss=None):
        self.env, self.cfg = env, config
        torch.manual_seed(config.seed)
        self.agent = agent if agent is not None else Agent(env.obs_dim, env.act_dim, config.hidden,
                                                           config.init_log_std, config.obs_norm)
        self.aux_loss = aux_loss
        # an agent may ask for parameter groups with their own learning-rate factor (MORPH's proxy)
        groups = (self.agent.param_groups() if hasattr(self.agent, "param_groups")
                  else [{"params": list(self.agent.parameters())}])
        for g in groups:
            g["lr"] = config.learning_rate * g.pop("lr_scale", 1.0)
            g["initial_lr"] = g["lr"]
        self.optimizer = torch.optim.Adam(groups, lr=config.learning_rate, eps=1e-5)
        self.batch_size = env.num_envs * config.num_steps
        self.minibatch_size = max(1, self.batch_size // config.num_minibatches)
        self.num_iterations = max(1, int(total_steps) // self.batch_size)
        self.iteration = 0
        self.global_step = 0
        self.recent_returns = collections.deque(maxlen=max(100, env.num_envs))
        self.recent_distances = collections.deque(maxlen=max(100, env.num_envs))
        self.next_obs = env.reset(seed=config.seed)

    # -- 1-3: collect a rollout and its advantages

    @torch.no_grad()
    def collect(self) -> dict:
        cfg, env, agent = self.cfg, self.env, self.agent
        t_len, e = cfg.num_steps, env.num_envs
        obs = torch.zeros(t_len, e, env.obs_dim)
        raw_obs = torch.zeros(t_len, e, env.obs_dim, dtype=torch.float64)
        actions = None
        logprobs, rewards, dones, values = (torch.zeros(t_len, e) for _ in range(4))
        returns, distances = [], []
        for t in range(t_len):
            agent.update_obs_stats(self.next_obs)
            nobs = agent.normalize(self.next_obs)
            d = agent.dist(nobs, self.next_obs)
            action = d.sample()
            if actions is None:
                actions = torch.zeros((t_len,) + tuple(action.shape))
            raw_obs[t] = self.next_obs
            obs[t], actions[t], logprobs[t], values[t] = nobs, action, d.log_prob(action).sum(-1), agent.value(nobs)
            self.next_obs, r, terminated, truncated, info = env.step(agent.env_action(action))
            r = r.float() * cfg.reward_scale
            cut = truncated & ~terminated
            if bool(cut.any()):
                r = r + cfg.gamma * cut.float() * agent.value(agent.normalize(info["final_obs"]))
            rewards[t], dones[t] = r, (terminated | truncated).float()
            returns.append(info["episode_return"].float().cpu())
            if "final_distance" in info:
                distances.append(info["final_distance"].float().cpu())
        self.global_step += self.batch_size
        next_value = agent.value(agent.normalize(self.next_obs))
        advantages = torch.zeros_like(rewards)
        last = torch.zeros(e)
        for t in reversed(range(t_len)):
            nxt = next_value if t == t_len - 1 else values[t + 1]
            live = 1.0 - dones[t]
            delta = rewards[t] + cfg.gamma * nxt * live - values[t]
            last = delta + cfg.gamma * cfg.gae_lambda * live * last
            advantages[t] = last
        ep_returns = torch.cat(returns)
        self.recent_returns.extend(ep_returns.tolist())
        # Means over the last E finished episodes: defined even when none ended in this rollout.
        recent = list(self.recent_returns)[-e:]
        stats = {"episodes": int(ep_returns.numel()), "episode_return": float(np.mean(recent)) if recent else float("nan")}
        if distances:
            self.recent_distances.extend(torch.cat(distances).tolist())
        if self.recent_distances:
            stats["final_distance"] = float(np.mean(list(self.recent_distances)[-e:]))
        return {"obs": obs.reshape(-1, env.obs_dim), "raw_obs": raw_obs.reshape(-1, env.obs_dim),
                "actions": actions.reshape(t_len * e, -1),
                "logprobs": logprobs.reshape(-1), "advantages": advantages.reshape(-1),
                "returns": (advantages + values).reshape(-1), "values": values.reshape(-1), "stats": stats}

    # -- 4: the clipped-objective update

    def update(self, batch: dict) -> dict:
        cfg, agent = self.cfg, self.agent
        if cfg.anneal_lr:
            frac = max(0.0, 1.0 - self.iteration / self.num_iterations)
            for g in self.optimizer.param_groups:
                g["lr"] = frac * g["initial_lr"]
        n = batch["obs"].shape[0]
        # one gather per tensor and epoch, then minibatches are slices (views): the same rows
        # in the same order as indexing each minibatch, without a gather per minibatch
        keys = MINIBATCH_KEYS + (("raw_obs",) if getattr(agent, "uses_raw_obs", False) else ())
        clipfracs, approx_kl, aux_stats = [], torch.tensor(0.0), {}
        for _ in range(cfg.update_epochs):
            order = torch.randperm(n)
            shuffled = {k: batch[k][order] for k in keys}
            for start in range(0, n, self.minibatch_size):
                mb = order[start:start + self.minibatch_size]
                b = {k: v[start:start + self.minibatch_size] for k, v in shuffled.items()}
                d = agent.dist(b["obs"], b.get("raw_obs"))
                newlogprob = d.log_prob(b["actions"]).sum(-1)
                entropy = d.entropy().sum(-1)
                newvalue = agent.value(b["obs"])
                logratio = newlogprob - b["logprobs"]
                ratio = logratio.exp()
                with torch.no_grad():
                    approx_kl = ((ratio - 1) - logratio).mean()
                    clipfracs.append(((ratio - 1.0).abs() > cfg.clip_coef).float().mean().item())
                adv = b["advantages"]
                if cfg.norm_adv and adv.numel() > 1:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                pg_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - cfg.clip_coef, 1 + cfg.clip_coef)).mean()
                ret = b["returns"]
                if cfg.clip_vloss:
                    v_clipped = b["values"] + (newvalue - b["values"]).clamp(-cfg.clip_coef, cfg.clip_coef)
                    v_loss = 0.5 * torch.max((newvalue - ret) ** 2, (v_clipped - ret) ** 2).mean()
                else:
                    v_loss = 0.5 * ((newvalue - ret) ** 2).mean()
                loss = pg_loss - cfg.ent_coef * entropy.mean() + cfg.vf_coef * v_loss
                if self.aux_loss is not None:
                    aux, aux_stats = self.aux_loss(batch, mb, d)
                    loss = loss + aux
                self.optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), cfg.max_grad_norm)
                self.optimizer.step()
            if cfg.target_kl is not None and approx_kl > cfg.target_kl:
                break
        return {"pg_loss": pg_loss.item(), "v_loss": v_loss.item(), "entropy": entropy.mean().item(),
                "approx_kl": float(approx_kl), "clipfrac": float(np.mean(clipfracs)),
                "lr": self.optimizer.param_groups[0]["lr"], **aux_stats}

    def iterate(self) -> dict:
        """One PPO update: collect, then optimise. Returns its statistics."""
        t0 = time.perf_counter()
        batch = self.collect()
        stats = {"iteration": self.iteration + 1, "global_step": self.global_step, **batch["stats"],
                 **self.update(batch)}
        self.iteration += 1
        stats["seconds"] = time.perf_counter() - t0
        return stats

    # -- checkpointing (policy, optimiser, counters, RNG and environment state)

    def state_dict(self) -> dict:
        return {"agent": self.agent.state_dict(), "optimizer": self.optimizer.state_dict(),
                "iteration": self.iteration, "global_step": self.global_step,
                "recent_returns": list(self.recent_returns), "recent_distances": list(self.recent_distances),
                "next_obs": self.next_obs,
                "env": self.env.state_dict() if hasattr(self.env, "state_dict") else None,
                "torch_rng": torch.get_rng_state()}

    def load_state_dict(self, data: dict) -> None:
        self.agent.load_state_dict(data["agent"])
        self.optimizer.load_state_dict(data["optimizer"])
        self.iteration, self.global_step = data["iteration"], data["global_step"]
        self.recent_returns.clear()
        self.recent_returns.extend(data["recent_returns"])
        self.recent_distances.clear()
        self.recent_distances.extend(data["recent_distances"])
        self.next_obs = data["next_obs"]
        if data["env"] is not None:
            self.env.load_state_dict(data["env"])
        torch.set_rng_state(data["torch_rng"])


class GymVectorAdapter:
    """A gymnasium vector env behind the torch interface of :class:`TentacleReachEnv`.

    Actions in [-1, 1] are mapped linearly onto the env's Box action space; the env is
    created with same-step auto-reset so ``info["final_obs"]`` holds the last observation
    of an ended episode. Episodic returns (unscaled) are tracked here.
    """

    def __init__(self, env_id: str, num_envs: int, **kwargs):
        import gymnasium
        from gymnasium.vector import AutoresetMode

        self.venv = gymnasium.make_vec(env_id, num_envs=num_envs, vectorization_mode="sync",
                                       vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP}, **kwargs)
        space = self.venv.single_action_space
        self.low, self.high = space.low.astype(np.float64), space.high.astype(np.float64)
        self.num_envs = num_envs
        self.obs_dim = int(np.prod(self.venv.single_observation_space.shape))
        self.act_dim = int(np.prod(space.shape))
        self._returns = np.zeros(num_envs)

    def reset(self, seed: int | None = None) -> torch.Tensor:
        obs, _ = self.venv.reset(seed=seed)
        self._returns[:] = 0
        return torch.as_tensor(obs, dtype=torch.float64)

    def step(self, action: torch.Tensor):
        a = action.detach().cpu().double().numpy()
        a = self.low + 0.5 * (a + 1.0) * (self.high - self.low)
        obs, r, terminated, truncated, info = self.venv.step(a.astype(np.float32))
        self._returns += r
        done = terminated | truncated
        final_obs = obs.copy()
        if "_final_obs" in info:
            for i in np.flatnonzero(info["_final_obs"]):
                final_obs[i] = info["final_obs"][i]
        ended = self._returns[done].copy()
        self._returns[done] = 0
        t = lambda x, dt=torch.float64: torch.as_tensor(np.asarray(x), dtype=dt)  # noqa: E731
        return (t(obs), t(r), t(terminated, torch.bool), t(truncated, torch.bool),
                {"final_obs": t(final_obs), "done": t(done, torch.bool), "episode_return": t(ended)})

"""The interface a training method gives :class:`tentacle_codesign.training.Run`.

``Run`` owns what every method shares: PPO, the loop, checkpoints, the exact-model stages,
evaluation and export. A method owns the hardware side: the environment PPO collects in,
how the design moves between updates, and which part of PPO's agent is the motor policy.
A new method is one new class with these members (registered in ``training.METHOD_CLASSES``):

- ``__init__(config, space, base, ppo_config)``: builds ``env`` (and ``agent`` / ``aux_loss``
  when PPO must train something other than a plain :class:`~tentacle_codesign.ppo.Agent`);
- :meth:`bind`: called once PPO exists (it has reset ``env``);
- :meth:`start`: before the first update of a fresh run (a log line, or None);
- :meth:`before_rollout`, :meth:`after_update`: around each PPO update (statistics to log);
- :meth:`design`, :meth:`policy`: the explicit design and the motor policy now;
- :meth:`design_u`, :meth:`set_design_u`: the design in the space's unconstrained coordinates
  (the exact-model stages move it);
- :meth:`state_dict`, :meth:`load_state_dict`: the method's part of a checkpoint;
- :meth:`metrics`: the method's own entries of the run's ``metrics.json``.

:class:`FixedDesign` (the design never moves) is the smallest; ``direct.DirectMethod`` and
``morph.MorphMethod`` are the co-design methods.
"""
from __future__ import annotations

import torch

from tentacle_model import TendonDesign

from .design_space import DesignSpace
from .env import TentacleReachEnv


class Method:
    """Defaults of the interface (see the module docstring)."""

    name = "?"
    agent = None        # None: PPO trains a plain Agent
    aux_loss = None     # an extra loss term for PPO's update (MORPH's constraint)

    def __init__(self, config, space: DesignSpace, base: TendonDesign, ppo_config):
        self.cfg, self.space, self.base = config, space, base
        self.env = TentacleReachEnv(base, config.task, num_envs=config.num_envs, seed=config.seed)

    def bind(self, ppo) -> None:
        pass

    def start(self) -> str | None:
        return None

    def before_rollout(self) -> None:
        pass

    def after_update(self, iteration: int, agent) -> dict:
        return {}

    def design(self) -> TendonDesign:
        return self.base

    def policy(self, agent):
        return agent

    def design_u(self) -> torch.Tensor:
        return self.space.encode(self.design())

    def set_design_u(self, u: torch.Tensor) -> None:
        raise ValueError(f"method {self.name!r} keeps its design: no stage may move it")

    def state_dict(self):
        return None

    def load_state_dict(self, data) -> None:
        pass

    def metrics(self) -> dict:
        return {}


class FixedDesign(Method):
    """Baseline (a): PPO on the base design, which never moves."""

    name = "fixed"

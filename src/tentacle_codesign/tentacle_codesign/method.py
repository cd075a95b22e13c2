"""The interface a training method gives :class:`tentacle_codesign.training.Run`.

``Run`` owns what every method shares: PPO, the loop, checkpoints, the exact-model stages,
evaluation and export. A method owns the hardware side: the environment PPO collects in,
how the design moves between updates, and which part of PPO's agent is the motor policy.

A new method is one new module holding its :class:`Method` subclass and, when it has settings,
their dataclass (its config section, named after the method: validate in ``__post_init__``,
naming ``SECTION.FIELD`` and the rule), plus one ``register(...)`` line in
``tentacle_codesign.registry._shipped`` (its name comes from the class's ``name``). The run's
configuration then takes ``method: NAME`` and the section (the method reads it as
``config.SECTION``), the CLI offers it and the experiments run it. The class's members:

- ``__init__(config, space, base, ppo_config)``: builds ``env`` (and ``agent`` / ``aux_loss``
  when PPO must train something other than a plain :class:`~tentacle_codesign.ppo.Agent`);
- :meth:`bind`: called once PPO exists (it has reset ``env``);
- :meth:`start`: before the first update of a fresh run (a log line, or None);
- :meth:`before_rollout`, :meth:`after_update`: around each PPO update (statistics to log);
- :meth:`design`, :meth:`policy`: the explicit design and the motor policy now;
- :meth:`design_u`, :meth:`set_design_u`: the design in the space's unconstrained coordinates
  (the exact-model stages move it; register with ``moves_design=True`` when it does);
- :meth:`state_dict`, :meth:`load_state_dict`: the method's part of a checkpoint;
- :meth:`metrics`: the method's own entries of the run's ``metrics.json``.

:class:`FixedDesign` (the design never moves) is the smallest; ``direct.DirectMethod`` and
``morph.MorphMethod`` are the co-design methods.

A method that is an outer loop over whole training runs rather than one Run (CMA-ES over the
design, ``cmaes.CMAES``) is an :class:`OuterLoop`, registered with ``kind="outer"``.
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


class OuterLoop:
    """An outer loop over whole training runs (registry kind "outer"; ``cmaes.CMAES``).

    Run does not train it: ``tentacle-codesign NAME --config FILE --run-dir DIR`` (and a
    sweep's job) calls :meth:`run`. Its run directory ends with the chosen run's
    ``design.yaml``, ``policy.pt`` and ``metrics.json`` (``method: NAME``), so ``evaluate``,
    ``export`` and the reports take it like any run, and with :attr:`record`. Its members
    are class attributes and static methods: no instance is made.
    """

    name = "?"
    #: the file a finished run leaves in its directory: what :meth:`same_run` reads
    record = "?"

    @staticmethod
    def parse(config: dict):
        """Check a config mapping (ValueError naming the field); a sweep parses every job first."""
        raise NotImplementedError

    @staticmethod
    def run(config: dict, run_dir, log=print) -> dict:
        """The whole loop from a config mapping into ``run_dir`` (repeating it resumes)."""
        raise NotImplementedError

    @staticmethod
    def same_run(stored: dict, config: dict) -> bool:
        """Whether a finished run's :attr:`record` (``stored``) is a run of the config mapping."""
        raise NotImplementedError

"""The training methods, in one table: what a config's ``method:`` may name and what runs it.

Adding a method is one new module (its class and, when it has settings, its config dataclass)
and one :func:`register` line in :func:`_shipped`. The rest of the package asks this table:

- :class:`~tentacle_codesign.training.RunConfig` accepts ``method:`` from it and builds the
  method's config section (``direct:``, ``morph:``, ...) from the registered dataclass;
- the CLI: ``train --method`` offers the inner methods, each outer method is a subcommand of
  its own name (``tentacle-codesign cmaes``), ``experiment e2 --method`` the co-design methods;
- the experiments take the methods' sections as config fields (E1: all; E2: its methods') and
  give each run the sections it records; a sweep job (:class:`tentacle_codesign.sweep.Job`)
  runs an inner method with ``train`` and an outer one with its subcommand.

Two kinds of method:

- ``"inner"``: a :class:`~tentacle_codesign.method.Method`, trained by
  :class:`~tentacle_codesign.training.Run` with PPO (fixed, direct, morph);
- ``"outer"``: an :class:`~tentacle_codesign.method.OuterLoop` over whole training runs, run by
  its own entry (CMA-ES, baseline (c)).
"""
from __future__ import annotations

import dataclasses
import re

from .config_fields import check_fields
from .method import FixedDesign, Method, OuterLoop

KINDS = ("inner", "outer")


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    """One registered method (see the module docstring and :func:`register`).

    Attributes:
        name: what ``method:`` and ``--method`` say; also the suffix of a sweep's run names
            (``goalK_NAME``) and, for an outer method, its CLI subcommand.
        kind: "inner" (``cls`` is a Method that Run trains) or "outer" (``cls`` is an OuterLoop).
        cls: the class that runs it.
        config: the dataclass of its config section (None: the method has no settings).
        section: the config section's name (the method's name unless given).
        summary: one line for the CLI's help.
        moves_design: a Run of it moves its design (co-design): the exact-model stages
            (``stages:``) apply to it and E2 can run it. An outer loop's runs keep their
            designs (CMA-ES moves the design between runs), so it is False there.
        always_recorded: the section is in every run's configuration (``RunConfig.to_dict``),
            whatever the run's method. ``direct:`` and ``morph:`` were, before this table, and
            the digests and ``same_config`` comparisons of recorded runs depend on it; a new
            method leaves it False, so its section is in its own runs only.
    """

    name: str
    kind: str
    cls: type
    config: type | None = None
    section: str | None = None
    summary: str = ""
    moves_design: bool = False
    always_recorded: bool = False

    def parse_section(self, data) -> object:
        """The section's dataclass from a config file's mapping: its ``from_dict`` when it has
        one (its own conversions), else the dataclass of exactly those fields."""
        if not isinstance(data, dict):
            raise ValueError(f"{self.section}: must be a mapping of {self.config.__name__}'s fields, got {data!r}")
        if hasattr(self.config, "from_dict"):
            return self.config.from_dict(data)
        check_fields(self.config, data, self.section)
        return self.config(**data)

    @staticmethod
    def section_dict(section) -> dict:
        """A section as its run configuration records it: its ``to_dict`` when it has one, else
        its fields, a tuple written as the list that JSON and YAML read back."""
        if hasattr(section, "to_dict"):
            return section.to_dict()
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(section).items()}


_TABLE: dict[str, MethodSpec] = {}
_loaded = False


def _shipped() -> None:
    """Register the package's methods, once, on the first look-up: not at import, because an
    outer loop (cmaes) drives training.Run, and training reads this table."""
    global _loaded
    if _loaded:
        return
    _loaded = True
    from .cmaes import CMAES, CMAESConfig
    from .direct import DirectConfig, DirectMethod
    from .morph import MorphConfig, MorphMethod

    register(FixedDesign, summary="policy only, on the base design (baseline (a))")
    register(DirectMethod, DirectConfig, summary="gradient co-design through the exact solver",
             moves_design=True, always_recorded=True)
    register(MorphMethod, MorphConfig, summary="co-design through a neural proxy + CMA-ES extraction",
             moves_design=True, always_recorded=True)
    register(CMAES, CMAESConfig, kind="outer", summary="baseline (c): CMA-ES over the design, a policy per candidate")


def register(cls: type, config: type | None = None, *, kind: str = "inner", section: str | None = None,
             summary: str = "", moves_design: bool = False, always_recorded: bool = False) -> MethodSpec:
    """Add a method to the table under ``cls.name`` (the attributes are :class:`MethodSpec`'s);
    returns its entry. Registration order is the order of the CLI's choices and of the
    sections in a run's configuration."""
    _shipped()
    name = getattr(cls, "name", None)
    if not (isinstance(name, str) and re.fullmatch(r"[a-z][a-z0-9_]*", name)):
        raise ValueError(f"method name ({getattr(cls, '__name__', cls)}.name): must be lower-case letters, digits "
                         f"and _, starting with a letter (it names run directories and CLI choices), got {name!r}")
    if name in _TABLE:
        raise ValueError(f"method {name!r}: already registered ({_TABLE[name].cls.__name__})")
    if kind not in KINDS:
        raise ValueError(f"method {name!r}: kind must be one of {KINDS}, got {kind!r}")
    base = Method if kind == "inner" else OuterLoop
    if not (isinstance(cls, type) and issubclass(cls, base)):
        raise ValueError(f"method {name!r}: an {kind} method's class must subclass {base.__name__}, got {cls!r}")
    if config is not None and not dataclasses.is_dataclass(config):
        raise ValueError(f"method {name!r}: config must be the dataclass of its section, got {config!r}")
    if section is not None and config is None:
        raise ValueError(f"method {name!r}: section {section!r} needs its config dataclass")
    section = (section or name) if config is not None else None
    from .training import RunConfig  # here: training reads this table at import

    if section in {f.name for f in dataclasses.fields(RunConfig)}:
        raise ValueError(f"method {name!r}: config section {section!r} may not be named after a run field")
    owner = next((s.name for s in _TABLE.values() if section is not None and s.section == section), None)
    if owner is not None:
        raise ValueError(f"method {name!r}: config section {section!r} is already method {owner!r}'s")
    if kind == "outer" and (moves_design or always_recorded):
        raise ValueError(f"method {name!r}: moves_design and always_recorded are for inner methods (a Run's "
                         "configuration); an outer loop's runs keep their designs")
    spec = MethodSpec(name, kind, cls, config, section, summary, bool(moves_design), bool(always_recorded))
    _TABLE[name] = spec
    return spec


def unregister(name: str) -> None:
    """Remove a method registered for a while (a test's, a plugin's)."""
    _shipped()
    if _TABLE.pop(name, None) is None:
        raise ValueError(f"method {name!r}: not registered")


def methods(kind: str | None = None) -> tuple[MethodSpec, ...]:
    """The registered methods of ``kind`` (None: all), in registration order."""
    if kind is not None and kind not in KINDS:
        raise ValueError(f"kind: must be one of {KINDS} or None, got {kind!r}")
    _shipped()
    return tuple(s for s in _TABLE.values() if kind is None or s.kind == kind)


def names(kind: str | None = None) -> tuple[str, ...]:
    return tuple(s.name for s in methods(kind))


def find(name) -> MethodSpec | None:
    _shipped()
    return _TABLE.get(name) if isinstance(name, str) else None


def get(name, field: str = "method", kind: str | None = None) -> MethodSpec:
    """The entry of ``name``, a method of ``kind`` (None: either); else a ValueError naming ``field``."""
    spec = find(name)
    if spec is None or (kind is not None and spec.kind != kind):
        raise ValueError(f"{field}: must be one of {names(kind)}, got {name!r}")
    return spec


def run_sections(name: str) -> tuple[MethodSpec, ...]:
    """The inner methods whose config sections a Run of method ``name`` records, in order:
    the always-recorded ones (direct's, morph's) and the method's own (an inner method's;
    an outer loop's section is its own business: ``cmaes:``)."""
    return tuple(s for s in methods("inner") if s.section is not None and (s.always_recorded or s.name == name))

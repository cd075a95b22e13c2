"""Where TentaMorph finds the files it ships and where it writes what it makes.

Plain Python (no rclpy); the ament index is read only when a package's share directory is
needed. Every node and command resolves its file parameters and arguments here, so all
of them follow the same rule from any working directory.

Inputs: :func:`resolve_input`. A value naming a file or directory is used like this:

1. ``~`` is expanded; an absolute path is used as given.
2. A relative path is looked up in the working directory first,
3. then in the share directory of the package that ships it (found through the ament
   index, ``get_package_share_directory``). A shipped file keeps its repository path
   there: ``config/designs/paper_initial.yaml`` is
   ``share/tentacle_model/config/designs/paper_initial.yaml``.
4. In each of the two places a bare name (no ``/``) is also looked up in the package's
   ``subdir``: the policy ``e2_stage1_rig`` is ``config/policies/e2_stage1_rig``.

The first candidate that exists wins; none existing is an :class:`InputNotFoundError`
naming the parameter and every place looked.

Names: the default file of each kind (``DESIGN_FILE``, ``CAMERA_INFO_FILE``, ..., and
``DEFAULT_*``, their shipped repository paths) and the exported policy's file names and
format id (``POLICY_FILE``, ``POLICY_FORMAT``) are spelled here once; every package imports
them (tentacle_bringup/test/test_vocabulary.py fails on a copy).

Outputs: :func:`user_output_dir`. The recordings and run directories of a session
(``bags``, ``runs``) go under the working directory, as ``ros2 bag record`` does. State
that outlives a session and belongs to the machine (the driver's homing offsets, camera
calibrations: ``driver``, ``vision``) goes under ``$TENTAMORPH_HOME/<kind>``, by default
``${ROS_HOME:-~/.ros}/tentamorph/<kind>``. Nothing is ever written into a share directory.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

# What ships where: (owning package, folder of its bare names), for resolve_input(value, *KIND)
DESIGNS = ("tentacle_model", "config/designs")
POLICIES = ("tentacle_policy", "config/policies")
DRIVER = ("tentacle_driver", "config/driver")
EMULATION = ("tentacle_sim", "config/emulation")
VISION = ("tentacle_vision", "config/vision")

# Default file names: the one spelling of each (a node's default parameter, a command's default
# argument, where a calibration is written). A shipped default is ``f"{folder}/{name}"``, its
# repository path, which resolve_input finds from any working directory.
DESIGN_FILE = "paper_initial.yaml"  # in DESIGNS: the paper's initial design
CAMERA_INFO_FILE = "camera_info.yaml"  # in VISION, or written by tentacle-vision-calibrate intrinsics
TAGS_FILE = "tags.yaml"  # in VISION: the tag map
BOARD_FILE = "charuco_board.yaml"  # in VISION: the intrinsics calibration board
TAG_CALIBRATION_FILE = "tag_calibration.yaml"  # in VISION, or written by tentacle-vision-calibrate tags
DRIVER_FILE = "xm430_rig.yaml"  # in DRIVER: the rig's servos
PHYSICAL_CHAIN_FILE = "physical_chain.yaml"  # in EMULATION: the emulated chain's non-idealities
POLICY_FILE = "policy.json"  # an exported policy directory's metadata (its weights: policy_file)
POLICY_WEIGHTS_FILE = "policy.pt"  # the weights when policy.json names none
# The format id of an exported policy's policy.json (tentacle_codesign.export writes it,
# tentacle_policy.artifact reads it): here, in the one package both depend on.
POLICY_FORMAT = "tentacle_codesign.policy/2"


def shipped(kind: tuple[str, str], name: str) -> str:
    """The repository path of a shipped file: ``shipped(VISION, TAGS_FILE)`` is ``config/vision/tags.yaml``."""
    return f"{kind[1]}/{name}"


DEFAULT_DESIGN = shipped(DESIGNS, DESIGN_FILE)
DEFAULT_CAMERA_INFO = shipped(VISION, CAMERA_INFO_FILE)
DEFAULT_TAGS = shipped(VISION, TAGS_FILE)
DEFAULT_BOARD = shipped(VISION, BOARD_FILE)
DEFAULT_TAG_CALIBRATION = shipped(VISION, TAG_CALIBRATION_FILE)
DEFAULT_DRIVER = shipped(DRIVER, DRIVER_FILE)
DEFAULT_PHYSICAL_CHAIN = shipped(EMULATION, PHYSICAL_CHAIN_FILE)

SESSION_KINDS = ("bags", "runs")  # written under the working directory
STATE_KINDS = ("driver", "vision")  # written under $TENTAMORPH_HOME


class InputNotFoundError(ValueError):
    """A file parameter or argument that names nothing; the message names the field."""


def share_dir(package: str) -> Path:
    """The installed share directory of ``package`` (ament index).

    Raises InputNotFoundError when the package is not installed (or AMENT_PREFIX_PATH is unset).
    """
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        return Path(get_package_share_directory(package))
    except (PackageNotFoundError, KeyError, LookupError, ValueError) as exc:
        raise InputNotFoundError(f"package {package!r} has no share directory in the ament index "
                                 f"(AMENT_PREFIX_PATH={os.environ.get('AMENT_PREFIX_PATH', '')!r}): {exc}") from None


def input_candidates(value: str | os.PathLike, package: str, subdir: str = "") -> list[Path]:
    """The places :func:`resolve_input` tries for ``value``, in order (see the module docstring)."""
    path = Path(value).expanduser()
    if path.is_absolute():
        return [path]
    bare = subdir and len(path.parts) == 1
    bases = [Path.cwd()]
    try:
        bases.append(share_dir(package))
    except InputNotFoundError:
        pass  # not installed: the working directory alone
    out = []
    for base in bases:
        out.append(base / path)
        if bare:
            out.append(base / subdir / path)
    return out


def resolve_input(value: str | os.PathLike, package: str, subdir: str = "", field: str = "path",
                  accept: Callable[[Path], bool] = Path.exists) -> Path:
    """The existing file or directory ``value`` names.

    Parameters
    ----------
    value : str or path
        Absolute path, path relative to the working directory, or a shipped file's
        repository path / bare name (looked up in ``package``'s share directory).
    package : str
        The package that ships the default (its share directory is the fallback).
    subdir : str
        Folder of the share (and of the working directory) where bare names live, e.g.
        ``config/policies``; '' for none.
    field : str
        Parameter or argument name, for the error message.
    accept : callable
        What a candidate must satisfy (default: it exists), e.g. holding a ``policy.json``.

    Returns
    -------
    Path
        The first accepted candidate, absolute.

    Raises
    ------
    InputNotFoundError
        ``value`` is empty or no candidate is accepted; the message lists each place looked.
    """
    if not str(value):
        raise InputNotFoundError(f"{field}: must name a file, got ''")
    candidates = input_candidates(value, package, subdir)
    for candidate in candidates:
        if accept(candidate):
            return candidate.absolute()
    looked = ", ".join(str(c) for c in candidates)
    raise InputNotFoundError(f"{field}: {str(value)!r} not found (looked in {looked}; a relative path is "
                             f"taken from the working directory, then from the {package} share directory)")


def resolve_inputs(values: dict, kinds: dict, field: str = "{}") -> None:
    """Replace, in place, each non-empty ``values[name]`` for ``name`` in ``kinds`` by the
    path (str) :func:`resolve_input` finds for it in ``kinds[name]`` (e.g. :data:`DESIGNS`).

    ``values`` is a node's parameter dict or ``vars(args)`` of argparse; ``field`` formats
    the name for errors (``"parameter {}"``, ``"--{}"``). Raises InputNotFoundError.
    """
    for name, kind in kinds.items():
        if values.get(name):
            values[name] = str(resolve_input(values[name], *kind, field=field.format(name)))


STATE_HOME_PREFIXES = ("$TENTAMORPH_HOME/", "${TENTAMORPH_HOME}/")  # how a file parameter names it


def expand_state_home(value: str) -> str:
    """``value`` with a leading ``$TENTAMORPH_HOME/`` replaced by the state directory the
    :func:`user_output_dir` kinds live in (also when TENTAMORPH_HOME is unset); else unchanged."""
    for prefix in STATE_HOME_PREFIXES:
        if value.startswith(prefix):
            return str(user_output_dir(STATE_KINDS[0]).parent / value[len(prefix):])
    return value


def user_output_dir(kind: str) -> Path:
    """Where outputs of ``kind`` go (not created here).

    ``bags`` and ``runs``: ``<working directory>/<kind>``. ``driver`` and ``vision``:
    ``$TENTAMORPH_HOME/<kind>``, or ``${ROS_HOME:-~/.ros}/tentamorph/<kind>`` when
    TENTAMORPH_HOME is unset or empty.
    """
    if kind in SESSION_KINDS:
        return Path.cwd() / kind
    if kind not in STATE_KINDS:
        raise ValueError(f"kind: must be one of {SESSION_KINDS + STATE_KINDS}, got {kind!r}")
    home = os.environ.get("TENTAMORPH_HOME") or os.path.join(
        os.environ.get("ROS_HOME") or os.path.join("~", ".ros"), "tentamorph")
    return Path(home).expanduser().absolute() / kind

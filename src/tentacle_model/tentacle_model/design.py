"""The tendon transmission design: a validated, immutable set of hardware parameters.

Symbols follow the paper (Section III): a planar chain of N joints/links driven by M
winches in the base. All lengths in m, angles in rad, stiffness in N/m.

Base frame (``base``): origin at joint 1, x along the straight chain, y to its left,
z up towards the overhead camera (REP 103). A positive joint angle turns the next link
counter-clockwise about z, towards +y; winding a winch (positive winch angle) shortens
its flexion tendon and flexes the chain towards +y. The elastic extension tendons pull
the other way.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
import yaml

from .yamlfile import read_yaml

FIELDS = (
    "flexion_radii",
    "winch_radii",
    "extension_radius",
    "pre_elongation",
    "link_lengths",
    "stiffness",
    "joint_limits",
    "winch_limits",
)


#: Largest chain a design may describe: N joints (links) and M winches. The paper's chain
#: has N = 3, M = 2, the co-design runs N = 3; every state message, marker and solve grows
#: with N and M. One equilibrium solve (one command, random designs) takes 0.08 ms (worst
#: 0.26) at N = 3, M = 2, 1.8 ms (4.0) at 32 x 8, 4.5 ms (8.0) at 64 x 8 and 23 ms (47) at
#: 128 x 16 on one core of the development machine; a sim node at its default 100 Hz solves
#: every tick while the winches move, so 32 x 8 keeps it on time with room to spare.
MAX_JOINTS = 32
MAX_WINCHES = 8

#: Sane SI ranges of every field: (lower, upper, lower bound included, unit, why). They hold
#: any buildable table-top chain with wide margins (the co-design bounds: pulleys 2-30 mm,
#: links 50-200 mm, pre-elongation 0-30 mm) and keep every derived quantity (rest angle,
#: tension, torque, tip position) finite: a value beyond them is a typo or a unit error.
RANGES = {
    "flexion_radii": (0.0, 1.0, False, "m", "a pulley radius"),
    "winch_radii": (0.0, 1.0, False, "m", "a winch drum radius"),
    "extension_radius": (0.0, 1.0, False, "m", "a pulley radius"),
    "pre_elongation": (-1.0, 1.0, True, "m", "a stretch of an elastic tendon"),
    "link_lengths": (0.0, 10.0, False, "m", "a link of a table-top chain"),
    "stiffness": (0.0, 1e6, False, "N/m", "an elastic cord or spring"),
    "joint_limits": (-2 * np.pi, 2 * np.pi, True, "rad", "a joint turns at most one turn either way"),
    "winch_limits": (-1000.0, 1000.0, True, "rad", "about 160 turns of a winch"),
}


class DesignError(ValueError):
    """An invalid design; the message names the field and the rule it breaks."""


def _as_array(name: str, value, shape: tuple[int, ...] | None) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DesignError(f"{name}: must be numeric, got {value!r}") from exc
    if shape is not None and arr.shape != shape:
        raise DesignError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise DesignError(f"{name}: every value must be finite, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


@dataclasses.dataclass(frozen=True, eq=False)
class TendonDesign:
    """Hardware parameters φ of an N-joint, M-winch tendon-driven chain.

    Every value must be finite and within its range (:data:`RANGES`); the chain has
    1 <= N <= :data:`MAX_JOINTS` (32) joints and 1 <= M <= :data:`MAX_WINCHES` (8) winches:
    the paper's chain is N = 3, M = 2, and the solver's cost grows fast with both (0.08 ms
    a solve at 3 x 2, 1.8 ms at 32 x 8, 23 ms at 128 x 16), so a much bigger design would
    stall a node that solves it every tick. Anything else raises :class:`DesignError`
    naming the field and the rule.

    Attributes:
        flexion_radii: (M, N) R^F, pulley radius of tendon i at joint j, m, in (0, 1].
        winch_radii: (M,) R^A, winch drum radius of each motor, m, in (0, 1].
        extension_radius: R^e, radius of the elastic extension pulleys, m, in (0, 1].
        pre_elongation: (N,) l_pre, pre-stretch of each elastic tendon at θ_j = 0, m,
            in [-1, 1].
        link_lengths: (N,) L, joint j to joint j+1 (or the tip), m, in (0, 10].
        stiffness: k, stiffness of each elastic extension tendon, N/m, in (0, 1e6].
        joint_limits: (N, 2) [lower, upper] mechanical stops of each joint, rad, lower <
            upper, both in [-2π, 2π].
        winch_limits: (M, 2) [lower, upper] allowed winch angles θ_A, rad, lower < upper,
            both in [-1000, 1000].
    """

    flexion_radii: np.ndarray
    winch_radii: np.ndarray
    extension_radius: float
    pre_elongation: np.ndarray
    link_lengths: np.ndarray
    stiffness: float
    joint_limits: np.ndarray
    winch_limits: np.ndarray

    def __post_init__(self):
        try:
            rf = np.array(self.flexion_radii, dtype=np.float64) if not isinstance(
                self.flexion_radii, np.ndarray) else self.flexion_radii
        except (TypeError, ValueError):
            raise DesignError(f"flexion_radii: must be an M x N matrix of numbers (M winches, N joints), "
                              f"got {self.flexion_radii!r}") from None
        if rf.ndim != 2 or rf.shape[0] < 1 or rf.shape[1] < 1:
            raise DesignError(
                f"flexion_radii: must be an M x N matrix (M winches, N joints), got shape {rf.shape}")
        m, n = rf.shape
        if n > MAX_JOINTS or m > MAX_WINCHES:
            raise DesignError(
                f"flexion_radii: at most {MAX_WINCHES} winches (rows, M <= {MAX_WINCHES}) and "
                f"{MAX_JOINTS} joints (columns, N <= {MAX_JOINTS}), got M = {m}, N = {n}")
        values = {
            "flexion_radii": _as_array("flexion_radii", rf, (m, n)),
            "winch_radii": _as_array("winch_radii", self.winch_radii, (m,)),
            "extension_radius": float(_as_array("extension_radius", self.extension_radius, ())),
            "pre_elongation": _as_array("pre_elongation", self.pre_elongation, (n,)),
            "link_lengths": _as_array("link_lengths", self.link_lengths, (n,)),
            "stiffness": float(_as_array("stiffness", self.stiffness, ())),
            "joint_limits": _as_array("joint_limits", self.joint_limits, (n, 2)),
            "winch_limits": _as_array("winch_limits", self.winch_limits, (m, 2)),
        }
        for name in ("flexion_radii", "winch_radii", "extension_radius", "link_lengths", "stiffness"):
            if np.any(np.asarray(values[name]) <= 0):
                raise DesignError(f"{name}: every value must be > 0, got {np.asarray(values[name]).tolist()}")
        for name, (lo, hi, closed, unit, why) in RANGES.items():
            value = np.asarray(values[name])
            if np.any(value < lo) or np.any(value > hi) or (not closed and np.any(value == lo)):
                span = f"{'[' if closed else '('}{lo:g}, {hi:g}]"
                raise DesignError(f"{name}: every value must be in {span} {unit} ({why}), got {value.tolist()}")
        for name in ("joint_limits", "winch_limits"):
            lim = values[name]
            if np.any(lim[:, 0] >= lim[:, 1]):
                raise DesignError(f"{name}: each row must be [lower, upper] with lower < upper, "
                                  f"got {lim.tolist()}")
        for name, value in values.items():
            object.__setattr__(self, name, value)

    @property
    def num_joints(self) -> int:
        """N, the number of joints (and links)."""
        return self.flexion_radii.shape[1]

    @property
    def num_winches(self) -> int:
        """M, the number of winches (motors, flexion tendons)."""
        return self.flexion_radii.shape[0]

    @property
    def rest_angles(self) -> np.ndarray:
        """(N,) joint angles where every elastic tendon is at its natural length: −l_pre / R^e, rad."""
        return -self.pre_elongation / self.extension_radius

    def to_dict(self) -> dict:
        """Plain-Python form, keyed by the canonical field names (also the YAML keys)."""
        out = {}
        for name in FIELDS:
            value = getattr(self, name)
            out[name] = value.tolist() if isinstance(value, np.ndarray) else float(value)
        return out

    @classmethod
    def from_dict(cls, data: dict) -> "TendonDesign":
        if not isinstance(data, dict):
            raise DesignError(f"design: expected a mapping of fields, got {type(data).__name__}")
        missing = [f for f in FIELDS if f not in data]
        unknown = [k for k in data if k not in FIELDS]
        if missing:
            raise DesignError(f"design: missing field(s) {missing}")
        if unknown:
            raise DesignError(f"design: unknown field(s) {unknown}; known fields are {list(FIELDS)}")
        return cls(**{f: data[f] for f in FIELDS})

    @classmethod
    def from_yaml(cls, path: str | Path) -> "TendonDesign":
        """Read a design file. Extra top-level keys under ``meta`` are allowed and ignored.

        Raises OSError (no such file, unreadable) or DesignError naming the file: not UTF-8,
        not valid YAML (one line: the problem and where), or an invalid design.
        """
        data = read_yaml(path, error=DesignError, os_error=True)
        if isinstance(data, dict):
            data = {k: v for k, v in data.items() if k != "meta"}
        try:
            return cls.from_dict(data)
        except DesignError as exc:
            raise DesignError(f"{path}: {exc}") from None

    def to_yaml(self, path: str | Path, meta: dict | None = None) -> None:
        data = self.to_dict()
        if meta:
            data = {"meta": meta, **data}
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        with open(path, "w", encoding="utf-8") as fh:
            yaml.safe_dump(data, fh, sort_keys=False, default_flow_style=None)

    def with_changes(self, **fields) -> "TendonDesign":
        """A new, re-validated design with some fields replaced."""
        unknown = [k for k in fields if k not in FIELDS]
        if unknown:
            raise DesignError(f"design: unknown field(s) {unknown}; known fields are {list(FIELDS)}")
        return TendonDesign(**{**{f: getattr(self, f) for f in FIELDS}, **fields})

    def digest(self) -> str:
        """SHA-256 of the canonical JSON form: identifies the hardware a policy was trained for."""
        blob = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()

    def __eq__(self, other) -> bool:
        if not isinstance(other, TendonDesign):
            return NotImplemented
        return all(np.array_equal(getattr(self, f), getattr(other, f)) for f in FIELDS)

    __hash__ = None

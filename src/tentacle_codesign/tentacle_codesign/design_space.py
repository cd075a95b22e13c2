"""The optimised part of a design φ: manufacturable bounds and a differentiable map into them.

A co-design method optimises an unconstrained real vector u; :class:`DesignSpace` maps it
into the bounds with a sigmoid, φ = lo + (hi − lo) σ(u), so every u is a buildable design
and gradients flow from the model back to u. Only the chosen groups of fields are free
(``free``); the rest are taken from a base design (for E2's second stage only the
pre-elongations move).

A design in tensor form ("design tensors") is a dict keyed by the
:data:`tentacle_model.FIELDS` names holding torch float64 tensors with the field's shape,
optionally with a leading batch axis E (one design per environment).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import torch

from tentacle_model import FIELDS, DesignError, TendonDesign
from tentacle_model.checks import check_number

#: Fields a design space may free, in the order of the flat vector u.
OPTIMISABLE = ("flexion_radii", "pre_elongation", "link_lengths")


@dataclasses.dataclass(frozen=True)
class DesignBounds:
    """Manufacturable ranges of the optimised design parameters, SI units.

    Attributes:
        flexion_radii: (lo, hi) of every R^F_ij, m. 2 mm is the smallest printed pulley
            that still holds a groove for a 0.5 mm tendon; 30 mm keeps it inside a link
            of about 60 mm width.
        pre_elongation: (lo, hi) of every l_pre_j, m. 0 (a band just taut at θ_j = 0; a
            negative value would be a slack band, which cannot push) to 30 mm, about 30 %
            strain of a 0.1 m latex cord, 9 N at k = 300 N/m.
        link_lengths: (lo, hi) of every L_j, m. 50 mm holds a joint and its pulleys;
            200 mm is the print bed of a common desktop printer.
    """

    flexion_radii: tuple[float, float] = (0.002, 0.030)
    pre_elongation: tuple[float, float] = (0.0, 0.030)
    link_lengths: tuple[float, float] = (0.05, 0.20)

    def __post_init__(self):
        for name in OPTIMISABLE:
            lo, hi = (float(v) for v in getattr(self, name))
            if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
                raise DesignError(f"bounds.{name}: must be (lo, hi) with finite lo < hi, got {(lo, hi)}")
            # a pre-elongation may start at 0 (the band just taut) but not below: a slack band cannot push
            check_number(f"bounds.{name} lower bound", lo, unit="m", error=DesignError,
                         **(dict(minimum=0) if name == "pre_elongation" else dict(positive=True)))
            object.__setattr__(self, name, (lo, hi))

    @classmethod
    def from_dict(cls, data: dict | None) -> "DesignBounds":
        data = dict(data or {})
        unknown = [k for k in data if k not in OPTIMISABLE]
        if unknown:
            raise DesignError(f"bounds: unknown field(s) {unknown}; known fields are {list(OPTIMISABLE)}")
        return cls(**{k: tuple(v) for k, v in data.items()})

    def to_dict(self) -> dict:
        return {name: list(getattr(self, name)) for name in OPTIMISABLE}


def design_tensors(design: TendonDesign, device=None) -> dict:
    """A :class:`TendonDesign` as design tensors (float64, no batch axis)."""
    return {f: torch.tensor(np.array(getattr(design, f), dtype=np.float64), device=device) for f in FIELDS}


def tensors_to_design(tensors: dict) -> TendonDesign:
    """Design tensors without a batch axis back to a validated :class:`TendonDesign`."""
    return TendonDesign.from_dict({f: tensors[f].detach().cpu().double().numpy() for f in FIELDS})


class DesignSpace:
    """Map between unconstrained vectors u (D,) or (E, D) and design tensors.

    Args:
        base: the design every non-free field is taken from (and the usual start point).
        bounds: manufacturable ranges of the free fields.
        free: which of :data:`OPTIMISABLE` are optimised; u concatenates them in that order,
            each flattened row-major (flexion_radii is M×N).
    """

    # Keeps encode() of a design on a bound finite: u = ±logit(1 − 1e-4), about ±9.2.
    _EDGE = 1e-4

    def __init__(self, base: TendonDesign, bounds: DesignBounds | None = None,
                 free=OPTIMISABLE):
        self.base = base
        self.bounds = bounds or DesignBounds()
        free = tuple(free)
        bad = [f for f in free if f not in OPTIMISABLE]
        if bad or not free or len(set(free)) != len(free):
            raise DesignError(f"free: must be distinct names from {list(OPTIMISABLE)}, got {list(free)}")
        self.free = tuple(f for f in OPTIMISABLE if f in free)
        self.shapes = {f: np.shape(getattr(base, f)) for f in self.free}
        self.slices, start = {}, 0
        for f in self.free:
            size = int(np.prod(self.shapes[f]))
            self.slices[f] = slice(start, start + size)
            start += size
        self.dim = start
        self._base_tensors = design_tensors(base)

    def _lo_hi(self, field):
        return getattr(self.bounds, field)

    def encode(self, design: TendonDesign | None = None, inset: float | None = None) -> torch.Tensor:
        """u (D,) float64 of a design (default: the base), its free fields clamped into the bounds
        and at least ``inset`` (a fraction of the range, default 1e-4) inside them."""
        design = design or self.base
        edge = self._EDGE if inset is None else max(float(inset), self._EDGE)
        parts = []
        for f in self.free:
            lo, hi = self._lo_hi(f)
            x = np.asarray(getattr(design, f), dtype=np.float64).ravel()
            s = np.clip((x - lo) / (hi - lo), edge, 1 - edge)
            parts.append(np.log(s) - np.log1p(-s))
        return torch.tensor(np.concatenate(parts))

    def tensors(self, u: torch.Tensor) -> dict:
        """Design tensors for u (D,) or (E, D); differentiable in u. Fixed fields are shared."""
        if u.shape[-1] != self.dim or u.dim() not in (1, 2):
            raise ValueError(f"u: expected shape (D,) or (E, D) with D={self.dim}, got {tuple(u.shape)}")
        out = {f: t.to(u.device) for f, t in self._base_tensors.items()}
        lead = u.shape[:-1]
        for f in self.free:
            lo, hi = self._lo_hi(f)
            out[f] = (lo + (hi - lo) * torch.sigmoid(u[..., self.slices[f]].double())).reshape(
                lead + self.shapes[f])
        return out

    def to_unit(self, design: TendonDesign | None = None) -> np.ndarray:
        """x (D,) in [0, 1]^D of a design's free fields (default: the base): φ = lo + (hi − lo) x,
        clipped into the bounds. The coordinates a box-bounded search (CMA-ES) works in."""
        design = design or self.base
        parts = []
        for f in self.free:
            lo, hi = self._lo_hi(f)
            x = np.asarray(getattr(design, f), dtype=np.float64).ravel()
            parts.append(np.clip((x - lo) / (hi - lo), 0.0, 1.0))
        return np.concatenate(parts)

    def unit_tensors(self, x) -> dict:
        """Design tensors for x (D,) or (E, D) in [0, 1] (φ = lo + (hi − lo) x, linear; values
        outside [0, 1] are clipped). Fixed fields are shared."""
        x = torch.as_tensor(x, dtype=torch.float64).clamp(0.0, 1.0)
        if x.shape[-1] != self.dim or x.dim() not in (1, 2):
            raise ValueError(f"x: expected shape (D,) or (E, D) with D={self.dim}, got {tuple(x.shape)}")
        out = {f: t.to(x.device) for f, t in self._base_tensors.items()}
        lead = x.shape[:-1]
        for f in self.free:
            lo, hi = self._lo_hi(f)
            out[f] = (lo + (hi - lo) * x[..., self.slices[f]]).reshape(lead + self.shapes[f])
        return out

    def decode_unit(self, x) -> TendonDesign:
        """The validated design of one x (D,) in [0, 1]."""
        return tensors_to_design(self.unit_tensors(x))

    def decode(self, u: torch.Tensor) -> TendonDesign:
        """The validated design of one u (D,)."""
        return tensors_to_design(self.tensors(u.detach()))

    def describe(self) -> dict:
        return {"free": list(self.free), "dim": self.dim, "bounds": self.bounds.to_dict()}

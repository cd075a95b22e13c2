"""The floor a design allows: the closest its exact model brings the tip to a goal over the whole
winch range, min over θ_A ∈ winch_limits of ‖x_ee(θ_A) − x_goal‖.

No policy can end nearer than this on that design (or build), so a policy's final distance
splits into what the design loses (the floor) and what the policy loses (the rest).

The minimum is searched globally for the 2-winch chains here, without gradients (a winch
that stalls against a taut tendon, or a joint at its stop, puts kinks and flat pieces in the
distance that stall a gradient method): every command of a grid over the winch box, then
around each of the best few points a finer grid over the neighbouring cells, a quarter of
the spacing each level, then Adam from the best few (commands mapped into the box by a
sigmoid).
"""
from __future__ import annotations

import itertools

import torch

from .env import FIELD_DIMS, settle


def _expand(design: dict, index: torch.Tensor | None, count: int) -> dict:
    """Design tensors for ``count`` commands per entry: a shared field stays shared, a per-entry
    field (leading axis E) is gathered by ``index`` and given a command axis."""
    out = {}
    for f, v in design.items():
        if v.dim() == FIELD_DIMS[f] + 1:   # per entry
            v = v if index is None else v[index]
            out[f] = v.unsqueeze(1)
        else:
            out[f] = v
    return out


def _distances(design: dict, goals: torch.Tensor, wa: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """‖x_ee − goal‖ (C, K) m for commands wa (C, K, M) of the entries ``index`` (C,)."""
    _, _, ee = settle(_expand(design, index, wa.shape[1]), wa)
    return (ee - goals[index].unsqueeze(1)).norm(dim=-1)


def _polish(design, goals, index, wa0, lo, hi, iters: int, lr: float = 0.01):
    """Adam on the sigmoid coordinate of commands wa0 (C, K, M) within [lo, hi]; the best seen."""
    z0 = ((wa0 - lo) / (hi - lo)).clamp(1e-9, 1 - 1e-9)
    z = torch.logit(z0).requires_grad_(True)
    optimizer = torch.optim.Adam([z], lr=lr)
    best_d, best_wa = _distances(design, goals, wa0, index), wa0.clone()
    for _ in range(int(iters)):
        with torch.enable_grad():
            wa = lo + torch.sigmoid(z) * (hi - lo)
            _, _, ee = settle(_expand(design, index, wa.shape[1]), wa)
            sq = ((ee - goals[index].unsqueeze(1)) ** 2).sum(-1)
            optimizer.zero_grad()
            sq.sum().backward()
        d = sq.detach().sqrt()
        better = d < best_d
        best_d = torch.where(better, d, best_d)
        best_wa = torch.where(better.unsqueeze(-1), wa.detach(), best_wa)
        optimizer.step()
    return best_wa, best_d


@torch.no_grad()
def reach_floor(design: dict, goals: torch.Tensor, grid: int = 65, starts: int = 8, levels: int = 10,
                polish: int = 200, chunk: int = 64) -> dict:
    """The floor of each (design, goal) pair.

    Args:
        design: design tensors (:mod:`tentacle_codesign.design_space`), one shared design or a
            leading axis E (one per goal: builds of a design).
        goals: (E, 2) m, base frame.
        grid: points per winch of the first grid over the winch limits (grid^M commands), >= 2.
        starts: best points of each level searched around at the next, >= 1.
        levels: refinements after the first grid (each a 9-point-per-winch grid over ±2 of
            the last spacing, spacing / 4), >= 0: 10 levels take the first 0.2 rad spacing to 2e-7 rad.
        polish: Adam iterations from each of the ``starts`` best points at the end, >= 0 (a
            narrow curved valley along a fold of the workspace is where the grids stall).
        chunk: goals solved at once (memory: chunk · grid^M solves).

    Returns:
        ``distance_m`` (E,) the floor, ``winch_angles`` (E, M) rad the command reaching it.
    """
    goals = torch.as_tensor(goals, dtype=torch.float64)
    if goals.dim() != 2 or goals.shape[-1] != 2:
        raise ValueError(f"goals: expected shape (E, 2) in m, got {tuple(goals.shape)}")
    if int(grid) < 2 or int(starts) < 1 or int(levels) < 0:
        raise ValueError(f"grid >= 2, starts >= 1, levels >= 0: got {grid}, {starts}, {levels}")
    e = goals.shape[0]
    lim = design["winch_limits"].expand(e, *design["winch_limits"].shape[-2:])
    lo, hi = lim[..., 0], lim[..., 1]                                    # (E, M)
    m = lo.shape[-1]

    def box(points: int) -> torch.Tensor:   # (points^M, M) offsets in [-1, 1]
        axis = torch.linspace(-1, 1, points, dtype=torch.float64).tolist()
        return torch.tensor(list(itertools.product(*[axis] * m)), dtype=torch.float64)

    dist_out, wa_out = [], []
    for s in range(0, e, chunk):
        idx = torch.arange(s, min(s + chunk, e))
        l, h = lo[idx].unsqueeze(1), hi[idx].unsqueeze(1)                # (C, 1, M)
        wa = l + 0.5 * (box(int(grid)) + 1) * (h - l)                   # (C, G^M, M)
        step = (h - l) / (int(grid) - 1)
        d = _distances(design, goals, wa, idx)
        for _ in range(int(levels)):
            k = min(int(starts), d.shape[1])
            top = d.topk(k, dim=-1, largest=False).indices
            centre = torch.gather(wa, 1, top.unsqueeze(-1).expand(-1, -1, m))   # (C, k, M)
            local = box(9) * 2 * step.unsqueeze(1)                        # ±2 spacings, 9 points
            wa = torch.minimum(torch.maximum((centre.unsqueeze(2) + local).flatten(1, 2), l), h)
            wa = torch.cat([centre, wa], 1)                               # never lose the best
            step = step / 4
            d = _distances(design, goals, wa, idx)
        k = min(int(starts), d.shape[1])
        top = d.topk(k, dim=-1, largest=False).indices
        wa, d = _polish(design, goals, idx, torch.gather(wa, 1, top.unsqueeze(-1).expand(-1, -1, m)), l, h, polish)
        j = d.argmin(-1)
        rows = torch.arange(len(idx))
        dist_out.append(d[rows, j])
        wa_out.append(wa[rows, j])
    return {"distance_m": torch.cat(dist_out), "winch_angles": torch.cat(wa_out)}

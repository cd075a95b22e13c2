"""Results over seeds (co-design experiments, rig runs): interquartile mean, stratified bootstrap intervals, success rates, profiles.

Deep-RL results are judged over seeds with intervals (Agarwal et al. 2021, "Deep RL at the
Edge of the Statistical Precipice"). The scores here are final distances (mm, lower is
better), grouped by task (a goal, or an E2 stage) with one score per seed. The interval is
a **stratified** percentile bootstrap made with ``scipy.stats.bootstrap``: each task's seeds
are passed as a separate sample, which scipy resamples independently (``paired=False``), so
every resample keeps every task, as rliable's stratified bootstrap does; the statistic is
computed over the concatenated resample.
"""
from __future__ import annotations

import numpy as np
from scipy import stats as sps

SUCCESS_MM = (1.0, 2.0, 5.0)


def parse_seeds(text: str) -> list[int]:
    """``"0-4"`` -> [0, 1, 2, 3, 4]; ``"0,3,7"`` -> [0, 3, 7]. Raises ValueError naming --seeds."""
    try:
        seeds = []
        for part in str(text).split(","):
            a, _, b = part.strip().partition("-")
            seeds += list(range(int(a), int(b) + 1)) if b else [int(a)]
    except ValueError:
        raise ValueError(f"--seeds: must be a range A-B or a list A,B,C of integers >= 0, got {text!r}") from None
    if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds: must name distinct integers >= 0, got {text!r}")
    return seeds


def iqm(x) -> float:
    """Interquartile mean: the mean of the middle 50 % of the values (25 % trimmed each side)."""
    return float(sps.trim_mean(np.asarray(x, dtype=np.float64).ravel(), 0.25))


def _statistic(name: str):
    return {"mean": lambda v: float(np.mean(v)), "iqm": iqm, "median": lambda v: float(np.median(v))}[name]


def stratified_interval(scores_by_task: list, statistic: str = "iqm", confidence: float = 0.95,
                        n_resamples: int = 2000, seed: int = 0) -> tuple[float, float]:
    """(low, high) percentile interval of ``statistic`` over all runs, seeds resampled within tasks.

    Args:
        scores_by_task: one 1-D array of per-seed scores per task.
    """
    groups = [np.asarray(g, dtype=np.float64).ravel() for g in scores_by_task]
    if not groups or any(len(g) == 0 for g in groups):
        raise ValueError("scores_by_task: every task needs at least one score")
    f = _statistic(statistic)
    values = np.concatenate(groups)
    if np.ptp(values) == 0.0 or all(len(g) == 1 for g in groups):
        v = f(values)  # nothing to resample: the interval is the point
        return v, v
    groups = [g if len(g) > 1 else np.repeat(g, 2) for g in groups]  # a one-seed task stays fixed

    def stat(*samples, axis=-1):
        return np.apply_along_axis(f, axis, np.concatenate(samples, axis=axis))

    res = sps.bootstrap(tuple(groups), stat, n_resamples=n_resamples, confidence_level=confidence,
                        method="percentile", paired=False, vectorized=True,
                        rng=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def summarize(scores_by_task: dict, seed: int = 0) -> dict:
    """Mean, IQM, their 95 % stratified intervals and success rates of one method's runs."""
    groups = [np.asarray(v, dtype=np.float64) for v in scores_by_task.values()]
    allv = np.concatenate(groups)
    out = {"runs": int(allv.size), "tasks": len(groups), "mean_mm": float(allv.mean()), "iqm_mm": iqm(allv),
           "median_mm": float(np.median(allv)),
           "mean_ci_mm": stratified_interval(groups, "mean", seed=seed),
           "iqm_ci_mm": stratified_interval(groups, "iqm", seed=seed)}
    for t in SUCCESS_MM:
        out[f"within_{t:g}mm"] = float(np.mean(allv <= t))
    return out


def performance_profile(scores, thresholds) -> np.ndarray:
    """Fraction of runs with a final distance at or below each threshold (mm)."""
    s = np.asarray(scores, dtype=np.float64).ravel()
    return np.array([np.mean(s <= t) for t in np.asarray(thresholds, dtype=np.float64)])


def plot_profiles(scores_by_method: dict, path) -> None:
    """The performance profile of each method (fraction of runs below each distance, log axis)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    allv = np.concatenate([np.ravel(v) for v in scores_by_method.values()])
    lo, hi = max(float(allv[allv > 0].min()) if np.any(allv > 0) else 1e-4, 1e-4), max(float(allv.max()), 1e-3)
    t = np.geomspace(lo / 2, hi * 2, 200)
    fig = Figure(figsize=(5.5, 3.5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for method, scores in scores_by_method.items():
        ax.step(t, performance_profile(scores, t), where="post", label=f"{method} ({np.size(scores)} runs)")
    ax.set_xscale("log")
    ax.set_xlabel("final distance (mm)")
    ax.set_ylabel("fraction of runs at or below")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)

"""Identify the robot that was built from what it recorded: least squares through the exact model.

Pure core (numpy, torch, tentacle_model; no rclpy, no bag reading: see
:mod:`tentacle_policy.identify_cli`). Data are settled samples (:class:`Samples`): measured
winch angles θ_A (the servos' encoders), the camera's joint angles θ_J and end effector x_ee.
The model predicts them from the build's parameters φ:

    θ_J,cam = θ_J(φ, θ_A) + δ          θ_J(φ, θ_A) = the exact equilibrium (tentacle_model.solve)
    x_ee    = FK(θ_J(φ, θ_A), L)

with δ (N,) rad the camera's joint offsets (a tag glued a little turned). φ holds every R^F_ij,
R^A_i, L_j and l_pre_j (m); R^e and k are held at the drawing (R^e sets the unit of l_pre, k
only the tensions). The fit minimises Σ (r/σ)² over the joint residuals (σ_J, rad) and the tip
residuals (σ_tip, m), by Levenberg-Marquardt on the exact Jacobian (torch forward-mode
autograd through the solver, which differentiates its certified active set exactly), with
box bounds by projection. σ_J and σ_tip are the noise scales of the camera at first and are
then re-estimated from the fit's residuals (one refit), so neither kind of data dominates by
its unit.

What the data can and cannot say (the report computes it from the Jacobian's singular
values; two facts hold for every chain):

* **Gauge of each winch.** Scaling winch i's R^A_i and its whole row R^F_i by one factor
  changes no joint angle (only tensions, which no sensor here sees). So R^A is held at the
  drawing by default and R^F_i / R^A_i is what is identified; the report shows the null
  direction. A measured winch torque would fix the scale; this rig has none.
* **Hysteresis.** Capstan and joint friction make the chain settle at different angles for
  the same command when approached from opposite sides. The model is single valued, so half
  that difference is a floor under any fit's residual; :func:`hysteresis_floor` measures it
  on commands the excitation visits from both sides.

When the data cannot say (:func:`refusals`): ``identify`` refuses data whose Jacobian over the
free parameters has rank below their number minus the gauge, with fewer than
:data:`MIN_SAMPLES_PER_PARAMETER` settled samples per free parameter, or without an
excitation episode. Forced past that, a free parameter with weight in a null direction of
that Jacobian is *unidentified* (:attr:`Fit.identified` False, stderr NaN): no data move it.

Uncertainty: the Gauss-Newton covariance s² (JᵀJ)⁺ over the identified directions (s² the
residual variance per degree of freedom, residuals minus rank), checked by a bootstrap that
resamples whole episodes (at least 2).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch

from tentacle_model import TendonDesign
from tentacle_model.equilibrium import solve_arrays
from tentacle_model.kinematics import end_effector

GROUPS = ("flexion_radii", "winch_radii", "link_lengths", "pre_elongation", "joint_offsets")
DEFAULT_FREE = ("flexion_radii", "link_lengths", "pre_elongation", "joint_offsets")  # R^A: gauge
#: a parameter step the report calls "small", per group (m, m, m, m, rad): the fabrication
#: tolerance of the emulated rig (±0.1 mm, ±0.2 mm) and a camera offset of 0.01 rad. Columns of
#: the Jacobian are scaled by it so singular values of different units compare.
SCALE = {"flexion_radii": 1e-4, "winch_radii": 1e-4, "link_lengths": 1e-4, "pre_elongation": 2e-4,
         "joint_offsets": 1e-2}
CAMERA_SIGMA_JOINT_RAD = 0.002  # the camera estimator's joint noise (bench_vision, p95 0.002 rad)
CAMERA_SIGMA_TIP_M = 0.5e-3
RANK_TOLERANCE = 1e-6  # singular values below this × the largest count as zero
#: a free parameter whose unit vector projects onto the null space by more than this is
#: unidentified; a parameter outside every exact null direction keeps ~1e-15 there (round-off)
NULL_WEIGHT = 1e-3
#: settled samples per free parameter below which ``identify`` refuses. Rank only says which
#: directions are seen, not how well: a handful of poses per parameter leaves the smallest
#: singular values set by single samples and the residual-based noise scale on few degrees of
#: freedom. 3 per parameter gives K·N − P ≥ 8 P joint residuals of freedom (N = 3: σ known to
#: ~7 % at P = 15); the excitation gives 8 (123 steps), its levels = 4 version 4.5, one policy
#: episode of 20 steps 1.3.
MIN_SAMPLES_PER_PARAMETER = 3


class IdentifyError(ValueError):
    """Bad input to the identification, naming the field and the rule."""


@dataclasses.dataclass(frozen=True)
class Samples:
    """Settled measurements, K of them. Arrays, SI units.

    Attributes:
        winch_angles: (K, M) measured θ_A, rad.
        joint_angles: (K, N) camera θ_J, rad.
        end_effector: (K, 2) camera x_ee in frame base, m; a NaN row: none measured.
        episode: (K,) int, which episode each sample is from (the bootstrap's unit).
        winding: (K,) bool, the last command change before the sample wound a tendon in
            (net positive), for the residual split and the hysteresis floor.
        command: (K, M) the command in force, rad (identical commands are revisits).
    """

    winch_angles: np.ndarray
    joint_angles: np.ndarray
    end_effector: np.ndarray
    episode: np.ndarray
    winding: np.ndarray
    command: np.ndarray

    def __post_init__(self):
        k = len(self.winch_angles)
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if len(v) != k:
                raise IdentifyError(f"{f.name}: must have one row per sample ({k}), got {len(v)}")
        for name in ("winch_angles", "joint_angles", "command"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise IdentifyError(f"{name}: every value must be finite")

    def subset(self, mask) -> "Samples":
        return Samples(*(getattr(self, f.name)[mask] for f in dataclasses.fields(self)))

    @staticmethod
    def concatenate(parts: list["Samples"]) -> "Samples":
        return Samples(*(np.concatenate([getattr(p, f.name) for p in parts]) for f in dataclasses.fields(Samples)))


@dataclasses.dataclass(frozen=True)
class Layout:
    """Which parameters are fitted: (group, index) per entry of the parameter vector."""

    design: TendonDesign
    free: tuple

    def entries(self, groups=None) -> list[tuple[str, tuple]]:
        d, out = self.design, []
        shapes = {"flexion_radii": (d.num_winches, d.num_joints), "winch_radii": (d.num_winches,),
                  "link_lengths": (d.num_joints,), "pre_elongation": (d.num_joints,), "joint_offsets": (d.num_joints,)}
        for g in GROUPS:
            if g in (self.free if groups is None else groups):
                out += [(g, idx) for idx in np.ndindex(shapes[g])]
        return out

    def label(self, group: str, idx: tuple) -> str:
        symbol = {"flexion_radii": "R^F", "winch_radii": "R^A", "link_lengths": "L", "pre_elongation": "l_pre",
                  "joint_offsets": "δ"}[group]
        return f"{symbol}[{','.join(str(i + 1) for i in idx)}]"


def values_of(design: TendonDesign, offsets) -> dict:
    """The parameter groups of a design plus camera offsets, as float64 numpy arrays."""
    return {"flexion_radii": design.flexion_radii.copy(), "winch_radii": design.winch_radii.copy(),
            "link_lengths": design.link_lengths.copy(), "pre_elongation": design.pre_elongation.copy(),
            "joint_offsets": np.asarray(offsets, dtype=np.float64).copy()}


def _vector(layout: Layout, values: dict, groups=None) -> np.ndarray:
    return np.array([values[g][idx] for g, idx in layout.entries(groups)], dtype=np.float64)


def _tensors(layout: Layout, base: dict, x: torch.Tensor, groups=None) -> dict:
    """The groups as tensors, the entries of ``x`` (differentiable) in place of the base values."""
    out = {g: torch.as_tensor(v, dtype=torch.float64) for g, v in base.items()}
    pos = {g: [] for g in GROUPS}
    for k, (g, idx) in enumerate(layout.entries(groups)):
        pos[g].append((idx, k))
    for g, items in pos.items():
        if items:
            t = out[g].clone()
            flat = t.reshape(-1)
            idx = torch.tensor([np.ravel_multi_index(i, t.shape) for i, _ in items])
            flat = flat.index_put((idx,), x[[k for _, k in items]])
            out[g] = flat.reshape(t.shape)
    return out


def predict(design: TendonDesign, values: dict, winch_angles) -> tuple:
    """Model of the measurements: (camera joint angles (K, N) rad, end effector (K, 2) m).

    ``values`` maps the groups of :data:`GROUPS` to arrays or tensors (torch in: torch out,
    differentiable)."""
    t = {g: torch.as_tensor(v, dtype=torch.float64) for g, v in values.items()}
    a = torch.as_tensor(winch_angles, dtype=torch.float64)
    theta = solve_arrays(t["flexion_radii"], t["winch_radii"], torch.tensor(design.extension_radius),
                         t["pre_elongation"], torch.tensor(design.joint_limits.copy()), torch.tensor(design.stiffness),
                         a).joint_angles
    return theta + t["joint_offsets"], end_effector(theta, t["link_lengths"])


@dataclasses.dataclass
class Residuals:
    """RMS residuals of a parameter set on samples: per joint (N,) rad, tip (m), and by branch."""

    joint_rms_rad: np.ndarray
    tip_rms_m: float
    tip_median_m: float
    joint_rms_winding_rad: float
    joint_rms_unwinding_rad: float

    def as_dict(self) -> dict:
        return {"joint_rms_rad": [float(v) for v in self.joint_rms_rad], "tip_rms_mm": 1e3 * self.tip_rms_m,
                "tip_median_mm": 1e3 * self.tip_median_m, "joint_rms_winding_rad": self.joint_rms_winding_rad,
                "joint_rms_unwinding_rad": self.joint_rms_unwinding_rad}


def residuals(design: TendonDesign, values: dict, samples: Samples) -> Residuals:
    with torch.no_grad():
        q, tip = (v.numpy() for v in predict(design, values, samples.winch_angles))
    e = q - samples.joint_angles
    has = np.all(np.isfinite(samples.end_effector), axis=1)
    d = np.linalg.norm(tip[has] - samples.end_effector[has], axis=1)

    def rms(x):
        return float(np.sqrt(np.mean(x ** 2))) if x.size else math.nan
    return Residuals(np.sqrt(np.mean(e ** 2, axis=0)), rms(d), float(np.median(d)) if d.size else math.nan,
                     rms(e[samples.winding]), rms(e[~samples.winding]))


@dataclasses.dataclass
class Fit:
    """Result of :func:`fit`. Arrays over the free parameters in :meth:`Layout.entries` order."""

    layout: Layout
    values: dict  # every group, identified (free) or held (others)
    x: np.ndarray
    stderr: np.ndarray
    correlation: np.ndarray
    iterations: int
    cost: float
    sigma_joint_rad: float
    sigma_tip_m: float
    before: Residuals
    after: Residuals
    converged: bool
    rank: int  # of the column-scaled Jacobian over the free parameters, at the fit
    identified: np.ndarray  # (P,) bool: False for weight in a null direction (stderr NaN there)

    def design(self, meta_name: str = "identified") -> TendonDesign:
        """The identified build as a (validated) :class:`TendonDesign`."""
        v = self.values
        return self.layout.design.with_changes(flexion_radii=v["flexion_radii"], winch_radii=v["winch_radii"],
                                               link_lengths=v["link_lengths"], pre_elongation=v["pre_elongation"])


def _bounds(layout: Layout, values: dict) -> tuple[np.ndarray, np.ndarray]:
    """Box bounds: radii and lengths stay > 0 (at least 10 % of the drawing), l_pre within
    ±R^e·π (a rest angle within a half turn), offsets within ±0.5 rad."""
    lo, hi = [], []
    re = layout.design.extension_radius
    for g, idx in layout.entries():
        v = values[g][idx]
        if g in ("flexion_radii", "winch_radii", "link_lengths"):
            lo.append(0.1 * v), hi.append(10.0 * v)
        elif g == "pre_elongation":
            lo.append(-math.pi * re), hi.append(math.pi * re)
        else:
            lo.append(-0.5), hi.append(0.5)
    return np.array(lo), np.array(hi)


def _weighted_residual(layout, base, samples, sigma_joint, sigma_tip, groups=None):
    has = torch.as_tensor(np.all(np.isfinite(samples.end_effector), axis=1))
    q_meas = torch.as_tensor(samples.joint_angles)
    tip_meas = torch.as_tensor(np.nan_to_num(samples.end_effector))

    def r(x):
        q, tip = predict(layout.design, _tensors(layout, base, x, groups), samples.winch_angles)
        return torch.cat([((q - q_meas) / sigma_joint).reshape(-1), ((tip - tip_meas)[has] / sigma_tip).reshape(-1)])
    return r


def jacobian(r, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(residual (R,), Jacobian (R, P)) of r at x: forward-mode autograd, one pass per parameter."""
    xt = torch.as_tensor(x, dtype=torch.float64)
    with torch.no_grad():
        r0 = r(xt)
    J = torch.autograd.functional.jacobian(r, xt, vectorize=True, strategy="forward-mode")
    return r0.numpy(), J.detach().numpy()


def _levenberg_marquardt(r, x, lo, hi, max_iter, tol):
    lam, it, converged = 1e-3, 0, False
    res, J = jacobian(r, x)
    cost = float(res @ res)
    for it in range(1, max_iter + 1):
        H, g = J.T @ J, J.T @ res
        D = np.diag(np.maximum(np.diag(H), 1e-12 * max(np.diag(H).max(), 1e-300)))
        while True:
            step = np.linalg.solve(H + lam * D, -g)
            x_new = np.clip(x + step, lo, hi)
            with torch.no_grad():
                r_new = r(torch.as_tensor(x_new)).numpy()
            new_cost = float(r_new @ r_new)
            if np.isfinite(new_cost) and new_cost <= cost:
                break
            lam *= 4.0
            if lam > 1e12:
                return x, cost, it, True  # no descent direction left: a (constrained) minimum
        decrease = cost - new_cost
        x, lam = x_new, max(lam / 3.0, 1e-12)
        res, J = jacobian(r, x)
        cost = new_cost
        if decrease <= tol * max(cost, 1e-300) or np.max(np.abs(step)) < 1e-15:
            converged = True
            break
    return x, cost, it, converged


def _checked_layout(samples: Samples, design: TendonDesign, free) -> Layout:
    unknown = [g for g in free if g not in GROUPS]
    if unknown:
        raise IdentifyError(f"free: unknown parameter group(s) {unknown}; choose from {list(GROUPS)}")
    if not free:
        raise IdentifyError(f"free: must name at least one parameter group of {list(GROUPS)}")
    if samples.winch_angles.shape[1:] != (design.num_winches,) or samples.joint_angles.shape[1:] != (design.num_joints,):
        raise IdentifyError(f"samples: winch_angles must be (K, {design.num_winches}) and joint_angles "
                            f"(K, {design.num_joints}) for this design, got {samples.winch_angles.shape} and "
                            f"{samples.joint_angles.shape}")
    return Layout(design, tuple(g for g in GROUPS if g in free))


def fit(samples: Samples, design: TendonDesign, free=DEFAULT_FREE, start_offsets=None, max_iter: int = 60,
        tol: float = 1e-12) -> Fit:
    """Least-squares identification of the build from ``samples`` (module docstring).

    Args:
        samples: settled measurements. design: the drawing (start point, and the held values).
        free: the groups to fit (of :data:`GROUPS`; default every group but the gauge R^A).
        start_offsets: (N,) starting camera offsets, rad (default 0).
    """
    layout = _checked_layout(samples, design, free)
    n_par = len(layout.entries())
    if len(samples.winch_angles) * design.num_joints <= n_par:
        raise IdentifyError(f"samples: {len(samples.winch_angles)} samples give fewer residuals than the "
                            f"{n_par} free parameters; record an excitation run")
    base = values_of(design, np.zeros(design.num_joints) if start_offsets is None else start_offsets)
    x0 = _vector(layout, base)
    lo, hi = _bounds(layout, base)
    sj, st = CAMERA_SIGMA_JOINT_RAD, CAMERA_SIGMA_TIP_M
    before = residuals(design, base, samples)
    x, total_it = x0, 0
    for _ in range(2):  # fit, re-estimate the noise scales from the residuals, refit
        r = _weighted_residual(layout, base, samples, sj, st)
        x, cost, it, converged = _levenberg_marquardt(r, x, lo, hi, max_iter, tol)
        total_it += it
        values = {g: v.detach().numpy() for g, v in _tensors(layout, base, torch.as_tensor(x)).items()}
        after = residuals(design, values, samples)
        sj = max(float(np.sqrt(np.mean(after.joint_rms_rad ** 2))), 1e-6)
        st = max(after.tip_rms_m, 1e-7) if math.isfinite(after.tip_rms_m) else st
    r = _weighted_residual(layout, base, samples, sj, st)
    res, J = jacobian(r, x)
    scale = _scales(layout)
    rank, sv, vt = _scaled_svd(J, scale)
    identified = _identified(vt, rank)
    # the covariance on the seen directions only; the fit spends one degree of freedom per seen
    # direction (rank), not per parameter, so s² divides by R − rank (the guard above: >= 1)
    dof = len(res) - rank
    seen = vt[:rank] * scale
    cov = float(res @ res) / dof * (seen.T / sv[:rank] ** 2) @ seen
    stderr = np.where(identified, np.sqrt(np.maximum(np.diag(cov), 0.0)), np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(stderr, stderr)
    return Fit(layout, values, x, stderr, corr, total_it, float(res @ res), sj, st, before, after, converged,
               rank, identified)


def _scales(layout: Layout) -> np.ndarray:
    return np.array([SCALE[g] for g, _ in layout.entries()])


def _scaled_svd(J: np.ndarray, scale: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    """(rank, singular values, Vᵀ (P, P)) of J with its columns scaled by ``scale``."""
    _, sv, vt = np.linalg.svd(J * scale, full_matrices=True)
    sv = np.concatenate([sv, np.zeros(len(vt) - len(sv))])  # fewer residuals than columns: zeros
    return int(np.sum(sv > RANK_TOLERANCE * sv[0])) if sv[0] > 0 else 0, sv, vt


def _identified(vt: np.ndarray, rank: int) -> np.ndarray:
    """(P,) bool: the parameter's weight in the null space (the rows of Vᵀ past the rank) is
    at most :data:`NULL_WEIGHT`."""
    return np.sqrt(np.sum(vt[rank:] ** 2, axis=0)) <= NULL_WEIGHT


def gauge(layout: Layout) -> int:
    """Null directions every data set has among the free parameters: one per winch when R^A
    and R^F are both free (module docstring), else none."""
    both = {"flexion_radii", "winch_radii"} <= set(layout.free)
    return layout.design.num_winches if both else 0


def refusals(samples: Samples, design: TendonDesign, free=DEFAULT_FREE, excitation_episodes: int = 0) -> list[str]:
    """Why ``samples`` cannot identify the ``free`` groups of ``design``: one message per rule
    broken, naming it and the numbers (empty: they can). Rules: at least
    :data:`MIN_SAMPLES_PER_PARAMETER` settled samples per free parameter; at least one
    excitation episode among them (``excitation_episodes``, counted by the caller, which knows
    the episodes' kinds); the column-scaled Jacobian over the free parameters at the drawing
    (camera noise scales) of rank at least their number minus :func:`gauge`."""
    layout = _checked_layout(samples, design, free)
    n_par, k = len(layout.entries()), len(samples.winch_angles)
    out = []
    if k < MIN_SAMPLES_PER_PARAMETER * n_par:
        out.append(f"samples: {k} settled samples for {n_par} free parameters; the rule is at least "
                   f"{MIN_SAMPLES_PER_PARAMETER} per free parameter ({MIN_SAMPLES_PER_PARAMETER * n_par})")
    if excitation_episodes < 1:
        out.append("episodes: no excitation episode among the samples; the rule is at least one (only an "
                   "excitation run visits every tendon regime, from both sides)")
    base = values_of(design, np.zeros(design.num_joints))
    r = _weighted_residual(layout, base, samples, CAMERA_SIGMA_JOINT_RAD, CAMERA_SIGMA_TIP_M)
    _, J = jacobian(r, _vector(layout, base))
    rank, _, vt = _scaled_svd(J, _scales(layout))
    need = n_par - gauge(layout)
    if rank < need:
        unseen = [layout.label(g, idx) for (g, idx), ok in zip(layout.entries(), _identified(vt, rank)) if not ok]
        out.append(f"rank: the Jacobian over the {n_par} free parameters has rank {rank} at the drawing; the rule is "
                   f"at least {need} (free parameters {n_par} minus the gauge {gauge(layout)}); not seen: "
                   + ", ".join(unseen))
    return out


@dataclasses.dataclass
class Identifiability:
    """Singular values of the column-scaled Jacobian over every parameter group (the gauge
    included), and what the small ones say."""

    labels: list
    singular_values: np.ndarray  # descending, in units of residual σ per :data:`SCALE` step
    rank: int
    null_directions: list  # per zero singular value: [(label, weight), ...] with |weight| >= 0.2


def identifiability(fit_: Fit, samples: Samples) -> Identifiability:
    """Rank and null directions of the problem with every group free, at the fitted point."""
    layout = Layout(fit_.layout.design, GROUPS)
    entries = layout.entries()
    r = _weighted_residual(layout, fit_.values, samples, fit_.sigma_joint_rad, fit_.sigma_tip_m)
    _, J = jacobian(r, _vector(layout, fit_.values))
    rank, s, vt = _scaled_svd(J, _scales(layout))
    null = []
    for v in vt[rank:]:
        null.append([(layout.label(g, idx), float(w)) for (g, idx), w in zip(entries, v) if abs(w) >= 0.2])
    return Identifiability([layout.label(g, idx) for g, idx in entries], s, rank, null)


#: the bootstrap resamples whole episodes: consecutive samples of one episode share its errors
#: (the camera's calibration, the path's hysteresis), so resampling single samples would
#: report a spread that is too small
MIN_BOOTSTRAP_EPISODES = 2


def bootstrap(samples: Samples, design: TendonDesign, fit_: Fit, n: int = 20, seed: int = 0) -> np.ndarray:
    """(P,) standard deviation of each free parameter (m or rad) over ``n`` refits on episodes
    resampled with replacement; NaN where the fit left the parameter unidentified.

    Raises IdentifyError for fewer than :data:`MIN_BOOTSTRAP_EPISODES` episodes."""
    rng = np.random.default_rng(seed)
    units = np.unique(samples.episode)
    if len(units) < MIN_BOOTSTRAP_EPISODES:
        raise IdentifyError(f"episode: the bootstrap resamples whole episodes and needs at least "
                            f"{MIN_BOOTSTRAP_EPISODES}, got {len(units)}")
    estimates = []
    for _ in range(n):
        chosen = rng.choice(units, size=len(units), replace=True)
        part = Samples.concatenate([samples.subset(samples.episode == u) for u in chosen])
        f = fit(part, design, free=fit_.layout.free, max_iter=20)
        estimates.append(f.x)
    return np.where(fit_.identified, np.std(np.array(estimates), axis=0, ddof=1), np.nan)


#: two visits of a command are compared only where the measured winch angles agree this well
#: (rad; the XM430's resolution is 0.0015 rad): a winch that stalled short of the command, or a
#: servo tracking error, is a different input, not hysteresis
SAME_WINCH_RAD = 0.003


def hysteresis_floor(samples: Samples) -> tuple[float, int]:
    """(RMS over revisited commands of half the joint-angle difference between a winding and
    an unwinding visit at the same measured winch angles, rad; number of such commands). Any single-valued model's joint RMS on
    those samples is at least this: for measurements a, b and one model value m,
    (m − a)² + (m − b)² ≥ (a − b)² / 2, with equality at the midpoint)."""
    halves = []
    keys = {}
    for k, c in enumerate(np.round(samples.command, 9)):
        keys.setdefault((int(samples.episode[k]), tuple(c)), []).append(k)
    for idx in keys.values():
        up = [k for k in idx if samples.winding[k]]
        down = [k for k in idx if not samples.winding[k]]
        for u in up:
            same = [k for k in down if np.abs(samples.winch_angles[k] - samples.winch_angles[u]).max() <= SAME_WINCH_RAD]
            if same:
                halves.append(0.5 * (samples.joint_angles[u] - samples.joint_angles[same].mean(0)))
                break
    if not halves:
        return math.nan, 0
    return float(np.sqrt(np.mean(np.array(halves) ** 2))), len(halves)

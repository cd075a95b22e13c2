"""The emulated rig's "physical" tendon chain: a true build with the non-idealities of hardware.

Pure module (numpy, PyYAML and :mod:`tentacle_model`; no ROS, no torch, no scipy). The bus
emulator uses it for the load on its servos and for the true joint angles
(``true_joint_states``); no product node imports it.

What it adds to the exact model of :mod:`tentacle_model` (paper Section III-B: the chain
settles at the θ_J that minimises U = ½ k Σ_j (R^e θ_j + l_pre_j)² with tendon slack
w = R^F θ_J − R^A θ_A ≥ 0 and the joint stops):

1. **A true build.** :func:`sample_build` moves every R^F_ij, R^A_i, L_j and l_pre_j off the
   drawing by a seeded fabrication error, uniform in ±tol (default ±0.1 mm on radii and
   lengths, ±0.2 mm on pre-elongations, as the co-design's ``tolerance_evaluation``), l_pre
   clipped at ≥ 0 (a negative pre-elongation would be a slack band, which cannot push).
2. **Non-idealities**, each switched and sized in ``config/emulation/physical_chain.yaml``
   (:class:`NonIdealities`; defaults and their sources below and in that file).

The state is quasi-static but path dependent. Each :meth:`PhysicalChain.step` solves one
*incremental* problem, the standard time-discrete form of a rate-independent system (stored
energy plus the dissipation distance from the previous state, minimised)::

    minimise   Σ_j E_j(R^e θ_j + l_pre_j)                  elastic bands            (1)
             + Σ_i,s ½ k_is e_is²                           tendon (segment) stretch  (2)
             + Σ_j τ_f,j |θ_j − θ_j,prev|                    Coulomb joint friction   (3)
             + Σ_i,j T_ij [(e^{μβ_ij} − 1) u_ij⁺ + (1 − e^{−μβ_ij}) u_ij⁻]   capstan  (4)
             + Σ_i τ_d |d_i − d_i,play|                      drum inside its play     (5)
    subject to the tendons (below), θ_lo ≤ θ_J ≤ θ_hi, θ_A,i − b/2 ≤ d_i ≤ θ_A,i + b/2.

Every term is convex and every constraint linear, so each step is a convex program with a
unique minimiser. Terms (3)-(5) are positively homogeneous of degree one in the increment:
the result depends on the path, not on the rate (tested: the same path at 10, 40 or 160
steps ends in the same state), and a step with an unchanged command returns the previous
state exactly (the previous minimiser stays one, by D(x − x') ≥ D(x − x_prev) − D(x' − x_prev)).

Terms, with their derivation (paper symbols; SI units):

(1) **Nonlinear elastic band.** Latex is not a linear spring. Its nominal force against the
    stretch ratio λ = 1 + Δl/ℓ0 (Δl = R^e θ_j + l_pre_j, ℓ0 the band's unstretched free
    length) follows the Martin-Roth-Stiehler relation for pure-gum natural rubber (L. A. Wood,
    "Uniaxial extension and compression in stress-strain relations of rubber", J. Res. NBS
    82(1), 1977): F(λ) = k ℓ0 (λ⁻¹ − λ⁻²) exp(A (λ − λ⁻¹)), A ≈ 0.38. Its slope at λ = 1 is
    k, so the design's k is the band's small-strain stiffness; the band is ≈ 11 % softer than
    k Δl at 10 % strain and 28 % at 30 %. E_j = ∫ F dΔl is convex wherever F rises (checked
    over the stretch the build can reach, else :class:`NonIdealityError`). The joint feels
    −R^e F. For Δl < 0 (never reached: only the bands pull towards −θ) E_j = ½ k Δl².
(2) **Flexion-tendon stretch.** Tendon i has EA_i; its free length is ℓ_base + Σ_j L_j. The
    geometric slack w may go negative by the elastic elongation, which holds T = k_t e:
    compliance adds T/k_t to the tendon length (k_t = EA / (ℓ_base + Σ L)). Without capstan
    friction the tendon carries one tension and is one such spring: the constraint is
    R^F_i θ_J − R^A_i d_i + e_i ≥ 0 with the energy ½ k_t e_i², the tension its multiplier.
    With capstan friction it is N + 1 tension-only segments s (drum to joint 1 inside the
    base, then one along each link, k_is = EA / length), each with e_is ≥ ε_is, e_is ≥ 0, and
    ε_is its geometric elongation: segment 0 changes by R^A Δd − u_i1, segment j by
    −R^F_ij Δθ_j + u_ij − u_i,j+1 (u_i,N+1 = 0), where u_ij is the tendon's slip over pulley
    j towards the winch (a variable); these sum to −Δw. Tension of a segment: k_is e_is.
    Winding beyond the stops is absorbed by the stretch (tension k_t × excess, finite).
    With stretch off, a frictionless tendon is the exact constraint w ≥ 0 (a winch beyond
    what the chain gives at its stops stalls there, as in :func:`tentacle_model.solve`:
    ``saturated``), a frictional one is quasi-rigid segments (EA = 1e6 N).
(3) **Coulomb joint friction** τ_f,j (N m, rate- and load-independent): stationarity gives
    k R^e Δl_j + σ_j τ_f = Σ_i R^F_ij T_ij, σ_j ∈ [−1, 1] (= sign Δθ_j when the joint moves):
    a joint moves only once the net tendon-minus-band torque exceeds τ_f. Two joints on one
    tendon: θ_2 − θ_1 = τ_f / (k R^e²) while winding, −τ_f / (k R^e²) while unwinding (a dead
    band of ±τ_f / (k R^e²) in their distribution); one joint returns only to τ_f / (k R^e²)
    above its rest angle.
(4) **Capstan friction over the pulleys.** Tendon i runs from its drum over a guide in the
    base (wrap β_base) and then over the pulley arc of every joint j (fixed to link j−1,
    centred on joint j) to its anchor on the last link. The arc's wrap is
    β_ij = β_joint + max(θ_j, 0) (the tendon lies on the arc over the angle the joint has
    turned). A rope sliding over a surface obeys the capstan law T_in / T_out = e^{μβ} in
    the direction of sliding, so with T_ij the tension past arc j (on link j) the friction
    force φ_ij = T_i,j−1 − T_ij is (e^{μβ} − 1) T_ij when the tendon slides towards the winch
    (u_ij > 0, winding), −(1 − e^{−μβ}) T_ij when it slides away (unwinding), and anything in
    between while it sticks: term (4) is exactly that dissipation (its subgradient in u_ij
    is φ_ij, the stationarity in u_ij is T_i,j−1 − T_ij = φ_ij). The tension seen at joint j
    is therefore e^{∓μ Σ_{l≤j} β_il} times the winch's (− winding, + unwinding), decided by
    the direction each pulley actually slides in, and a pulley sticks while the tension
    ratio across it stays inside [e^{−μβ}, e^{μβ}]. The segments' elasticity (2) makes the
    friction at sticking pulleys determinate (in a rigid tendon the static friction at
    several sticking contacts is not). The bound depends on the unknown T_ij and β on θ_J
    (a quasi-variational inequality, as Coulomb friction with an unknown normal force): a
    fixed point, each iteration one convex program with the last iterate's bounds, started
    from the last two steps' trend and Anderson-accelerated (damped after 12 iterations);
    4-6 iterations at rig speed, converged when no bound moves by more than 1e-9 N
    (relative above 1 N). Approximation: the wrap of the base guide is constant.
(5) **Servo backlash** b, the total play between the shaft angle θ_A (what the emulated servo
    reports) and the drum d. The tendon only ever pulls the drum towards unwinding, so a
    taut tendon holds it on the unwinding flank (d = θ_A − b/2, whichever way the shaft
    turns: no dead band under load, the flank carries T R^A); a slack drum is held by the
    output stage's friction τ_d where it was until a flank pushes it (a play operator: the
    reversal dead band equals b). Where the encoder sits decides whether a driver sees the
    play; it is taken between the reported angle and the drum, the worst case for an
    open-loop command.

Profile-following lag: the emulated servo's trapezoidal profile (:mod:`tentacle_sim.servo`,
sized by the driver config's profile velocity and acceleration) is kept; this module takes
the shaft angles it produces. ``profile_lag`` off makes the emulator feed the servos' goals.

With every non-ideality off, :meth:`PhysicalChain.step` is ``tentacle_model.solve(build, θ_A)``
itself. Otherwise each convex program is solved by an active-set Newton solve on the previous
step's active set (accepted only with a KKT certificate: feasible, multipliers ≥ 0,
stationary), falling back to a dense primal-dual interior-point method (Mehrotra) that finds
the active set, which the same solve then polishes. Never NaN, never an exception for a
finite command: a step whose solve fails keeps the last pose (``converged`` False,
``solver_failures`` counted). About 2.5 ms a step at rig speed (median, numpy, one core).

Defaults (``config/emulation/physical_chain.yaml`` repeats them with their sources):
μ = 0.15 (a 180° wrap of braided Dyneema over a stainless carabiner passes 60 % of the
tension, hwstock.org/rope/binerpulley: μ = −ln 0.6 / π = 0.16); β_base = π/2 (the tendon
turns from the drum into the chain); β_joint = 0 (straight chain: the tendon lies along the
links); τ_f = 2 mN m (printed joint on a Ø3 mm steel pin, dry PLA on steel μ ≈ 0.3, radial
load ≈ 5 N: 0.3 × 5 N × 1.5 mm); EA = 10 kN (0.4 mm UHMWPE braid, ~0.1 mm² of ~100 GPa fibre,
construction stretch pulled out; with every default the emulated open-loop tip error over
random commands on seeded builds of paper_initial is 17.6 mm, the paper's measured 17.5 mm),
ℓ_base = 0.10 m; ℓ0 = 0.10 m (the design bounds' "30 mm ≈ 30 % strain"), A = 0.38 (Wood
1977); b = 0.25° (ROBOTIS e-manual, X-series 430/540 specification: backlash 15 arcmin),
τ_d = 2 mN m (holds a slack drum; a tendon above τ_d/R^A = 0.2 N pulls it onto its flank).

Command line (writes the true build of a design)::

    python -m tentacle_sim.physical_chain build --design D.yaml --seed S --out build.yaml
    emulation-build build --design D.yaml --seed S --out build.yaml     # the same
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

from tentacle_model import DesignError, TendonDesign, solve
from tentacle_model.checks import check_number, number_fits, number_rule
from tentacle_model.paths import DESIGNS, resolve_inputs
from tentacle_model.yamlfile import read_yaml

__all__ = ["NonIdealityError", "Capstan", "JointFriction", "TendonStretch", "NonlinearBand", "Backlash",
           "ProfileLag", "NonIdealities", "sample_build", "ChainState", "PhysicalChain", "main"]


class NonIdealityError(ValueError):
    """A bad non-idealities file or value; the message names the field and the rule."""


# -- configuration ---------------------------------------------------------------------------

_BOUNDS = {">=0": dict(minimum=0), ">0": dict(positive=True)}  # a RULES entry -> check_number's bounds


def _check_value(where: str, value, rule: str, allow_list: bool):
    """A finite number (or, with ``allow_list``, a non-empty list of them) obeying ``rule`` ('>=0' or '>0')."""
    bounds = _BOUNDS[rule]
    if not allow_list:
        return check_number(where, value, error=NonIdealityError, **bounds)
    values = value if isinstance(value, (list, tuple)) else [value]
    if not values or not all(number_fits(v, **bounds) for v in values):
        raise NonIdealityError(f"{where}: must be {number_rule(**bounds)} or a non-empty list of them, got {value!r}")
    return tuple(float(v) for v in value) if isinstance(value, (list, tuple)) else float(value)


@dataclasses.dataclass(frozen=True)
class Capstan:
    """Tendon friction over the pulleys (term (4)). μ: dimensionless; wraps in rad."""

    enabled: bool = True
    friction_coefficient: float = 0.15
    base_wrap: float = math.pi / 2
    joint_wrap: float | tuple = 0.0

    RULES = {"friction_coefficient": (">=0", False), "base_wrap": (">=0", False), "joint_wrap": (">=0", True)}


@dataclasses.dataclass(frozen=True)
class JointFriction:
    """Coulomb friction torque of each joint, N m (term (3)); one value or one per joint."""

    enabled: bool = True
    torque: float | tuple = 2e-3

    RULES = {"torque": (">=0", True)}


@dataclasses.dataclass(frozen=True)
class TendonStretch:
    """Flexion-tendon compliance (term (2)): k_t = axial_stiffness / (base_length + Σ L)."""

    enabled: bool = True
    axial_stiffness: float | tuple = 10000.0  # EA, N; one value or one per tendon
    base_length: float = 0.10                # m, drum to joint 1 inside the base

    RULES = {"axial_stiffness": (">0", True), "base_length": (">0", False)}


@dataclasses.dataclass(frozen=True)
class NonlinearBand:
    """Martin-Roth-Stiehler latex band (term (1)); rest length m, one value or per joint."""

    enabled: bool = True
    rest_length: float | tuple = 0.10
    mrs_exponent: float = 0.38

    RULES = {"rest_length": (">0", True), "mrs_exponent": (">=0", False)}


@dataclasses.dataclass(frozen=True)
class Backlash:
    """Gear play between the servo shaft and the drum, rad (total), and the drum's holding
    friction, N m (term (5))."""

    enabled: bool = True
    angle: float = math.radians(0.25)
    drum_friction: float = 2e-3

    RULES = {"angle": (">=0", False), "drum_friction": (">0", False)}


@dataclasses.dataclass(frozen=True)
class ProfileLag:
    """The emulated servo's profile following (servo.py); off: the chain follows the goals."""

    enabled: bool = True

    RULES = {}


_SECTIONS = {"capstan": Capstan, "joint_friction": JointFriction, "tendon_stretch": TendonStretch,
             "nonlinear_band": NonlinearBand, "backlash": Backlash, "profile_lag": ProfileLag}


@dataclasses.dataclass(frozen=True)
class NonIdealities:
    """Every non-ideality of the physical chain, each with ``enabled`` and its sizes.

    Defaults are the documented estimates (module docstring and
    ``config/emulation/physical_chain.yaml``). Build one with :meth:`from_yaml`,
    :meth:`from_dict`, :meth:`all_off` or the defaults ``NonIdealities()``.
    """

    capstan: Capstan = Capstan()
    joint_friction: JointFriction = JointFriction()
    tendon_stretch: TendonStretch = TendonStretch()
    nonlinear_band: NonlinearBand = NonlinearBand()
    backlash: Backlash = Backlash()
    profile_lag: ProfileLag = ProfileLag()

    @classmethod
    def all_off(cls) -> "NonIdealities":
        """Every non-ideality disabled (the chain is then ``tentacle_model.solve``)."""
        return cls(**{name: kind(enabled=False) for name, kind in _SECTIONS.items()})

    @property
    def any_in_chain(self) -> bool:
        """Whether any non-ideality of the chain itself is on (profile lag is the servo's)."""
        return any(getattr(self, name).enabled for name in _SECTIONS if name != "profile_lag")

    @classmethod
    def from_dict(cls, data, source: str = "non-idealities") -> "NonIdealities":
        """Validate a mapping of sections; an omitted section or field keeps its default."""
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise NonIdealityError(f"{source}: expected a mapping of sections {list(_SECTIONS)}, "
                                   f"got {type(data).__name__}")
        unknown = [k for k in data if k not in _SECTIONS]
        if unknown:
            raise NonIdealityError(f"{source}: unknown section(s) {unknown}; known: {list(_SECTIONS)}")
        sections = {}
        for name, kind in _SECTIONS.items():
            body = data.get(name, {})
            if body is None:
                body = {}
            if not isinstance(body, dict):
                raise NonIdealityError(f"{name}: must be a mapping of fields, got {body!r}")
            fields = [f.name for f in dataclasses.fields(kind)]
            bad = [k for k in body if k not in fields]
            if bad:
                raise NonIdealityError(f"{name}: unknown field(s) {bad}; known: {fields}")
            values = {}
            for key, value in body.items():
                where = f"{name}.{key}"
                if key == "enabled":
                    if not isinstance(value, bool):
                        raise NonIdealityError(f"{where}: must be true or false, got {value!r}")
                    values[key] = value
                else:
                    rule, allow_list = kind.RULES[key]
                    values[key] = _check_value(where, value, rule, allow_list)
            sections[name] = kind(**values)
        return cls(**sections)

    @classmethod
    def from_yaml(cls, path) -> "NonIdealities":
        data = read_yaml(path, "physical_chain", NonIdealityError)  # from_dict checks it is a mapping
        try:
            return cls.from_dict(data, str(path))
        except NonIdealityError as exc:
            raise NonIdealityError(f"{path}: {exc}") from None

    def to_dict(self) -> dict:
        out = {}
        for name in _SECTIONS:
            sec = dataclasses.asdict(getattr(self, name))
            out[name] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in sec.items()}
        return out


def _per(where: str, value, count: int, what: str) -> np.ndarray:
    """One value or ``count`` values as a (count,) array."""
    if isinstance(value, tuple):
        if len(value) != count:
            raise NonIdealityError(f"{where}: expected one value or {count} ({what}), got {len(value)}")
        return np.array(value, dtype=float)
    return np.full(count, float(value))


# -- the true build --------------------------------------------------------------------------

def sample_build(design: TendonDesign, radius_tol: float = 1e-4, length_tol: float = 1e-4,
                 pre_elongation_tol: float = 2e-4, seed: int = 0) -> TendonDesign:
    """A build of ``design``: R^F, R^A, L and l_pre each off by an independent uniform error in
    ±tol (m), l_pre clipped at ≥ 0; the other fields as drawn.

    ``numpy.random.default_rng(seed)`` draws, in this order, R^F (M×N), R^A (M), L (N), l_pre (N),
    so a seed gives the same build on every machine.
    """
    for name, tol in (("radius_tol", radius_tol), ("length_tol", length_tol),
                      ("pre_elongation_tol", pre_elongation_tol)):
        check_number(name, tol, minimum=0, unit="m")
    rng = np.random.default_rng(check_number("seed", seed, int, minimum=0))
    m, n = design.num_winches, design.num_joints

    def err(tol, shape):
        return tol * (2.0 * rng.random(shape) - 1.0)

    rf = design.flexion_radii + err(radius_tol, (m, n))
    ra = design.winch_radii + err(radius_tol, (m,))
    links = design.link_lengths + err(length_tol, (n,))
    pre = np.maximum(design.pre_elongation + err(pre_elongation_tol, (n,)), 0.0)
    try:
        return design.with_changes(flexion_radii=rf, winch_radii=ra, link_lengths=links, pre_elongation=pre)
    except DesignError as exc:
        raise ValueError(f"sample_build: the tolerances make an invalid build: {exc}") from None


# -- the state -------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class ChainState:
    """One quasi-static state of the physical chain (SI units).

    Attributes:
        joint_angles: (N,) θ_J, rad.
        tensions: (M,) flexion tendon tension at the winch T_i0, N.
        winch_torque: (M,) torque the servo holds, N m (towards winding; T_i0 R^A_i without
            backlash, the flank contact torque with it).
        drum_angles: (M,) drum angle after backlash d, rad (= the shaft angle without it).
        shaft_angles: (M,) the servo shaft angles this state is for, rad.
        joint_tensions: (M, N) tension of tendon i on link j (past pulley j), N.
        segment_elongation: (M, N + 1) elongation of each tendon segment (drum to joint 1, then
            one per link), m; negative: slack. (Without capstan friction: the whole tendon's
            R^A d − R^F θ_J in column 0.)
        stretch: (M,) elastic elongation of each tendon, m.
        slack: (M,) R^F θ_J − R^A d + stretch, m (0 when taut).
        saturated: some winch takes in more than the chain gives at its stops.
        converged: the solver's certificate (and the capstan fixed point) held.
        iterations: capstan fixed-point iterations of this step (0: no solve needed).
    """

    joint_angles: np.ndarray
    tensions: np.ndarray
    winch_torque: np.ndarray
    drum_angles: np.ndarray
    shaft_angles: np.ndarray
    joint_tensions: np.ndarray
    segment_elongation: np.ndarray
    stretch: np.ndarray
    slack: np.ndarray
    saturated: bool
    converged: bool
    iterations: int


# -- a small dense interior-point method ------------------------------------------------------

def _ipm(fun, G, h, x0, tol=1e-9, max_iter=60):
    """min f(x) s.t. G x ≤ h, f smooth convex with a diagonal Hessian (``fun(x) -> (g, hdiag)``).

    Mehrotra predictor-corrector on the KKT system (one step length for primal and dual,
    since f is nonlinear), solved through the normal equations. It only has to find the
    active set (:func:`_polish` then solves that exactly), so it stops at ``tol`` (scaled
    units) or when the normal equations' conditioning stops its progress, returning the
    best iterate. Returns (x, z, converged, iterations); z ≥ 0 are the multipliers.
    """
    m, n = G.shape
    x = x0.astype(float).copy()
    s = np.maximum(h - G @ x, 1.0)
    z = np.ones(m)
    Gt = G.T
    best, best_err, stall = None, math.inf, 0
    for it in range(1, max_iter + 1):
        g, hd = fun(x)
        r_d = g + Gt @ z
        r_p = G @ x + s - h
        mu = float(s @ z) / m
        err = max(float(np.abs(r_d).max()), float(np.abs(r_p).max()), mu)
        if not math.isfinite(err):
            break
        if err < best_err:
            best, best_err, stall = (x.copy(), z.copy()), err, 0
        elif best_err < 1e-6:
            stall += 1  # near the end, where the normal equations' round-off takes over
        if err < tol or stall >= 4:
            break
        w = z / s
        K = Gt @ (w[:, None] * G)
        K[np.diag_indices(n)] += hd + 1e-14
        try:
            L = np.linalg.cholesky(K)
        except np.linalg.LinAlgError:
            L = None  # ill-conditioned near the end: fall back to LU

        def newton(r_c):
            rhs = -r_d - Gt @ (w * r_p - r_c / s)
            dx = np.linalg.solve(L.T, np.linalg.solve(L, rhs)) if L is not None else np.linalg.solve(K, rhs)
            dz = w * (G @ dx + r_p) - r_c / s
            ds = -r_p - G @ dx
            return dx, ds, dz

        def max_step(v, dv):
            neg = dv < 0
            return min(1.0, float(np.min(-v[neg] / dv[neg]))) if neg.any() else 1.0

        try:
            dx, ds, dz = newton(s * z)
            a = min(max_step(s, ds), max_step(z, dz))
            mu_aff = float((s + a * ds) @ (z + a * dz)) / m
            sigma = (mu_aff / mu) ** 3 if mu > 0 else 0.0
            dx, ds, dz = newton(s * z + ds * dz - sigma * mu)
        except np.linalg.LinAlgError:
            break
        if not (np.all(np.isfinite(dx)) and np.all(np.isfinite(dz))):
            break
        a = min(1.0, 0.995 * min(max_step(s, ds), max_step(z, dz)))
        x += a * dx
        s += a * ds
        z += a * dz
        np.maximum(s, 1e-30, out=s)
        np.maximum(z, 1e-30, out=z)
    if best is None:
        return x, z, False, it
    return best[0], best[1], best_err < 1e-7, it


# -- the chain -------------------------------------------------------------------------------

class PhysicalChain:
    """The quasi-static, path-dependent physical chain of a true build.

    Args:
        build: the hardware as built (e.g. :func:`sample_build` of the design).
        config: the non-idealities (:class:`NonIdealities`; default: the documented defaults).
        winch_angles: (M,) initial shaft angles, rad (default 0); the chain starts settled
            there from the homed pose (θ_J = 0, tendons just taut), with the friction terms
            off (as if shaken: the least-energy state).

    :meth:`step` advances the state to new shaft angles (M,) rad; the latest state is
    :attr:`state`, with :attr:`joint_angles`, :attr:`tensions` and :attr:`winch_torque`.

    Formulations. Without capstan friction a tendon is one spring (stretch on) or one
    constraint w ≥ 0 (stretch off): with no friction along it, it carries one tension.
    With capstan friction each tendon is N + 1 elastic segments (drum to joint 1 inside the
    base, then one along each link, EA / length each, tension-only) joined at the pulleys,
    where the tendon slips by u_ij (a variable) against the capstan friction: the segment
    elasticity makes the friction at sticking pulleys determinate (in a rigid tendon the
    static friction at several sticking contacts is not). With stretch off the segments are
    quasi-rigid (EA = ``RIGID_AXIAL_STIFFNESS``). Segment j's elongation changes by
    −R^F_ij Δθ_j + u_ij − u_i,j+1 (segment 0: R^A Δd − u_i1), which sums to −Δw, and the
    slip over pulley j of a rigid tendon is ΔS_ij = Σ_{l≥j} R^F_il Δθ_l as above.
    """

    #: most capstan fixed-point iterations a step (then ``converged`` is False)
    MAX_FIXED_POINT = 40
    #: the capstan fixed point stops when no friction bound moves by more than this, N
    #: (relative to the largest tension when that is above 1 N)
    tolerance = 1e-9
    #: Anderson acceleration of that fixed point (plain iteration when False)
    anderson = True
    #: ½ ρ u² on each slip (scaled units), so a slip no tension holds stays put; ≈ 1e-3 N/m
    SLIP_REGULARISATION = 1e-6
    #: N, EA of the segments of an "inextensible" tendon under capstan friction
    RIGID_AXIAL_STIFFNESS = 1e6

    def __init__(self, build: TendonDesign, config: NonIdealities | None = None, winch_angles=None):
        if not isinstance(build, TendonDesign):
            raise TypeError(f"build: expected a TendonDesign, got {type(build).__name__}")
        self.build = build
        self.config = config if config is not None else NonIdealities()
        if not isinstance(self.config, NonIdealities):
            raise TypeError(f"config: expected NonIdealities, got {type(self.config).__name__}")
        m, n = build.num_winches, build.num_joints
        self.m, self.n = m, n
        c = self.config
        self.ideal = not c.any_in_chain
        self.rf = build.flexion_radii
        self.ra = build.winch_radii
        self.re = build.extension_radius
        self.k = build.stiffness
        self.pre = build.pre_elongation
        self.lo, self.hi = build.joint_limits[:, 0], build.joint_limits[:, 1]
        self.capacity = self.rf @ self.hi  # most tendon the chain gives up within its stops, m
        self.mu = c.capstan.friction_coefficient if c.capstan.enabled else 0.0
        self.base_wrap = c.capstan.base_wrap
        self.joint_wrap = _per("capstan.joint_wrap", c.capstan.joint_wrap, n, "one per joint")
        self.tau_f = (_per("joint_friction.torque", c.joint_friction.torque, n, "one per joint")
                      if c.joint_friction.enabled else np.zeros(n))
        stretch_on = c.tendon_stretch.enabled
        base_len = c.tendon_stretch.base_length
        ea = (_per("tendon_stretch.axial_stiffness", c.tendon_stretch.axial_stiffness, m, "one per tendon")
              if stretch_on else np.full(m, self.RIGID_AXIAL_STIFFNESS))
        self.segmented = self.mu > 0
        self.k_seg = ea[:, None] / np.concatenate([[base_len], build.link_lengths])[None, :]  # (M, N+1)
        self.k_t = ea / (base_len + float(build.link_lengths.sum())) if stretch_on else None
        self.stall = not stretch_on  # an inextensible tendon: a winch beyond the stops stalls
        self.backlash = c.backlash.angle if c.backlash.enabled else 0.0
        self.tau_d = c.backlash.drum_friction
        if c.nonlinear_band.enabled:
            self.band_l0 = _per("nonlinear_band.rest_length", c.nonlinear_band.rest_length, n, "one per joint")
            self.band_a = c.nonlinear_band.mrs_exponent
            self._check_band()
        else:
            self.band_l0 = None
            self.band_a = 0.0
        self.e_ref = self.k * self.re ** 2        # J/rad², objective scale
        self.l_ref = float(np.mean(self.ra))      # m, scale of the length variables
        self.solver_failures = 0
        self.last_iterations = 0
        self._active = None  # active rows of the last solve (warm start)
        self._older = None   # the state before the last one (the fixed point's predictor)
        self._last_exact = True
        self.reset(winch_angles)

    # -- physics pieces ----------------------------------------------------------------------

    def band_force(self, elongation) -> np.ndarray:
        """(N,) force of each elastic band at elongation Δl (N,) m, N (tension positive)."""
        return self._band(np.asarray(elongation, dtype=float))[0]

    def _band(self, dl):
        """(F, dF/dΔl) of the bands at elongations dl (N,)."""
        if self.band_l0 is None:
            return self.k * dl, np.full_like(dl, self.k)
        l0, a = self.band_l0, self.band_a
        lam = np.minimum(1.0 + np.maximum(dl, 0.0) / l0, 1e3)  # (the cap: only far-off iterates)
        inv = 1.0 / lam
        ex = np.exp(a * (lam - inv))
        f = self.k * l0 * (inv - inv * inv) * ex
        df = self.k * ex * ((-inv * inv + 2.0 * inv ** 3) + a * (1.0 + inv * inv) * (inv - inv * inv))
        neg = dl < 0
        return np.where(neg, self.k * dl, f), np.where(neg, self.k, df)

    def _check_band(self):
        top = np.maximum(self.re * self.hi + self.pre, 0.0) * 1.05  # largest elongation the stops allow
        grid = np.linspace(0.0, 1.0, 201)[:, None] * top[None, :]
        slopes = np.array([self._band(row)[1] for row in grid])
        if not np.all(slopes > 0):
            j = int(np.argwhere(slopes <= 0)[0][1])
            lam = 1.0 + float(top[j]) / float(self.band_l0[j])
            raise NonIdealityError(
                f"nonlinear_band: the band force must rise with stretch up to the largest stretch the "
                f"build reaches (joint {j + 1}: λ = {lam:.3f}); rest_length {self.band_l0[j]:g} m with "
                f"mrs_exponent {self.band_a:g} does not (raise either)")

    def wraps(self, joint_angles) -> np.ndarray:
        """(M, N) wrap β_ij of tendon i over the arc of joint j, rad (the base guide in j = 1)."""
        beta = self.joint_wrap + np.maximum(np.asarray(joint_angles, dtype=float), 0.0)
        out = np.tile(beta, (self.m, 1))
        out[:, 0] += self.base_wrap
        return out

    # -- state -------------------------------------------------------------------------------

    def reset(self, winch_angles=None) -> ChainState:
        """Start settled at ``winch_angles`` (M,) rad (default 0), from the homed pose."""
        a = self._angles(np.zeros(self.m) if winch_angles is None else winch_angles)
        self._active = None
        self._older = None
        if self.ideal:
            self._state = self._ideal_state(a)
            return self._state
        m, n = self.m, self.n
        homed = ChainState(joint_angles=np.zeros(n), tensions=np.zeros(m), winch_torque=np.zeros(m),
                           drum_angles=np.zeros(m), shaft_angles=np.zeros(m), joint_tensions=np.zeros((m, n)),
                           segment_elongation=np.zeros((m, n + 1)), stretch=np.zeros(m), slack=np.zeros(m),
                           saturated=False, converged=True, iterations=0)
        zero = np.zeros((m, n))
        state, ok = self._solve(a, a.copy(), homed, zero, zero, friction=False)
        if state is None:
            raise RuntimeError("physical chain: could not settle the initial state")
        self._state = dataclasses.replace(state, iterations=1, converged=ok)
        return self._state

    @property
    def state(self) -> ChainState:
        return self._state

    @property
    def joint_angles(self) -> np.ndarray:
        return self._state.joint_angles

    @property
    def tensions(self) -> np.ndarray:
        return self._state.tensions

    @property
    def winch_torque(self) -> np.ndarray:
        return self._state.winch_torque

    @property
    def drum_angles(self) -> np.ndarray:
        return self._state.drum_angles

    def _angles(self, winch_angles) -> np.ndarray:
        a = np.array(winch_angles, dtype=float).reshape(-1)
        if a.shape != (self.m,):
            raise ValueError(f"winch_angles: expected M={self.m} shaft angles, got shape {np.shape(winch_angles)}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"winch_angles: every value must be finite, got {a.tolist()}")
        return a

    def _ideal_state(self, a) -> ChainState:
        eq = solve(self.build, a)
        t = np.asarray(eq.tension, dtype=float)
        slack = np.asarray(eq.slack, dtype=float)
        elong = np.zeros((self.m, self.n + 1))
        elong[:, 0] = -slack
        return ChainState(
            joint_angles=np.asarray(eq.joint_angles, dtype=float), tensions=t, winch_torque=t * self.ra,
            drum_angles=a.copy(), shaft_angles=a.copy(), joint_tensions=np.tile(t[:, None], (1, self.n)),
            segment_elongation=elong, stretch=np.zeros(self.m), slack=slack,
            saturated=bool(eq.saturated), converged=bool(eq.converged), iterations=0)

    def step(self, winch_angles) -> ChainState:
        """Advance to the servo shaft angles θ_A (M,) rad (the drum angles if backlash is off)."""
        a = self._angles(winch_angles)
        prev = self._state
        if np.array_equal(a, prev.shaft_angles):
            self.last_iterations = 0
            return prev  # rate independent: an unchanged command leaves the state as it is
        if self.ideal:
            self._state = self._ideal_state(a)
            return self._state
        if self.backlash > 0:
            play = np.clip(prev.drum_angles, a - self.backlash / 2, a + self.backlash / 2)
        else:
            play = a.copy()
        # The capstan bounds depend on the tensions and wraps of the solution: a fixed point
        # over v = (tensions on the links, joint angles), Anderson-accelerated (depth 3).
        mn = self.m * self.n
        v = np.concatenate([prev.joint_tensions.ravel(), prev.joint_angles])
        older = self._older
        if older is not None and self.segmented:
            # predictor: the last change again, scaled by this step's command change
            last = prev.shaft_angles - older.shaft_angles
            now = a - prev.shaft_angles
            ratio = float(now @ last) / float(last @ last) if float(last @ last) > 0 else 0.0
            if 0.0 < ratio <= 2.0:
                v_old = np.concatenate([older.joint_tensions.ravel(), older.joint_angles])
                v = v + ratio * (v - v_old)
                v[:mn] = np.maximum(v[:mn], 0.0)
        hist_v, hist_f = [], []
        state, ok, it = None, False, 0
        for it in range(1, self.MAX_FIXED_POINT + 1):
            seg, theta_est = v[:mn].reshape(self.m, self.n), v[mn:]
            fplus, fminus = self._capstan_bounds(seg, theta_est)
            new, solved = self._solve(a, play, prev, fplus, fminus, friction=True)
            if new is None:
                break
            state, ok = new, solved
            if not self.segmented:
                break
            fp2, fm2 = self._capstan_bounds(new.joint_tensions, new.joint_angles)
            change = max(np.abs(fp2 - fplus).max(), np.abs(fm2 - fminus).max())
            # an interior-point result (its polish failed) is good to about 1e-6 of the tension
            tol = self.tolerance if self._last_exact else max(self.tolerance, 1e-6)
            if change <= tol * max(1.0, float(np.abs(new.tensions).max(initial=0.0))):
                break
            g = np.concatenate([new.joint_tensions.ravel(), new.joint_angles])
            if it >= 12:
                # a map that flips sign near a just-taut tendon (slope ≈ −1) defeats Anderson:
                # damped iteration takes out such an oscillation
                v = 0.5 * (v + g)
                continue
            hist_v.append(v)
            hist_f.append(g - v)
            v = g
            if self.anderson and len(hist_f) >= 2:  # Anderson: the combination of the last maps whose residual is least
                df = np.array([hist_f[k + 1] - hist_f[k] for k in range(max(0, len(hist_f) - 4), len(hist_f) - 1)]).T
                dv = np.array([hist_v[k + 1] - hist_v[k] for k in range(max(0, len(hist_v) - 4), len(hist_v) - 1)]).T
                gamma = np.linalg.lstsq(df, hist_f[-1], rcond=None)[0]
                cand = g - (dv + df) @ gamma
                if np.all(np.isfinite(cand)):
                    cand[:mn] = np.maximum(cand[:mn], 0.0)
                    v = cand
        else:
            ok = False
        self.last_iterations = it
        if state is None or not _finite(state) or np.any(state.joint_angles > self.hi + 1e-6) \
                or np.any(state.joint_angles < self.lo - 1e-6):
            self.solver_failures += 1
            self._active = None
            # keep the last good pose at the new command (never NaN)
            self._state = dataclasses.replace(prev, shaft_angles=a, converged=False, iterations=it)
            return self._state
        if not ok:
            self.solver_failures += 1
        self._older = prev
        self._state = dataclasses.replace(state, iterations=it, converged=ok)
        return self._state

    def _capstan_bounds(self, seg, theta):
        """Friction force bounds (F⁺, F⁻) (M, N), N, at each pulley from the distal tensions."""
        if not self.segmented:
            z = np.zeros((self.m, self.n))
            return z, z
        mb = self.mu * self.wraps(theta)
        t = np.maximum(seg, 0.0)
        return np.expm1(mb) * t, -np.expm1(-mb) * t

    # -- one convex program ------------------------------------------------------------------

    def _build_problem(self, a, drum_play, prev: ChainState, fplus, fminus, friction: bool) -> "_Problem":
        """The incremental problem from ``prev`` to shaft angles ``a``, scaled: objective ×
        1/(k R^e²), lengths in units of mean R^A, each row divided by its largest coefficient."""
        m, n = self.m, self.n
        sig = 1.0 / self.e_ref
        lref = self.l_ref
        theta_prev, d_prev, eps_prev = prev.joint_angles, prev.drum_angles, prev.segment_elongation
        half = self.backlash / 2
        d_lo, d_hi = a - half, a + half
        saturated = bool(np.any(self.ra * a > self.capacity + 1e-15))
        if self.stall:
            margin = 1e-12
            cap = (self.capacity - margin) / self.ra
            d_lo, d_hi = np.minimum(d_lo, cap), np.minimum(d_hi, cap)
        drum_var = [i for i in range(m) if d_hi[i] - d_lo[i] > 1e-12]
        dplay = np.clip(drum_play, d_lo, d_hi)
        fr = [j for j in range(n) if friction and self.tau_f[j] > 0]
        pulleys = [(i, j) for i in range(m) for j in range(n)
                   if friction and self.segmented and (fplus[i, j] > 0 or fminus[i, j] > 0)]
        P = _Problem()
        P.a, P.saturated, P.sig, P.prev = a, saturated, sig, prev
        P.d_lo, P.d_hi = d_lo, d_hi
        P.fplus, P.fminus = fplus, fminus
        nv = n
        P.d = {i: nv + k for k, i in enumerate(drum_var)}
        nv += len(drum_var)
        if self.segmented:
            P.u = {(i, j): nv + i * n + j for i in range(m) for j in range(n)}
            nv += m * n
            P.e = {(i, s): nv + i * (n + 1) + s for i in range(m) for s in range(n + 1)}
            nv += m * (n + 1)
        else:
            P.u = {}
            P.e = {(i, 0): nv + i for i in range(m)} if self.k_t is not None else {}
            nv += len(P.e)
        P.tf = {j: nv + k for k, j in enumerate(fr)}
        nv += len(fr)
        P.td = {i: nv + k for k, i in enumerate(drum_var)}
        nv += len(drum_var)
        P.tc = {p: nv + k for k, p in enumerate(pulleys)}
        nv += len(pulleys)
        P.nv = nv
        rows, rhs, ids = [], [], []

        def row(coef, b, rid):
            r = np.zeros(nv)
            for k_, v in coef:
                r[k_] += v
            rows.append(r)
            rhs.append(b)
            ids.append(rid)

        def drum_terms(i):
            """(coefficients, constant) of R^A_i d_i."""
            if i in P.d:
                return [(P.d[i], self.ra[i])], 0.0
            return [], self.ra[i] * d_lo[i]

        for j in range(n):
            row(((j, 1.0),), self.hi[j], ("hi", j))
            row(((j, -1.0),), -self.lo[j], ("lo", j))
        if self.segmented:
            for i in range(m):
                # segment 0 (drum to joint 1): R^A (d − d_prev) − u_i1 − e_i0 ≤ −ε_prev
                coef, const = drum_terms(i)
                coef = coef + [(P.u[(i, 0)], -lref), (P.e[(i, 0)], -lref)]
                row(coef, -eps_prev[i, 0] + self.ra[i] * d_prev[i] - const, ("seg", (i, 0)))
                row(((P.e[(i, 0)], -1.0),), 0.0, ("e0", (i, 0)))
                for j in range(n):  # segment j+1, on link j+1
                    coef = [(j, -self.rf[i, j]), (P.u[(i, j)], lref), (P.e[(i, j + 1)], -lref)]
                    if j + 1 < n:
                        coef.append((P.u[(i, j + 1)], -lref))
                    row(coef, -eps_prev[i, j + 1] - self.rf[i, j] * theta_prev[j], ("seg", (i, j + 1)))
                    row(((P.e[(i, j + 1)], -1.0),), 0.0, ("e0", (i, j + 1)))
        else:
            for i in range(m):
                coef, const = drum_terms(i)
                coef = coef + [(j, -self.rf[i, j]) for j in range(n)]
                if P.e:
                    coef.append((P.e[(i, 0)], -lref))
                    row(((P.e[(i, 0)], -1.0),), 0.0, ("e0", (i, 0)))
                row(coef, -const, ("tendon", i))
        for i in drum_var:
            row(((P.d[i], 1.0),), d_hi[i], ("dhi", i))
            row(((P.d[i], -1.0),), -d_lo[i], ("dlo", i))
            # the drum's holding friction τ_d |d − d_play|; a row implied by a flank is left out
            if dplay[i] < d_hi[i] - 1e-12:
                row(((P.d[i], 1.0), (P.td[i], -1.0)), dplay[i], ("td+", i))
            if dplay[i] > d_lo[i] + 1e-12:
                row(((P.d[i], -1.0), (P.td[i], -1.0)), -dplay[i], ("td-", i))
        for j in fr:
            row(((j, 1.0), (P.tf[j], -1.0)), theta_prev[j], ("tf+", j))
            row(((j, -1.0), (P.tf[j], -1.0)), -theta_prev[j], ("tf-", j))
        P.fbar = {}
        for (i, j) in pulleys:
            # epigraph of F⁺ u⁺ + F⁻ u⁻ as F̄ t with t ≥ (F⁺/F̄) u, t ≥ −(F⁻/F̄) u (F̄ their mean):
            # rows of unit size however small the friction (a near-slack tendon)
            fbar = 0.5 * (fplus[i, j] + fminus[i, j])
            P.fbar[(i, j)] = fbar
            t = P.tc[(i, j)]
            u = P.u[(i, j)]
            row(((u, fplus[i, j] / fbar), (t, -1.0)), 0.0, ("cp", (i, j)))
            row(((u, -fminus[i, j] / fbar), (t, -1.0)), 0.0, ("cm", (i, j)))
        G = np.array(rows)
        h = np.array(rhs, dtype=float)
        P.scale = np.abs(G).max(axis=1)
        P.G = G / P.scale[:, None]
        P.h = h / P.scale
        P.ids = ids
        lin = np.zeros(nv)
        for j in fr:
            lin[P.tf[j]] = sig * self.tau_f[j]
        for i in drum_var:
            lin[P.td[i]] = sig * self.tau_d
        for p in pulleys:
            lin[P.tc[p]] = sig * P.fbar[p] * lref
        quad = np.zeros(nv)  # diagonal curvature of the quadratic terms
        if self.segmented:
            for (i, s), v in P.e.items():
                quad[v] = sig * self.k_seg[i, s] * lref ** 2
            for v in P.u.values():
                quad[v] = self.SLIP_REGULARISATION
        elif P.e:
            for (i, _), v in P.e.items():
                quad[v] = sig * self.k_t[i] * lref ** 2
        re, pre = self.re, self.pre

        def fun(x):
            g = lin + quad * x
            hd = quad.copy()
            f, df = self._band(re * x[:n] + pre)
            g[:n] += sig * re * f
            hd[:n] += sig * re * re * df
            return g, hd

        P.fun = fun
        x0 = np.zeros(nv)
        eps = 1e-6 * (self.hi - self.lo)
        x0[:n] = np.clip(theta_prev, self.lo + eps, self.hi - eps)
        for i in drum_var:
            x0[P.d[i]] = dplay[i]
        if self.segmented:
            for (i, s), v in P.e.items():
                x0[v] = max(eps_prev[i, s], 0.0) / lref
        P.x0 = x0
        return P

    def _solve(self, a, drum_play, prev, fplus, fminus, friction: bool):
        """Solve one incremental problem; returns (ChainState or None, converged).

        The previous solution's active set is tried first (one equality-constrained Newton
        solve, kept only with a KKT certificate: feasible, multipliers ≥ 0); otherwise the
        interior-point method finds the active set and the same solve polishes its result.
        """
        P = self._build_problem(a, drum_play, prev, fplus, fminus, friction)
        sol = None
        if self._active is not None:
            mask = np.array([rid in self._active for rid in P.ids])
            # a friction term new to this problem starts as sticking (both of its rows)
            pairs = {}
            for r, (kind, key) in enumerate(P.ids):
                group = _FRICTION_PAIRS.get(kind)
                if group:
                    pairs.setdefault((group, key), []).append(r)
            for rows_ in pairs.values():
                if not mask[rows_].any():
                    mask[rows_] = True
            sol = _polish(P, P.x0, mask)
        if sol is None:
            x, z, ok, _ = _ipm(P.fun, P.G, P.h, P.x0)
            if not (np.all(np.isfinite(x)) and np.all(np.isfinite(z))):
                self._active = None
                return None, False
            classified = z > P.h - P.G @ x
            sol = _polish(P, x, classified)
            if sol is None:  # the interior point as it is (≈ 1e-9 in scaled units)
                self._active = {rid for rid, c in zip(P.ids, classified) if c}
                self._last_exact = False
                return self._extract(P, x, z), ok
        x, z, ok = sol
        self._active = {rid for rid, zr in zip(P.ids, z) if zr > 0}
        self._last_exact = True
        return self._extract(P, x, z), ok

    def _extract(self, P: "_Problem", x, z) -> ChainState:
        m, n = self.m, self.n
        lref = self.l_ref
        z = z / P.scale / P.sig  # multipliers of the rows as written, SI (N for length rows, N m for angles)
        theta = x[:n].copy()
        zr = {rid: zv for rid, zv in zip(P.ids, z)}
        drum = np.array([x[P.d[i]] if i in P.d else P.d_lo[i] for i in range(m)])
        prev = P.prev
        if self.segmented:
            e = np.array([[x[P.e[(i, s)]] for s in range(n + 1)] for i in range(m)]) * lref
            e = np.maximum(e, 0.0)
            seg = self.k_seg * e  # tension of each segment (= its row's multiplier)
            u = np.array([[x[P.u[(i, j)]] for j in range(n)] for i in range(m)]) * lref
            dth = theta - prev.joint_angles
            eps = prev.segment_elongation.copy()
            eps[:, 0] += self.ra * (drum - prev.drum_angles) - u[:, 0]
            u_next = np.concatenate([u[:, 1:], np.zeros((m, 1))], axis=1)
            eps[:, 1:] += -self.rf * dth[None, :] + u - u_next
            tension = seg[:, 0]
            joint_tensions = seg[:, 1:]
            stretch = e.sum(axis=1)
            slack = np.maximum(e - eps, 0.0).sum(axis=1)
        else:
            if self.k_t is not None:
                stretch = np.maximum(np.array([x[P.e[(i, 0)]] for i in range(m)]) * lref, 0.0)
                tension = self.k_t * stretch  # equal to the multiplier, without its round-off
            else:
                stretch = np.zeros(m)
                tension = np.maximum(np.array([zr[("tendon", i)] for i in range(m)]), 0.0)
            joint_tensions = np.tile(tension[:, None], (1, n))
            slack = np.maximum(self.rf @ theta - self.ra * drum + stretch, 0.0)
            eps = np.zeros((m, n + 1))
            eps[:, 0] = self.ra * drum - self.rf @ theta
        winch_torque = np.empty(m)
        for i in range(m):
            if i not in P.d or zr.get(("dlo", i), 0.0) > 0:
                winch_torque[i] = tension[i] * self.ra[i]  # the unwinding flank carries the pull
            else:
                winch_torque[i] = -zr.get(("dhi", i), 0.0)  # in the play (0) or pushed down
        return ChainState(joint_angles=theta, tensions=tension, winch_torque=winch_torque, drum_angles=drum,
                          shaft_angles=P.a.copy(), joint_tensions=joint_tensions, segment_elongation=eps,
                          stretch=stretch, slack=slack, saturated=P.saturated, converged=True, iterations=1)


_FRICTION_PAIRS = {"tf+": "tf", "tf-": "tf", "td+": "td", "td-": "td", "cp": "c", "cm": "c"}


class _Problem:
    """One scaled incremental problem: min fun(x) s.t. G x ≤ h (rows named by ``ids``)."""


def _polish(P: _Problem, x, active, tol=1e-11, rounds=8):
    """Solve min f s.t. G_A x = h_A (A = ``active``) by Newton on its KKT system, then correct A
    (drop the row with the most negative multiplier, or add the most violated row) up to
    ``rounds`` times. Returns (x, z, True) for a KKT point of the full problem (feasible,
    z ≥ 0, stationary), else None."""
    G, h = P.G, P.h
    active = np.array(active, dtype=bool)
    for _ in range(rounds):
        res = _newton_kkt(P, x, active)
        if res is None:
            return None
        xa, zA = res
        viol = G @ xa - h
        idx = np.flatnonzero(active)
        if zA.size and zA.min() < -tol:
            active = active.copy()
            active[idx[int(np.argmin(zA))]] = False
            continue
        if viol.max() > tol:
            active = active.copy()
            active[int(np.argmax(viol))] = True
            continue
        z = np.zeros(G.shape[0])
        z[idx] = zA
        return xa, np.maximum(z, 0.0), True
    return None


def _newton_kkt(P: _Problem, x, active, max_newton=10):
    """(x, z_A) solving min f s.t. G_A x = h_A by Newton, or None (not a stationary point)."""
    G, h = P.G, P.h
    GA, hA = G[active], h[active]
    n, k = P.nv, GA.shape[0]
    x = x.copy()
    K = np.zeros((n + k, n + k))
    K[:n, n:] = GA.T
    K[n:, :n] = GA
    zA = np.zeros(k)
    for _ in range(max_newton):
        g, hd = P.fun(x)
        K[np.diag_indices(n)] = hd
        rhs = np.concatenate([-g, hA - GA @ x])
        try:
            sol = np.linalg.solve(K, rhs)
            if not (np.all(np.isfinite(sol)) and np.abs(K @ sol - rhs).max() <= 1e-10 * (1.0 + np.abs(rhs).max())):
                raise np.linalg.LinAlgError
        except np.linalg.LinAlgError:
            # dependent active rows (a degenerate contact): x is still determined, the
            # multipliers are not; take the least-norm ones (the caller checks their signs)
            sol = np.linalg.lstsq(K, rhs, rcond=1e-13)[0]
        if not np.all(np.isfinite(sol)):
            return None
        dx, zA = sol[:n], sol[n:]
        x += dx
        if np.abs(dx).max() <= 1e-13 * max(1.0, np.abs(x).max()):
            break
    g, _ = P.fun(x)
    if np.abs(g + GA.T @ zA).max() > 1e-9 or np.abs(GA @ x - hA).max(initial=0.0) > 1e-11:
        return None  # not stationary (an inconsistent active set, or Newton did not settle)
    return x, zA


def _finite(state: ChainState) -> bool:
    return all(np.all(np.isfinite(getattr(state, f))) for f in
               ("joint_angles", "tensions", "winch_torque", "drum_angles", "joint_tensions"))


# -- command line ----------------------------------------------------------------------------

def write_build(design_path, seed: int, out, radius_tol=1e-4, length_tol=1e-4,
                pre_elongation_tol=2e-4) -> TendonDesign:
    """Sample the build of the design file ``design_path`` and write it to ``out`` (YAML, with meta)."""
    design = TendonDesign.from_yaml(design_path)
    build = sample_build(design, radius_tol, length_tol, pre_elongation_tol, seed)
    build.to_yaml(out, meta={
        "name": f"{Path(design_path).stem}_build_seed{seed}",
        "source": "tentacle_sim.physical_chain.sample_build: every R^F, R^A, L and l_pre off by a "
                  "uniform error in +-tol (numpy default_rng(seed)), l_pre clipped at >= 0",
        "source_design": str(design_path),
        "source_design_digest": design.digest(),
        "seed": int(seed),
        "radius_tol": float(radius_tol),
        "length_tol": float(length_tol),
        "pre_elongation_tol": float(pre_elongation_tol),
        "build_digest": build.digest(),
    })
    return build


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="emulation-build", description=(
        "Tools of the emulated rig's physical chain. 'build' writes a true build of a design "
        "(fabrication errors, seeded) for bus_emulator's build_file and render_publisher's design_file."))
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="write a seeded build of a design")
    b.add_argument("--design", required=True, help="design YAML")
    b.add_argument("--seed", type=int, required=True, help="integer >= 0")
    b.add_argument("--out", required=True, help="build YAML to write (overwritten)")
    b.add_argument("--radius-tol", type=float, default=1e-4, help="m, on every R^F and R^A (default 1e-4)")
    b.add_argument("--length-tol", type=float, default=1e-4, help="m, on every L (default 1e-4)")
    b.add_argument("--pre-elongation-tol", type=float, default=2e-4, help="m, on every l_pre (default 2e-4)")
    args = parser.parse_args(argv)
    try:
        resolve_inputs(vars(args), {"design": DESIGNS}, "--{}")  # a shipped design from any directory
        build = write_build(args.design, args.seed, args.out, args.radius_tol, args.length_tol,
                            args.pre_elongation_tol)
    except (OSError, ValueError) as exc:
        print(f"emulation-build: {exc}", file=sys.stderr)
        return 1
    print(f"emulation-build: wrote {args.out} (build of {args.design}, seed {args.seed}, digest {build.digest()[:12]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())

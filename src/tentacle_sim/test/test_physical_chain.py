"""The emulated rig's physical chain (tentacle_sim.physical_chain): each non-ideality against
a hand-derived case, the hysteresis loop, the ideal limit, the true build and the config file."""
import dataclasses
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from tentacle_sim.physical_chain import (Backlash, Capstan, JointFriction, NonIdealities, NonIdealityError,
                                            NonlinearBand, PhysicalChain, TendonStretch, main, sample_build)
from tentacle_sim.tendon_load import ChainLoad
from tentacle_model import TendonDesign, solve

REPO = Path(__file__).resolve().parents[3]
PAPER = TendonDesign.from_yaml(REPO / "config/designs/paper_initial.yaml")
CHAIN_YAML = REPO / "config/emulation/physical_chain.yaml"
K, RE = 300.0, 0.015  # the hand cases' band stiffness (N/m) and extension radius (m)
OFF = NonIdealities.all_off()


def chain(n=1, rf=(0.01,), pre=None, ra=0.01):
    """A hand-case design: N joints, one winch."""
    return TendonDesign(flexion_radii=[list(rf)], winch_radii=[ra], extension_radius=RE,
                        pre_elongation=pre or [0.0] * n, link_lengths=[0.12] * n, stiffness=K,
                        joint_limits=[[-math.pi / 2, math.pi / 2]] * n, winch_limits=[[-2 * math.pi, 2 * math.pi]])


def only(**sections) -> NonIdealities:
    return dataclasses.replace(OFF, **sections)


def sweep(pc, *targets, steps=50):
    """Move winch 1 (of one) through ``targets`` in small steps; the states along the way."""
    out, cur = [], float(pc.state.shaft_angles[0])
    for target in targets:
        for a in np.linspace(cur, target, steps + 1)[1:]:
            out.append(pc.step([a]))
        cur = target
    return out


# -- the true build -------------------------------------------------------------------------

def test_sample_build_is_seeded_within_tolerance_and_keeps_the_rest():
    a, b = sample_build(PAPER, seed=3), sample_build(PAPER, seed=3)
    assert a == b and a != sample_build(PAPER, seed=4) and a != PAPER
    for seed in range(20):
        build = sample_build(PAPER, seed=seed)
        for field, tol in (("flexion_radii", 1e-4), ("winch_radii", 1e-4), ("link_lengths", 1e-4)):
            err = getattr(build, field) - getattr(PAPER, field)
            assert np.all(np.abs(err) <= tol) and np.any(err != 0), field
        pre = build.pre_elongation
        assert np.all(pre >= 0) and np.all(pre <= 2e-4)  # the drawing's l_pre is 0: errors clipped
        for field in ("extension_radius", "stiffness", "joint_limits", "winch_limits"):
            assert np.array_equal(getattr(build, field), getattr(PAPER, field)), field
    clipped = sum(int(np.sum(sample_build(PAPER, seed=s).pre_elongation == 0)) for s in range(20))
    assert 15 < clipped < 45  # about half of the 60 draws fall below 0
    wide = sample_build(PAPER, radius_tol=1e-3, length_tol=0, pre_elongation_tol=0, seed=1)
    assert np.array_equal(wide.link_lengths, PAPER.link_lengths) and np.abs(wide.winch_radii - 0.01).max() > 1e-4
    with pytest.raises(ValueError, match="radius_tol"):
        sample_build(PAPER, radius_tol=-1)
    with pytest.raises(ValueError, match="seed"):
        sample_build(PAPER, seed=-1)


def test_build_command_writes_the_build_with_its_provenance(tmp_path, capsys):
    out = tmp_path / "b.yaml"
    assert main(["build", "--design", str(REPO / "config/designs/paper_initial.yaml"), "--seed", "5",
                 "--out", str(out)]) == 0
    assert TendonDesign.from_yaml(out) == sample_build(PAPER, seed=5)
    meta = yaml.safe_load(out.read_text())["meta"]
    assert meta["seed"] == 5 and meta["source_design_digest"] == PAPER.digest()
    assert (meta["radius_tol"], meta["length_tol"], meta["pre_elongation_tol"]) == (1e-4, 1e-4, 2e-4)
    assert meta["build_digest"] == sample_build(PAPER, seed=5).digest()
    assert "wrote" in capsys.readouterr().out
    assert main(["build", "--design", str(tmp_path / "missing.yaml"), "--seed", "1", "--out", str(out)]) == 1
    # the module form, as the experiment command runs it
    out2 = tmp_path / "b2.yaml"
    run = subprocess.run([sys.executable, "-m", "tentacle_sim.physical_chain", "build", "--design",
                          str(REPO / "config/designs/paper_initial.yaml"), "--seed", "5", "--out", str(out2),
                          "--radius-tol", "2e-4"], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert TendonDesign.from_yaml(out2) == sample_build(PAPER, radius_tol=2e-4, seed=5)


# -- the configuration ----------------------------------------------------------------------

def test_the_config_file_holds_the_documented_defaults_and_all_off_disables_everything():
    assert NonIdealities.from_yaml(CHAIN_YAML) == NonIdealities()
    off = NonIdealities.all_off()
    assert not off.any_in_chain and not off.profile_lag.enabled
    assert all(not getattr(off, f.name).enabled for f in dataclasses.fields(off))
    assert NonIdealities.from_dict({"capstan": {"enabled": False}}).capstan == Capstan(enabled=False)
    assert NonIdealities.from_dict({"joint_friction": {"torque": [0.001, 0.002, 0.003]}}).joint_friction.torque == \
        (0.001, 0.002, 0.003)


@pytest.mark.parametrize("data, message", [
    ({"capstan": {"friction_coefficient": -0.1}},
     "capstan.friction_coefficient: must be a finite number >= 0, got -0.1"),
    ({"capstan": {"friction_coefficient": "high"}},
     "capstan.friction_coefficient: must be a finite number >= 0, got 'high'"),
    ({"capstan": {"base_wrap": [1.0]}}, r"capstan.base_wrap: must be a finite number >= 0, got \[1.0\]"),
    ({"joint_friction": {"torque": [0.1, float("nan")]}},
     r"joint_friction.torque: must be a finite number >= 0 or a non-empty list of them, got \[0.1, nan\]"),
    ({"joint_friction": {"torque": []}},
     r"joint_friction.torque: must be a finite number >= 0 or a non-empty list of them, got \[\]"),
    ({"tendon_stretch": {"axial_stiffness": 0}},
     "tendon_stretch.axial_stiffness: must be a finite number > 0 or a non-empty list of them, got 0"),
    ({"nonlinear_band": {"rest_length": -1}},
     "nonlinear_band.rest_length: must be a finite number > 0 or a non-empty list of them, got -1"),
    ({"backlash": {"drum_friction": 0.0}}, "backlash.drum_friction: must be a finite number > 0, got 0.0"),
    ({"backlash": {"enabled": "yes"}}, "backlash.enabled: must be true or false"),
    ({"backlash": {"angel": 0.01}}, "backlash: unknown field"),
    ({"gravity": {}}, "unknown section"),
    ({"capstan": 3}, "capstan: must be a mapping"),
    ([1, 2], "expected a mapping"),
])
def test_every_field_is_validated(data, message):
    with pytest.raises(NonIdealityError, match=message.replace("(", r"\(")):
        NonIdealities.from_dict(data)


def test_bad_files_and_per_joint_lengths_are_named(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("capstan: {friction_coefficient: -1}\n")
    with pytest.raises(NonIdealityError, match=r"bad.yaml: capstan.friction_coefficient"):
        NonIdealities.from_yaml(bad)
    with pytest.raises(NonIdealityError, match="cannot read"):
        NonIdealities.from_yaml(tmp_path / "none.yaml")
    with pytest.raises(NonIdealityError, match=r"joint_friction.torque: expected one value or 3"):
        PhysicalChain(PAPER, only(joint_friction=JointFriction(True, (0.001, 0.002))))
    with pytest.raises(NonIdealityError, match="nonlinear_band: the band force must rise"):
        PhysicalChain(PAPER, only(nonlinear_band=NonlinearBand(True, 0.01, 0.0)))  # peaks at λ = 2
    pc = PhysicalChain(PAPER, NonIdealities())
    with pytest.raises(ValueError, match="winch_angles: expected M=2"):
        pc.step([1.0])
    with pytest.raises(ValueError, match="winch_angles: every value must be finite"):
        pc.step([1.0, float("inf")])


# -- the ideal limit -------------------------------------------------------------------------

def test_all_off_is_tentacle_model_solve_exactly():
    rng = np.random.default_rng(0)
    for seed in range(3):
        build = sample_build(PAPER, seed=seed)
        pc = PhysicalChain(build, OFF)
        for _ in range(30):
            a = rng.uniform(-2.0, 2 * math.pi, 2)  # includes saturating commands
            state, eq = pc.step(a), solve(build, a)
            assert np.array_equal(state.joint_angles, eq.joint_angles)
            assert np.array_equal(state.tensions, eq.tension) and state.saturated == bool(eq.saturated)
            assert np.array_equal(state.winch_torque, eq.tension * build.winch_radii)


def test_the_general_solver_with_zero_sized_non_idealities_is_the_model():
    # switched on but sized 0: the interior-point / active-set path, not solve()
    cfg = only(capstan=Capstan(True, 0.0), joint_friction=JointFriction(True, 0.0), backlash=Backlash(True, 0.0))
    rng = np.random.default_rng(1)
    build = sample_build(PAPER, seed=1)
    pc = PhysicalChain(build, cfg)
    assert not pc.ideal
    cap = (build.flexion_radii @ build.joint_limits[:, 1]) / build.winch_radii
    for _ in range(40):
        a = rng.uniform(-1.0, 0.98, 2) * cap
        state, eq = pc.step(a), solve(build, a)
        assert np.abs(state.joint_angles - eq.joint_angles).max() < 1e-9
        assert np.abs(state.tensions - eq.tension).max() < 1e-7 and state.converged


# -- each non-ideality against a hand-derived case --------------------------------------------

def test_coulomb_joint_friction_dead_band():
    """Two joints on one tendon (R^F = 10 mm both, R^A = 10 mm), friction τ_f at joint 1 only.

    Balance: k R^e² θ_1 + σ τ_f = R^F T = k R^e² θ_2, with θ_1 + θ_2 = θ_A (R^A = R^F). While
    winding (σ = +1) θ_2 − θ_1 = δ = τ_f / (k R^e²); while unwinding (σ = −1) θ_1 − θ_2 = δ; at
    the reversal joint 1 holds until the tendon has given up 2δ of winch angle.
    """
    tau = 0.004
    delta = tau / (K * RE ** 2)
    pc = PhysicalChain(chain(2, rf=(0.01, 0.01)), only(joint_friction=JointFriction(True, (tau, 0.0))))
    path = sweep(pc, 1.0)
    np.testing.assert_allclose(path[-1].joint_angles, [(1 - delta) / 2, (1 + delta) / 2], atol=1e-9)
    first = [s for s in path if s.shaft_angles[0] <= delta]
    assert all(abs(s.joint_angles[0]) < 1e-9 for s in first)  # joint 1 sticks until δ is reached
    back = sweep(pc, 1.0 - 2 * delta + 1e-9, steps=20)
    assert all(abs(s.joint_angles[0] - (1 - delta) / 2) < 1e-9 for s in back)  # the dead band: 2δ
    np.testing.assert_allclose(sweep(pc, 0.5)[-1].joint_angles, [(0.5 + delta) / 2, (0.5 - delta) / 2], atol=1e-9)

    # one joint: the band brings it back only to δ above rest; the tension jumps by 2τ_f/R^F
    pc = PhysicalChain(chain(1, pre=[0.005]), only(joint_friction=JointFriction(True, tau)))
    up = sweep(pc, 1.0)[-1]
    down = sweep(pc, 1.0 - 1e-6, steps=1)[-1]

    def band(s):
        return K * RE * (RE * s.joint_angles[0] + 0.005)  # band torque, N m

    assert up.tensions[0] == pytest.approx((band(up) + tau) / 0.01, rel=1e-10)
    assert down.tensions[0] == pytest.approx((band(down) - tau) / 0.01, rel=1e-10)
    rest = sweep(pc, -0.5)[-1]
    assert rest.tensions[0] == 0 and rest.joint_angles[0] == pytest.approx(delta - 0.005 / RE, abs=1e-9)


def test_tendon_stretch_adds_t_over_kt_to_the_tendon():
    """One joint: T = k_t (R^A θ_A − R^F θ) and R^F T = k R^e² θ give
    θ = k_t R^A R^F θ_A / (k R^e² + k_t R^F²); beyond the stops the tendon stretches."""
    ea, base = 3000.0, 0.1
    kt = ea / (base + 0.12)
    pc = PhysicalChain(chain(1), only(tendon_stretch=TendonStretch(True, ea, base)))
    s = pc.step([1.0])
    theta = kt * 0.01 * 0.01 * 1.0 / (K * RE ** 2 + kt * 0.01 ** 2)
    assert s.joint_angles[0] == pytest.approx(theta, abs=1e-10)
    assert s.stretch[0] == pytest.approx(s.tensions[0] / kt, rel=1e-9)
    assert 0.01 * 1.0 - 0.01 * s.joint_angles[0] == pytest.approx(s.tensions[0] / kt, rel=1e-8)
    s = pc.step([2 * math.pi])  # wound far past the stops: no crash, the stretch takes it
    assert s.saturated and s.joint_angles[0] == pytest.approx(math.pi / 2, abs=1e-9)
    assert s.tensions[0] == pytest.approx(kt * (0.01 * 2 * math.pi - 0.01 * math.pi / 2), rel=1e-9)


def test_nonlinear_band_torque_at_a_known_angle():
    """One joint, inextensible tendon: θ = R^A θ_A / R^F; the tendon holds the band torque
    R^e F(λ), F = k ℓ0 (1/λ − 1/λ²) e^{A(λ − 1/λ)}, λ = 1 + (R^e θ + l_pre)/ℓ0."""
    pc = PhysicalChain(chain(1, pre=[0.005]), only(nonlinear_band=NonlinearBand(True, 0.1, 0.38)))
    s = pc.step([0.8])
    lam = 1 + (RE * 0.8 + 0.005) / 0.1  # 1.17
    force = K * 0.1 * (1 / lam - 1 / lam ** 2) * math.exp(0.38 * (lam - 1 / lam))
    assert s.joint_angles[0] == pytest.approx(0.8, abs=1e-12)
    assert s.tensions[0] == pytest.approx(RE * force / 0.01, rel=1e-10)
    assert force == pytest.approx(4.19984, abs=1e-5)  # 18 % below the linear k Δl = 5.1 N
    small = pc.band_force(np.array([1e-7]))[0]
    assert small == pytest.approx(K * 1e-7, rel=1e-5)  # its small-strain stiffness is the design's k


@pytest.mark.parametrize("stretch", [False, True])
def test_capstan_single_wrap_gives_the_exponential_ratio(stretch):
    """One joint: the tendon on the link holds the band, T_1 = k R^e (R^e θ + l_pre) / R^F; the winch
    pulls T_0 = e^{+μβ} T_1 while winding and e^{−μβ} T_1 while unwinding, β = β_base + β_joint + θ."""
    mu, b_base, b_joint = 0.15, math.pi / 2, 0.2
    cfg = only(capstan=Capstan(True, mu, b_base, b_joint), tendon_stretch=TendonStretch(stretch, 3000.0, 0.1))
    pc = PhysicalChain(chain(1, pre=[0.005]), cfg)
    for direction, target in ((+1, 1.0), (-1, 0.5)):
        s = sweep(pc, target)[-1]
        theta = s.joint_angles[0]
        link = K * RE * (RE * theta + 0.005) / 0.01
        assert s.joint_tensions[0, 0] == pytest.approx(link, rel=1e-9)
        beta = b_base + b_joint + theta
        assert s.tensions[0] / s.joint_tensions[0, 0] == pytest.approx(math.exp(direction * mu * beta), rel=1e-7)

    # two joints: the second sees the first's tension attenuated by its own wrap (β_2 = θ_2 here)
    pc = PhysicalChain(chain(2, rf=(0.01, 0.01), pre=[0.005, 0.005]), only(capstan=Capstan(True, mu, b_base, 0.0)))
    s = sweep(pc, 1.0)[-1]
    t1, t2 = s.joint_tensions[0]
    assert t2 / t1 == pytest.approx(math.exp(-mu * s.joint_angles[1]), rel=1e-7)
    assert t1 == pytest.approx(K * RE * (RE * s.joint_angles[0] + 0.005) / 0.01, rel=1e-7)
    assert s.joint_angles[0] > s.joint_angles[1]  # the proximal joint gets more of the pull


def test_backlash_reversal_dead_band_and_the_loaded_flank():
    b = 0.01  # rad, large for the test
    cfg = only(backlash=Backlash(True, b, 2e-3))
    # slack tendon (winch unwound below the just-taut point): a play operator
    pc = PhysicalChain(chain(1), cfg, winch_angles=[-0.5])
    assert pc.drum_angles[0] == -0.5
    up = sweep(pc, -0.3)
    assert up[-1].drum_angles[0] == pytest.approx(-0.3 - b / 2, abs=1e-12)
    hold = sweep(pc, -0.3 - 0.99 * b, steps=20)
    assert all(s.drum_angles[0] == pytest.approx(-0.3 - b / 2, abs=1e-12) for s in hold)  # dead band = b
    assert sweep(pc, -0.4)[-1].drum_angles[0] == pytest.approx(-0.4 + b / 2, abs=1e-12)
    # taut tendon: it pulls the drum onto the unwinding flank both ways; no dead band under load
    pc = PhysicalChain(chain(1, pre=[0.005]), cfg, winch_angles=[0.5])
    for target in (1.0, 0.6):
        s = sweep(pc, target)[-1]
        assert s.drum_angles[0] == pytest.approx(target - b / 2, abs=1e-12)
        assert s.joint_angles[0] == pytest.approx(target - b / 2, abs=1e-9)  # R^A = R^F
        assert s.winch_torque[0] == pytest.approx(s.tensions[0] * 0.01, rel=1e-12)


# -- the whole chain -------------------------------------------------------------------------

def test_hysteresis_loop_of_the_paper_design():
    """Winch 1 swept 0 → 2 rad → 0, three times, with every default non-ideality: the winding
    torque lies above the unwinding one (the loop has positive area, the energy friction takes),
    the distal joint lags while winding (the capstan gives it less of the pull) and leads while
    unwinding, and from the second cycle on the loop closes (repeats to round-off)."""
    pc = PhysicalChain(sample_build(PAPER, seed=0), NonIdealities())
    grid = np.linspace(0.0, 2.0, 101)
    cycles = []
    for _ in range(3):
        up = [pc.step([a, 0.0]) for a in grid[1:]]
        down = [pc.step([a, 0.0]) for a in grid[::-1][1:]]
        cycles.append((up, down[::-1]))  # down reordered: down[k] is at grid[k]
    for up, down in cycles[1:]:
        tu = np.array([0.0] + [s.winch_torque[0] for s in up])
        td = np.array([s.winch_torque[0] for s in down] + [up[-1].winch_torque[0]])
        inner = slice(1, -1)
        assert np.all(tu[inner] > td[inner])
        area = np.trapezoid(tu - td, grid)  # ∮ τ dθ_A, J
        assert area > 0.01
        th3_up = np.array([s.joint_angles[2] for s in up[:-1]])
        th3_down = np.array([s.joint_angles[2] for s in down[1:]])
        assert np.all(th3_up < th3_down)
        assert all(s.converged for s in up + down)
    second = np.array([s.joint_angles for s in cycles[1][0] + cycles[1][1]])
    third = np.array([s.joint_angles for s in cycles[2][0] + cycles[2][1]])
    assert np.abs(second - third).max() < 1e-9
    first = np.array([s.joint_angles for s in cycles[0][0] + cycles[0][1]])
    assert np.abs(first - second).max() > 1e-3  # the first starts from the settled, shaken pose


def test_rate_independent_and_still_when_the_winch_is_still():
    build = sample_build(PAPER, seed=2)
    ends = []
    for steps in (10, 40, 160):
        pc = PhysicalChain(build, NonIdealities())
        for a in np.linspace(0, 1.0, steps + 1)[1:]:
            pc.step([a, 0.4 * a])
        ends.append(pc.joint_angles.copy())
    assert np.abs(ends[0] - ends[2]).max() < 1e-6 and np.abs(ends[1] - ends[2]).max() < 1e-6
    state = pc.state
    assert pc.step([1.0, 0.4]) is state  # an unchanged command leaves the state exactly as it was


@pytest.mark.parametrize("stretch", [True, False])
def test_saturation_stalls_or_stretches_but_never_fails(stretch):
    cfg = dataclasses.replace(NonIdealities(), tendon_stretch=TendonStretch(stretch))
    pc = PhysicalChain(sample_build(PAPER, seed=3), cfg)
    for a in np.concatenate([np.linspace(0, 2 * math.pi, 40), np.linspace(2 * math.pi, -2 * math.pi, 40)]):
        s = pc.step([a, 0.8 * a])
        assert all(np.all(np.isfinite(getattr(s, f))) for f in ("joint_angles", "tensions", "winch_torque"))
        assert np.all(s.joint_angles <= math.pi / 2 + 1e-9)
        if a == 2 * math.pi:  # at the stops, but for the (quasi-rigid, EA 1e6 N) tendon's stretch
            assert s.saturated and np.abs(s.joint_angles - math.pi / 2).max() < (1e-9 if stretch else 5e-3)
    assert pc.solver_failures <= 3


def test_chain_load_currents_follow_the_winch_torque():
    pc = PhysicalChain(PAPER, NonIdealities())
    load = ChainLoad(PAPER, [1, 2], [100, 200], [1, -1], chain=pc)
    assert load.currents({}) == {1: 0.0, 2: 0.0}
    ticks = {1: 100 + 0.5 * 4096 / (2 * math.pi), 2: 200 - 0.2 * 4096 / (2 * math.pi)}
    np.testing.assert_allclose(load.winch_angles(ticks), [0.5, 0.2])
    state = load.update(ticks)
    np.testing.assert_allclose(state.shaft_angles, [0.5, 0.2])
    cur = load.currents({1: 0, 2: 0})  # the table of the last update, whatever the positions
    assert cur[1] == pytest.approx(state.winch_torque[0] / load.torque_constant)
    assert cur[2] == pytest.approx(-state.winch_torque[1] / load.torque_constant)
    assert cur[1] > 0


def test_step_time_at_rig_speed():
    """Median time of a step at rig speed (3 rad/s profile sampled at 100 Hz: 0.03 rad a step)."""
    pc = PhysicalChain(sample_build(PAPER, seed=0), NonIdealities())
    times = []
    t = np.arange(300) * 0.01
    for k, (a1, a2) in enumerate(zip(1.0 - np.cos(3.0 * t / 1.0), 0.6 * np.sin(1.5 * t) ** 2)):
        t0 = time.perf_counter()
        pc.step([a1, a2])
        times.append(time.perf_counter() - t0)
    median = float(np.median(times))
    print(f"PhysicalChain.step median {1e3 * median:.2f} ms, p95 {1e3 * np.percentile(times, 95):.2f} ms, "
          f"solver failures {pc.solver_failures}")
    assert median < 0.02 and pc.solver_failures == 0

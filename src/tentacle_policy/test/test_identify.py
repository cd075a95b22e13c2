"""Identification of a build (tentacle_policy.identify) and the excitation sequence, without ROS.

Data come from the exact model of a known perturbed build (recovery must hit the truth) and
from the emulated rig's physical chain with its hysteresis (the fit must degrade gracefully
and say why). The CLI on a recorded bag is tested in tentacle_bringup's test_identify_run.py,
on bags it must refuse in test_identify_refuses.py.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from tentacle_model import TendonDesign, end_effector, solve
from tentacle_policy.excitation import excitation_id, excitation_plan, saturation_angles
from tentacle_policy.identify import (GROUPS, IdentifyError, Samples, bootstrap, fit, hysteresis_floor,
                                      identifiability, refusals, values_of)
from tentacle_policy.runtime import Episode, StepTiming

REPO = Path(__file__).resolve().parents[3]
DESIGN = TendonDesign.from_yaml(REPO / "config" / "designs" / "e2_stage1_rig.yaml")
OFFSETS = np.array([0.01, -0.005, 0.003])  # rad: camera tags glued a little turned


def _build(seed: int = 3) -> TendonDesign:
    """A build off the drawing by the rig's tolerances (±0.1 mm radii and lengths, l_pre 0..0.2 mm)."""
    rng = np.random.default_rng(seed)
    d = DESIGN
    return d.with_changes(flexion_radii=d.flexion_radii + 1e-4 * rng.uniform(-1, 1, d.flexion_radii.shape),
                          link_lengths=d.link_lengths + 1e-4 * rng.uniform(-1, 1, 3),
                          pre_elongation=2e-4 * rng.uniform(0, 1, 3))


def _samples(joint_angles, plan, episode, rng, lengths, joint_noise=0.002, tip_noise=3e-4, offsets=OFFSETS):
    prev = np.vstack([np.zeros(plan.shape[1]), plan[:-1]])
    tip = end_effector(joint_angles, lengths)
    return Samples(plan.copy(), joint_angles + offsets + joint_noise * rng.standard_normal(joint_angles.shape),
                   tip + tip_noise * rng.standard_normal(tip.shape), np.full(len(plan), episode),
                   (plan - prev).sum(1) > 0, plan.copy())


def _model_samples(build, episodes=2, **kw):
    plan = excitation_plan(DESIGN)
    theta = solve(build, plan).joint_angles
    return Samples.concatenate([_samples(theta, plan, e, np.random.default_rng(e), build.link_lengths, **kw)
                                for e in range(episodes)])


# --- the excitation sequence ------------------------------------------------------------------
def test_the_excitation_covers_the_workspace_from_both_sides_within_the_limits():
    plan = excitation_plan(DESIGN, levels=4, fraction=0.9)
    sat = saturation_angles(DESIGN)
    assert plan.shape == (2 * 8 + 2 * 25 + 1, 2)
    assert np.all(plan >= 0) and np.all(plan <= 0.9 * sat + 1e-12) and np.allclose(plan[-1], 0)
    assert np.allclose(plan.max(0), 0.9 * sat)
    prev = np.vstack([np.zeros(2), plan[:-1]])
    direction = np.sign((plan - prev).sum(1))
    # every nonzero command is visited at least twice, and all but the serpentine's turns (and
    # the top of each one-winch sweep) once winding and once unwinding
    points = {tuple(p) for p in np.round(plan, 12) if np.any(np.asarray(p) > 0)}
    both = 0
    for point in points:
        seen = direction[np.all(np.isclose(plan, point), axis=1)]
        assert len(seen) >= 2, point
        both += bool((seen > 0).any() and (seen < 0).any())
    assert both >= 0.75 * len(points), (both, len(points))
    assert excitation_id(plan).startswith("excitation@") and excitation_id(plan) != excitation_id(plan[:-1])
    with pytest.raises(ValueError, match="levels"):
        excitation_plan(DESIGN, levels=0)
    with pytest.raises(ValueError, match="fraction"):
        excitation_plan(DESIGN, fraction=1.5)


def test_an_episode_with_a_plan_drives_exactly_that_plan():
    from tentacle_policy.artifact import PolicyArtifact

    a = PolicyArtifact.load("e2_stage1_rig")
    plan = excitation_plan(a.design, levels=2)
    ep = Episode(a, a.goal, False, StepTiming(step_period_s=0.05), max_input_age_s=1.0, stale_timeout_s=1.0,
                 episode_timeout_s=60.0, reach_tolerance_m=0.002, now=0.0, plan=plan)
    assert ep.horizon == len(plan)
    from tentacle_policy.runtime import Inputs
    sent, t = [], 0.0
    while not ep.done and t < 30:
        t += 0.05
        q = solve(a.design, sent[-1] if sent else np.zeros(2)).joint_angles
        inputs = Inputs(q, sent[-1] if sent else np.zeros(2), end_effector(q, a.design.link_lengths), t, t, t)
        ep.feed("winch", t, inputs.winch_angles)
        ep.feed("joint", t, q)
        out = ep.tick(t, inputs)
        if out.command is not None:
            sent.append(out.command)
    assert ep.done and np.allclose(np.array(sent[1:]), plan)  # sent[0]: the start state
    with pytest.raises(ValueError, match="closed_loop"):
        Episode(a, a.goal, True, StepTiming(), 1.0, 1.0, 60.0, 0.002, 0.0, plan=plan)


# --- identification ---------------------------------------------------------------------------
def test_identification_recovers_a_perturbed_build_from_noisy_model_data():
    build = _build()
    samples = _model_samples(build)
    result = fit(samples, DESIGN)
    assert result.converged
    got = result.values
    # the drawing is off by up to 0.1 mm: a fit that stayed there would fail these bounds
    assert np.abs(DESIGN.flexion_radii - build.flexion_radii).max() > 5e-5
    assert np.abs(got["flexion_radii"] - build.flexion_radii).max() < 1e-5  # 0.01 mm
    assert np.abs(got["pre_elongation"] - build.pre_elongation).max() < 3e-5
    assert np.abs(got["link_lengths"] - build.link_lengths).max() < 3e-4  # tip noise 0.3 mm limits L
    assert np.abs(got["joint_offsets"] - OFFSETS).max() < 2e-3
    assert np.all(result.stderr > 0) and np.all(np.isfinite(result.stderr))
    # the uncertainty is honest: every error within 4 σ of the Jacobian's estimate
    true = values_of(build, OFFSETS)
    err = np.array([got[g][i] - true[g][i] for g, i in result.layout.entries()])
    assert np.all(np.abs(err) <= 4 * result.stderr + 1e-9), (err / result.stderr).round(1)
    rms_before = np.sqrt(np.mean(result.before.joint_rms_rad ** 2))
    rms_after = np.sqrt(np.mean(result.after.joint_rms_rad ** 2))
    assert rms_after < 0.0025 < rms_before  # down to the camera noise (0.002 rad)
    spread = bootstrap(samples, DESIGN, result, n=6)
    assert spread.shape == result.x.shape and np.all(np.isfinite(spread))
    identified = result.design()
    assert isinstance(identified, TendonDesign) and identified.digest() != DESIGN.digest()


def test_the_winch_radius_gauge_is_reported_as_not_identifiable():
    samples = _model_samples(_build(), episodes=1)
    result = fit(samples, DESIGN)
    ident = identifiability(result, samples)
    assert ident.rank == len(ident.labels) - 2  # one null direction per winch
    for i, direction in enumerate(sorted(ident.null_directions, key=lambda d: [lab for lab, _ in d])):
        labels = {lab for lab, _ in direction}
        assert f"R^A[{i + 1}]" in labels and {f"R^F[{i + 1},{j}]" for j in (1, 2, 3)} <= labels
    assert ident.singular_values[ident.rank - 1] > 1e6 * ident.singular_values[ident.rank]


def test_with_the_gauge_free_its_parameters_are_unidentified_and_the_rank_rule_allows_for_it():
    samples = _model_samples(_build(), episodes=1)
    assert refusals(samples, DESIGN, GROUPS, excitation_episodes=1) == []  # rank 15 = 17 free − 2 gauge
    result = fit(samples, DESIGN, free=GROUPS)
    entries = result.layout.entries()
    lost = {result.layout.label(g, i) for (g, i), ok in zip(entries, result.identified) if not ok}
    assert result.rank == 15 and lost == {"R^A[1]", "R^A[2]"} | {f"R^F[{i},{j}]" for i in (1, 2) for j in (1, 2, 3)}
    assert np.all(np.isnan(result.stderr[~result.identified]))  # never a ± 0 for what no data see
    assert np.all(result.stderr[result.identified] > 0)
    # the same data with winch 2 never moved: its row is not seen, and the rule says so
    still = samples.subset(samples.winch_angles[:, 1] == 0)
    (rank,) = [r for r in refusals(still, DESIGN, excitation_episodes=1) if r.startswith("rank:")]
    assert rank.startswith("rank: the Jacobian over the 15 free parameters has rank ") and "R^F[2,1]" in rank, rank


def test_the_bootstrap_resamples_episodes_and_refuses_a_single_one():
    samples = _model_samples(_build(), episodes=1)
    with pytest.raises(IdentifyError, match="episode: the bootstrap resamples whole episodes and needs at least 2, "
                                            "got 1"):
        bootstrap(samples, DESIGN, fit(samples, DESIGN, max_iter=5), n=3)


def test_physical_chain_data_degrade_gracefully_and_the_hysteresis_floor_says_why():
    from tentacle_sim.physical_chain import NonIdealities, PhysicalChain

    build = _build()
    chain = PhysicalChain(build, NonIdealities.from_yaml(REPO / "config" / "emulation" / "physical_chain.yaml"))
    plan = excitation_plan(DESIGN, levels=4)
    parts = []
    for e in range(2):
        theta = []
        for a in plan:
            chain.step(a)
            theta.append(chain.joint_angles.copy())
        theta = np.array(theta)
        parts.append(_samples(theta, plan, e, np.random.default_rng(e), build.link_lengths, offsets=np.zeros(3)))
    samples = Samples.concatenate(parts)
    result = fit(samples, DESIGN)
    rms_before = np.sqrt(np.mean(result.before.joint_rms_rad ** 2))
    rms_after = np.sqrt(np.mean(result.after.joint_rms_rad ** 2))
    floor, count = hysteresis_floor(samples)
    assert result.converged and np.all(np.isfinite(result.x))
    assert rms_after <= rms_before  # never worse than the drawing
    assert count > 10 and floor > 0.01  # capstan friction: branches differ by > 1°
    assert rms_after >= floor  # no single-valued model fits below the floor
    # model-only data show (almost) no hysteresis: the floor is the camera noise
    assert hysteresis_floor(_model_samples(build))[0] < 0.0025


def test_bad_samples_name_the_field():
    good = _model_samples(_build(), episodes=1)
    with pytest.raises(IdentifyError, match="joint_angles: must have one row per sample"):
        Samples(good.winch_angles, good.joint_angles[:-1], good.end_effector, good.episode, good.winding,
                good.command)
    bad = good.joint_angles.copy()
    bad[3, 1] = np.nan
    with pytest.raises(IdentifyError, match="joint_angles: every value must be finite"):
        Samples(good.winch_angles, bad, good.end_effector, good.episode, good.winding, good.command)
    with pytest.raises(IdentifyError, match="free: unknown parameter group"):
        fit(good, DESIGN, free=("stiffness",))
    with pytest.raises(IdentifyError, match="fewer residuals"):
        fit(good.subset(slice(0, 3)), DESIGN)

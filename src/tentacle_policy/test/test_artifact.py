"""The policy artifact (format 2) and the episode runtime, without ROS: the shipped policies load,
reproduce their recorded evaluation on the model, and every bad field is named."""
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from tentacle_model import TendonDesign, end_effector, solve
from tentacle_sim.sim_chain import SimTentacle
from tentacle_policy.artifact import ArtifactError, PolicyArtifact
from tentacle_policy.runtime import ABORTED, REACHED, Episode, Inputs, Settle, StepTiming

REPO = Path(__file__).resolve().parents[3]
POLICIES = sorted(p.parent for p in (REPO / "config" / "policies").glob("*/policy.json"))


@pytest.mark.parametrize("directory", POLICIES, ids=lambda p: p.name)
def test_every_shipped_policy_loads_and_reproduces_its_evaluation(directory):
    a = PolicyArtifact.load(directory)
    meta = json.loads((directory / "policy.json").read_text())
    assert a.design == TendonDesign.from_yaml(REPO / meta["design"]["file"])
    assert a.policy_id.startswith(directory.name + "@") and len(a.policy_id) == len(directory.name) + 13
    goals = [None] if a.goal is not None else a.evaluation_goals
    distances = [a.rollout_model(goal=g)["final_distance"] * 1e3 for g in goals]
    # the export evaluated in torch (batched solver), this in numpy: two exact solvers agree to
    # ~1e-12 rad a solve; 30 closed-loop steps through the policy grew that to 1.3e-5 mm (e2_stage2_rig)
    assert np.mean(distances) == pytest.approx(meta["evaluation_true_model"]["mean_final_distance_mm"],
                                               rel=1e-6, abs=1e-4)


def test_rollout_is_the_model_step_by_step():
    a = PolicyArtifact.load("e2_stage1_direct")
    r = a.rollout_model()
    assert r["commands"].shape == (a.horizon, 2) and r["joint_angles"].shape == (a.horizon + 1, 3)
    eq = solve(a.design, r["commands"][-1])
    assert np.allclose(r["joint_angles"][-1], eq.joint_angles, atol=1e-12)
    assert np.allclose(r["end_effector"][-1], end_effector(eq.joint_angles, a.design.link_lengths))
    steps = np.abs(r["commands"] - r["winch_angles"][:-1])
    assert np.all(steps <= a.max_step + 1e-12)  # increment rule from the effective winch angles


def test_commands_are_finite_and_inside_the_winch_limits():
    a = PolicyArtifact.load("e2_stage1_direct")
    hi = a.winch_limits[:, 1]
    cmd = a.command(hi - 0.1, np.array([1.0, 1.0]))
    assert np.array_equal(cmd, hi)  # clipped, not hi + 0.4
    assert np.array_equal(a.checked([100.0, -100.0]), [hi[0], a.winch_limits[1, 0]])
    for bad in ([math.nan, 0.0], [0.0, math.inf], [0.0]):
        with pytest.raises(ValueError, match="finite"):
            a.checked(bad)
    with pytest.raises(ValueError, match="joint_angles is not finite"):
        a.observe({"joint_angles": [0, math.nan, 0], "winch_angles": [0, 0], "end_effector": [0.3, 0]})
    with pytest.raises(ValueError, match="end_effector is missing"):
        a.observe({"joint_angles": [0, 0, 0], "winch_angles": [0, 0]})


def test_single_goal_policy_refuses_another_goal():
    a = PolicyArtifact.load("e2_stage1_direct")
    assert a.check_goal(a.goal) is None
    assert "does not observe the goal" in a.check_goal([0.1, 0.1])
    multi = PolicyArtifact.load("e3_direct")
    assert multi.multi_goal and multi.check_goal([0.0, -0.15]) is None


def _copy(tmp_path, edit):
    d = tmp_path / "p"
    shutil.copytree(REPO / "config" / "policies" / "e2_stage1_direct", d)
    meta = json.loads((d / "policy.json").read_text())
    edit(meta)
    (d / "policy.json").write_text(json.dumps(meta))
    return d


@pytest.mark.parametrize("edit, message", [
    (lambda m: m.update(format="tentacle_codesign.policy/1"), "field format must be"),
    (lambda m: m["design"].update(digest="0" * 64), "field design.digest"),
    (lambda m: m["design"]["fields"].update(stiffness=-1.0), "field design.fields: stiffness"),
    (lambda m: m["action"].update(mode="torque"), "field action.mode must be one of"),
    (lambda m: m["action"].update(max_step_rad=float("nan")),
     r"field action.max_step_rad: must be a finite number > 0 \(rad\), got nan"),
    (lambda m: m["action"].update(winch_limits_rad=[[1, -1], [0, 1]]), "field action.winch_limits_rad"),
    (lambda m: m["distance"].pop("horizon"), "field distance.horizon is missing"),
    (lambda m: m["observation"][1].update(size=3), r"field observation\[1\] \(winch_angles\)"),
    (lambda m: m.update(goal_base_frame_m=None), "a single-goal policy has a goal"),
    (lambda m: m["start_state"].update(winch_angles_rad=[0.0]), "field start_state.winch_angles_rad"),
])
def test_bad_fields_are_named(tmp_path, edit, message):
    with pytest.raises(ArtifactError, match=message):
        PolicyArtifact.load(_copy(tmp_path, edit))


def test_unknown_policy_and_bad_policy_file(tmp_path):
    with pytest.raises(ArtifactError, match="neither a directory holding policy.json nor a policy name"):
        PolicyArtifact.load("no_such_policy")
    d = _copy(tmp_path, lambda m: None)
    (d / "policy.pt").write_bytes(b"not torchscript")
    with pytest.raises(ArtifactError, match="is not a TorchScript policy"):
        PolicyArtifact.load(d)


# --- the runtime, against the model as the plant ------------------------------------------------
class Plant:
    """The sim node's physics (SimTentacle) sampled as the rig would be: states at time t."""

    def __init__(self, design):
        self.sim = SimTentacle(design)

    def inputs(self, t):
        eq = self.sim.equilibrium
        return Inputs(np.asarray(eq.joint_angles), self.sim.winch_angles.copy(), self.sim.points[-1].copy(), t, t, t)


def _run(episode, plant, t=0.0, dt=0.01, limit=10_000, fault_at=None, stale_after=None):
    events, commands = [], []
    for k in range(limit):
        t += dt
        plant.sim.advance(dt)
        inputs = plant.inputs(t if stale_after is None or t < stale_after else stale_after)
        episode.feed("winch", t, inputs.winch_angles)
        episode.feed("joint", t, inputs.joint_angles)
        out = episode.tick(t, inputs, "joint_states carried NaN" if fault_at is not None and k == fault_at else None)
        if out.command is not None:
            commands.append(out.command)
            plant.sim.command(out.command)
        if out.started:
            events.append(("start", t))
        if out.ended:
            events.append(("end", t, *out.ended))
            return events, np.array(commands)
    raise AssertionError("episode did not end")


def _episode(a, closed, timing=StepTiming(step_period_s=0.05), **kw):
    args = dict(max_input_age_s=0.5, stale_timeout_s=1.0, episode_timeout_s=60.0, reach_tolerance_m=0.002)
    args.update(kw)
    return Episode(a, a.goal, closed, timing, now=0.0, **args)


@pytest.mark.parametrize("closed", [True, False])
def test_an_episode_on_the_model_ends_where_the_rollout_does(closed):
    a = PolicyArtifact.load("e1_goal1_direct")
    events, commands = _run(_episode(a, closed), Plant(a.design))
    assert events[0][0] == "start" and events[1][2] == REACHED
    ref = a.rollout_model()
    assert np.allclose(commands[1:], ref["commands"], atol=1e-9)  # commands[0]: the start state
    assert events[1][3] == pytest.approx(ref["final_distance"], abs=1e-9)


def test_the_settle_rule_waits_for_a_slow_winch_and_for_a_stall():
    timing = StepTiming(settle_time_s=0.1, winch_tolerance_rad=0.01, still_tolerance_rad=0.001, settle_timeout_s=2.0)
    s = Settle(timing)
    s.restart(np.array([1.0]), 0.0)
    for k in range(1, 40):  # moving at 2 rad/s: not settled while it moves
        s.add("winch", k * 0.01, [min(1.0, 0.02 * k)])
        s.add("joint", k * 0.01, [min(1.0, 0.02 * k)])
        assert s.ended(k * 0.01) == (False, False)
    for k in range(40, 80):
        s.add("winch", k * 0.01, [0.6])  # stalled short of the command: still, so it counts as arrived
        s.add("joint", k * 0.01, [0.5])
    assert s.ended(0.79) == (True, False)
    s.restart(np.array([1.0]), 1.0)
    assert s.ended(3.0) == (True, True)


def test_stale_inputs_hold_then_abort_and_a_fault_aborts_at_once():
    a = PolicyArtifact.load("e1_goal1_direct")
    events, commands = _run(_episode(a, True), Plant(a.design), stale_after=0.5)
    assert events[-1][2] == ABORTED and "older than max_input_age_s" in events[-1][4]
    # nothing new once the inputs are older than 0.5 s; aborted 1 s (stale_timeout_s) later
    assert events[-1][1] == pytest.approx(0.5 + 0.5 + 1.0, abs=0.03)
    assert len(commands) <= 1 + int(1.0 / 0.05) + 1
    events, _ = _run(_episode(a, True), Plant(a.design), fault_at=30)
    assert events[-1][2] == ABORTED and "NaN" in events[-1][4]


def test_a_policy_name_resolves_from_any_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no config/ here: the copy installed in the share directory is used
    a = PolicyArtifact.load("e2_stage1_direct")
    assert "share/tentacle_policy/config/policies" in str(a.directory)
    assert a.policy_id == PolicyArtifact.load(REPO / "config" / "policies" / "e2_stage1_direct").policy_id


@pytest.mark.parametrize("text", [b'{"format": "tentacle_codesign.policy/2",', b"\xff\xfe{}", b"format: yaml\n"])
def test_a_policy_json_that_is_not_json_is_one_artifact_error_line(tmp_path, text):
    d = _copy(tmp_path, lambda m: None)
    (d / "policy.json").write_bytes(text)
    with pytest.raises(ArtifactError) as info:
        PolicyArtifact.load(d)
    message = str(info.value)
    assert message.startswith(f"{d / 'policy.json'}: not readable as JSON: ") and "\n" not in message, message


def test_the_policy_side_imports_no_codesign_and_torch_only_to_load():
    import subprocess
    import sys

    code = ("import sys, tentacle_policy.policy_node, tentacle_policy.runtime\n"
            "assert 'torch' not in sys.modules, 'torch imported before a policy is loaded'\n"
            "from tentacle_policy.artifact import PolicyArtifact\n"
            "PolicyArtifact.load('e2_stage1_rig')\n"
            "assert 'torch' in sys.modules\n"
            "bad = sorted(m for m in sys.modules if m.startswith('tentacle_codesign'))\n"
            "assert not bad, bad\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 0, proc.stderr

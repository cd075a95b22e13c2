"""``identify`` on recorded bags that cannot, or can, identify the build (issue 22).

The bags are real MCAP files written with the project's BagWriter; every message's CDR
bytes come from rosbags' serializer and ``identify`` reads them back with rosbags'
AnyReader, exactly as for a recording. The rollout in them is the exact model of the
drawing, seen by a camera with a seeded error per pose (0.002 rad, 0.3 mm), so an excitation
bag identifies the drawing and a closed-loop episode, which walks one path to one goal,
shows too little of the workspace to fix every free parameter.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import yaml
from ament_index_python.packages import get_package_share_directory
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from tentacle_interfaces import contract
from tentacle_model import TendonDesign, end_effector, solve
from tentacle_model.names import joint_names, winch_names
from tentacle_policy.excitation import excitation_id, excitation_plan
from tentacle_policy.identify_cli import main
from tentacle_policy.mcap_writer import BagWriter

REPO = Path(__file__).resolve().parents[3]
DESIGN_YAML = REPO / "config" / "designs" / "e2_stage1_rig.yaml"
DESIGN = TendonDesign.from_yaml(DESIGN_YAML)
T0 = 1_700_000_000 * 10**9  # ns: the bags' epoch
STEP_NS, CAMERA_NS, LAG_NS = 400_000_000, 33_000_000, 50_000_000  # a step settles well inside its 0.4 s
JOINT_NOISE_RAD, TIP_NOISE_M = 0.002, 3e-4


def _typestore():
    store = get_typestore(Stores.ROS2_JAZZY)
    msg = Path(get_package_share_directory("tentacle_interfaces")) / "msg" / "Episode.msg"
    store.register(get_types_from_msg(msg.read_text(), "tentacle_interfaces/msg/Episode"))
    return store


TS = _typestore()
T = TS.types


def _stamp(ns):
    return T["builtin_interfaces/msg/Time"](sec=int(ns) // 10**9, nanosec=int(ns) % 10**9)


def _joint_state(ns, names, position):
    return T["sensor_msgs/msg/JointState"](header=T["std_msgs/msg/Header"](stamp=_stamp(ns), frame_id=""),
                                           name=list(names), position=np.asarray(position, dtype=np.float64),
                                           velocity=np.zeros(0), effort=np.zeros(0))


def _episode(ns, ident, event, policy_id, closed, steps):
    """START (event 0) or END of an episode that ran all its ``steps``."""
    end = event == contract.EVENT_END
    return T["tentacle_interfaces/msg/Episode"](
        id=ident, event=event, stamp=_stamp(ns), goal=T["geometry_msgs/msg/Point"](x=0.25, y=0.05, z=0.0),
        closed_loop=closed, policy_id=policy_id, outcome=contract.OUTCOME_REACHED if end else contract.OUTCOME_NONE,
        final_distance=0.0, reason="reached" if end else "", steps=steps if end else 0, horizon=steps)


def write_bag(path: Path, episodes, seed: int = 0) -> Path:
    """A recording of the drawing's exact model: ``episodes`` is [(policy_id, closed_loop,
    commands (K, M) rad)]; each command holds for 0.4 s, the winches reach it at once, the
    camera (30 Hz) sees the chain 0.05 s later plus a seeded error per pose (0.002 rad, 0.3 mm;
    a tag's corner bias repeats frame to frame, so a held pose is settled by the policy node's
    rule). No design record: the tests pass --design."""
    rng = np.random.default_rng(seed)
    bag = BagWriter(path)
    ch = {n: bag.add_topic(f"/tentacle/{n}", contract.TOPICS[n].type, contract.TOPICS[n].qos)
          for n in ("winch_commands", "winch_states", "joint_states", "end_effector", "episode")}
    jn, wn = joint_names(DESIGN.num_joints), winch_names(DESIGN.num_winches)
    out, t = [], T0
    for ident, (policy_id, closed, commands) in enumerate(episodes, start=1):
        out.append((t, ch["episode"], _episode(t, ident, contract.EVENT_START, policy_id, closed, len(commands))))
        theta = np.asarray(solve(DESIGN, commands).joint_angles)
        tip = end_effector(theta, DESIGN.link_lengths)
        for k, command in enumerate(commands):
            t_c = t + 1_000_000 + k * STEP_NS
            out.append((t_c, ch["winch_commands"], _joint_state(t_c, wn, command)))
            q = theta[k] + JOINT_NOISE_RAD * rng.standard_normal(DESIGN.num_joints)
            x, y = tip[k] + TIP_NOISE_M * rng.standard_normal(2)
            xy = T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0)
            for s in range(t_c + LAG_NS, t_c + STEP_NS, CAMERA_NS):
                out += [(s, ch["joint_states"], _joint_state(s, jn, q)),
                        (s, ch["winch_states"], _joint_state(s, wn, command)),
                        (s, ch["end_effector"], T["geometry_msgs/msg/PointStamped"](
                            header=T["std_msgs/msg/Header"](stamp=_stamp(s), frame_id="base"), point=xy))]
        t += 1_000_000 + len(commands) * STEP_NS
        out.append((t, ch["episode"], _episode(t, ident, contract.EVENT_END, policy_id, closed, len(commands))))
        t += 100_000_000
    for log_time, channel, msg in sorted(out, key=lambda item: item[0]):
        bag.write(channel, bytes(TS.serialize_cdr(msg, msg.__msgtype__)), int(log_time))
    bag.close()
    return path


def closed_loop_commands(k: int = 20) -> np.ndarray:
    """(k, M) rad: a policy's approach to one goal, both winches winding in to a fixed point."""
    target = np.array([0.9, 0.6])
    return target * (1.0 - 0.7 ** np.arange(1, k + 1))[:, None]


def identify(tmp_path, bag, *extra):
    return main([str(bag), "--design", str(DESIGN_YAML), "--out", str(tmp_path / "fit"), "--bootstrap", "3", *extra])


def report_rows(report: str) -> dict:
    """parameter label -> its table row's cells."""
    rows = [line.strip("|").split("|") for line in report.splitlines() if line.startswith("| ")]
    return {cells[0].strip(): [c.strip() for c in cells[1:]] for cells in rows}


def test_a_closed_loop_episode_is_refused_naming_each_rule_and_its_numbers(tmp_path, capsys):
    bag = write_bag(tmp_path / "closed.mcap", [("ppo@0123456789ab", True, closed_loop_commands())])
    assert identify(tmp_path, bag) == 2
    err = capsys.readouterr().err
    assert "refused" in err and "--force" in err, err
    assert "samples: 20 settled samples for 15 free parameters; the rule is at least 3 per free parameter (45)" in err
    assert "episodes: no excitation episode among the samples" in err, err
    # one path to one goal: tendon 2 stays slack on it (its R^F row unseen), nor is a common l_pre shift seen
    assert "rank: the Jacobian over the 15 free parameters has rank 11 at the drawing; the rule is at least 15" in err
    assert not (tmp_path / "fit" / "report.md").exists() and not (tmp_path / "fit" / "identified.yaml").exists()


def test_too_few_samples_are_refused_even_when_they_are_an_excitation_of_full_rank(tmp_path, capsys):
    plan = excitation_plan(DESIGN, levels=2)  # 27 steps, every regime visited: rank 15 of 15
    bag = write_bag(tmp_path / "short.mcap", [(excitation_id(plan), False, plan)])
    assert identify(tmp_path, bag) == 2
    err = capsys.readouterr().err
    assert f"samples: {len(plan)} settled samples for 15 free parameters; the rule is at least 3 per free " \
           "parameter (45)" in err, err
    assert "rank:" not in err and "episodes:" not in err, err  # the one rule broken


def test_forced_the_report_marks_the_unidentified_and_says_what_it_could_not_compute(tmp_path, capsys):
    bag = write_bag(tmp_path / "closed.mcap", [("ppo@0123456789ab", True, closed_loop_commands())])
    assert identify(tmp_path, bag, "--force") == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    report = (tmp_path / "fit" / "report.md").read_text()
    meta = yaml.safe_load((tmp_path / "fit" / "identified.yaml").read_text())["meta"]
    rows = report_rows(report)
    lost = meta["unidentified"]
    # the rank rule's "not seen" list, the report's table and its meta agree
    assert {"R^F[2,1]", "R^F[2,2]", "R^F[2,3]", "l_pre[1]", "l_pre[2]", "l_pre[3]"} == set(lost)
    for label in lost:
        assert rows[label][2:4] == ["unidentified", "unidentified"], rows[label]
        assert label not in meta["uncertainty_si"]
    for label in ("R^F[1,1]", "L[1]", "δ[1]"):  # identified: a number, and no interval from one episode
        assert float(rows[label][2]) > 0 and rows[label][3] == "–", rows[label]
    assert "**Forced** (`--force`)" in report and len(meta["forced_past"]) == 3
    assert "unidentified (each moves along a direction no measurement sees" in report
    weak = next(line for line in report.splitlines() if line.startswith("- weakly constrained"))
    assert "Jacobian only: bootstrap not computed" in weak and weak.endswith(
        "not constrained at all: the unidentified " + ", ".join(lost)), weak
    assert "± bootstrap: not computed: the samples come from 1 episode, and the bootstrap resamples whole " \
           "episodes (at least 2" in report
    assert "Hysteresis floor: not measured (no command was visited both winding and unwinding" in report
    assert meta["hysteresis_floor_rad"] is None
    assert not re.search(r"\bnan\b", report, re.IGNORECASE) and "± 0.0000" not in report
    assert "6 unidentified; hysteresis floor not measured" in out, out


def test_an_excitation_bag_still_identifies_the_drawing_with_every_parameter(tmp_path, capsys):
    plan = excitation_plan(DESIGN, levels=4)  # 67 steps, twice: 134 samples, 9 per parameter
    bag = write_bag(tmp_path / "excitation.mcap", [(excitation_id(plan), False, plan)] * 2)
    assert identify(tmp_path, bag) == 0, capsys.readouterr().err
    identified = TendonDesign.from_yaml(tmp_path / "fit" / "identified.yaml")
    meta = yaml.safe_load((tmp_path / "fit" / "identified.yaml").read_text())["meta"]
    report = (tmp_path / "fit" / "report.md").read_text()
    assert meta["samples"] == 2 * len(plan) and meta["unidentified"] == [] and "forced_past" not in meta
    assert len(meta["uncertainty_si"]) == 15
    # the rig's target for R^F (0.02 mm), met with 0.002 rad of camera error per pose
    assert np.abs(identified.flexion_radii - DESIGN.flexion_radii).max() < 2e-5
    assert np.abs(identified.pre_elongation - DESIGN.pre_elongation).max() < 5e-5
    rows = report_rows(report)
    for label, cells in rows.items():
        if label.startswith(("R^F", "L[", "l_pre", "δ")):
            assert float(cells[2]) > 0 and float(cells[3]) > 0, (label, cells)  # Jacobian and bootstrap
    assert "Rank 15 of 17" in report and report.count("null direction") == 2
    assert "- free parameters: rank 15 of 15 (gauge 0); unidentified" in report and "): none" in report
    assert "Hysteresis floor: 0.00" in report and "**Forced**" not in report

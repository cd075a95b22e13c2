"""The replay analysis on real files: synthetic bags with known errors, then a real recording.

The synthetic bags are written with our BagWriter, but every message's CDR bytes come from
rosbags' serializer (types registered from the installed .msg files), and the analysis
reads them back with rosbags' AnyReader: the writer under test never produces the bytes it
is checked against. The rollout in them is the model's own: the camera sees the model's
joint angles plus a known offset, the servo reaches the command plus a known offset, so
Table II (a) and (b) must find exactly those offsets.

The last test runs the sim node and the recorder in their own processes and checks the
analysis against what physics says of the sim's noise.
"""
from __future__ import annotations

import csv
import hashlib
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from ament_index_python.packages import get_package_share_directory
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from tentacle_interfaces import contract
from tentacle_model import TendonDesign, end_effector, solve
from tentacle_model.names import joint_names, winch_names
from tentacle_policy.analysis import (EPISODE_COLUMNS, TABLE1_COLUMNS, TABLE2_COLUMNS, analyze_bags,
                                      format_tables)
from tentacle_policy.analyze import main
from tentacle_policy.bag_dir import BagDirWriter, recover_bag
from tentacle_policy.mcap_writer import BagWriter, recover

REPO = Path(__file__).resolve().parents[3]
PAPER = REPO / "config" / "designs" / "paper_initial.yaml"
T0 = 1_700_000_000  # s: the synthetic bags' epoch
EXACT = 1e-9
POLICY = "ppo@0123456789ab"


# --- synthetic bags --------------------------------------------------------------------------
def typestore():
    """rosbags' Jazzy types plus ours, from the installed .msg files."""
    store = get_typestore(Stores.ROS2_JAZZY)
    share = Path(get_package_share_directory("tentacle_interfaces")) / "msg"
    for name in ("Episode", "TendonDesign"):
        store.register(get_types_from_msg((share / f"{name}.msg").read_text(), f"tentacle_interfaces/msg/{name}"))
    return store


TS = typestore()
T = TS.types


def stamp(ns: int):
    return T["builtin_interfaces/msg/Time"](sec=int(ns) // 10**9, nanosec=int(ns) % 10**9)


def header(ns: int, frame=""):
    return T["std_msgs/msg/Header"](stamp=stamp(ns), frame_id=frame)


def joint_state(ns, names, position):
    return T["sensor_msgs/msg/JointState"](header=header(ns), name=list(names),
                                           position=np.ascontiguousarray(position, dtype=np.float64),
                                           velocity=np.zeros(0), effort=np.zeros(0))


def point(xy):
    return T["geometry_msgs/msg/Point"](x=float(xy[0]), y=float(xy[1]), z=0.0)


def point_stamped(ns, xy):
    return T["geometry_msgs/msg/PointStamped"](header=header(ns, "base"), point=point(xy))


def episode_msg(ns, ep, event, outcome=0, final_distance=0.0):
    end = event == 1
    k = len(ep["commands"])
    return T["tentacle_interfaces/msg/Episode"](
        id=ep["id"], event=event, stamp=stamp(ns), goal=point(ep["goal"]), closed_loop=ep["closed"],
        policy_id=ep["policy_id"], outcome=outcome, final_distance=final_distance,
        reason=ep.get("reason", f"{k} steps done") if end else "", steps=k if end else 0,
        horizon=ep.get("horizon", k))


def design_msg(design: TendonDesign, name: str):
    fields = {f: (np.asarray(v, dtype=np.float64).ravel() if isinstance(v, np.ndarray) else float(v))
              for f, v in ((f, getattr(design, f)) for f in ("flexion_radii", "winch_radii", "extension_radius",
                                                             "pre_elongation", "link_lengths", "stiffness",
                                                             "joint_limits", "winch_limits"))}
    return T["tentacle_interfaces/msg/TendonDesign"](name=name, digest=design.digest(), num_winches=design.num_winches,
                                                     num_joints=design.num_joints, **fields)


def commands(rng, design, k):
    """k winch commands (k, M) rad, well inside the winch limits and never saturating."""
    c = rng.uniform(0.2, 1.6, (k, design.num_winches))
    assert not np.any(solve(design, c).saturated)
    return c


def write_bag(path, design, episodes, *, lag=0.02, step=0.05, rate=100.0, joint_offset=(0.0, 0.0, 0.0),
              winch_offset=(0.0, 0.0), tip_offset=(0.0, 0.0), truth=False, metadata=True, design_topic=False,
              namespace="/tentacle", chunk_size=1 << 20, writer=BagWriter, split_winches=False, keepalive=False):
    """A recording of the model's own rollout with known errors; returns its timeline.

    Each episode: START, its commands every ``step`` s, END one step after the last. The
    servo reaches command + ``winch_offset``, the chain is the model there; the camera
    (``rate`` Hz, stamps off the command grid) sees it ``lag`` s late plus ``joint_offset``,
    the end effector is the model's tip plus ``tip_offset``. ``split_winches``: each winch
    in a winch_states message of its own, as the driver publishes when one servo answered;
    ``keepalive``: every command sent twice with its stamp, as the policy node's keep-alive.
    """
    jo, wo, to = (np.asarray(x, dtype=np.float64) for x in (joint_offset, winch_offset, tip_offset))
    cmd_t, cmd_q, timeline = [], [], []
    t = T0 * 10**9 + 500_000_000
    for ep in episodes:
        k = len(ep["commands"])
        ts = [t + 5_000_000 + int(i * step * 1e9) for i in range(k)]
        end = ts[-1] + int(step * 1e9)
        cmd_t += ts
        cmd_q += list(ep["commands"])
        timeline.append({"start": t, "commands": ts, "end": end})
        t = end + 100_000_000
    cmd_t, cmd_q = np.asarray(cmd_t), np.asarray(cmd_q)
    samples = np.arange(T0 * 10**9 + 3_000_000, t, int(1e9 / rate))
    k = np.searchsorted(cmd_t, samples - int(lag * 1e9), side="right") - 1
    winch = np.where(k[:, None] >= 0, cmd_q[np.maximum(k, 0)], 0.0) + wo
    theta = np.asarray(solve(design, winch).joint_angles)
    tip = end_effector(theta, design.link_lengths) + to

    ns = namespace.rstrip("/")
    bag = writer(path, chunk_size=chunk_size)  # BagDirWriter: path is the bag directory
    names = ["winch_commands", "winch_states", "joint_states", "end_effector", "episode"] + \
        (["true_joint_states"] if truth else []) + (["design"] if design_topic else [])
    ch = {n: bag.add_topic(f"{ns}/{n}", contract.TOPICS[n].type, contract.TOPICS[n].qos) for n in names}
    if metadata:
        bag.add_metadata("design", {"name": "synthetic", "digest": design.digest(),
                                    "received_time_ns": str(T0 * 10**9), "topic": f"{ns}/design",
                                    "yaml": yaml.safe_dump({"meta": {"name": "synthetic"}, **design.to_dict()},
                                                           sort_keys=False, default_flow_style=None)})
    out = []  # (log time, channel, message, type)
    if design_topic:
        out.append((T0 * 10**9, ch["design"], design_msg(design, "synthetic"), contract.TOPICS["design"].type))
    jn, wn = joint_names(design.num_joints), winch_names(design.num_winches)
    for i, s in enumerate(samples):
        out += [(s + 1_000_000, ch["joint_states"], joint_state(s, jn, theta[i] + jo), None),
                (s + 1_000_000, ch["end_effector"], point_stamped(s, tip[i]), None)]
        if split_winches:
            out += [(s + 1_000_000, ch["winch_states"], joint_state(s, [n], [w]), None) for n, w in zip(wn, winch[i])]
        else:
            out.append((s + 1_000_000, ch["winch_states"], joint_state(s, wn, winch[i]), None))
        if truth:
            out.append((s + 1_000_000, ch["true_joint_states"], joint_state(s, jn, theta[i]), None))
    for ts_, q in zip(cmd_t, cmd_q):
        out.append((ts_ + 500_000, ch["winch_commands"], joint_state(ts_, wn, q), None))
        if keepalive:
            out.append((ts_ + 20_000_000, ch["winch_commands"], joint_state(ts_, wn, q), None))
    for ep, tl in zip(episodes, timeline):
        last = np.searchsorted(samples, tl["end"], side="right") - 1  # what the policy saw at END
        published = ep.get("published", float(np.linalg.norm(tip[last] - np.asarray(ep["goal"]))))
        out.append((tl["start"] + 100_000, ch["episode"], episode_msg(tl["start"], ep, 0), None))
        if ep.get("end", True):
            out.append((tl["end"] + 100_000, ch["episode"],
                        episode_msg(tl["end"], ep, 1, ep.get("outcome", 1), published), None))
    out.sort(key=lambda item: item[0])
    for log_time, channel, msg, _ in out:
        bag.write(channel, bytes(TS.serialize_cdr(msg, msg.__msgtype__)), int(log_time), int(log_time))
    bag.close()
    return {"samples": samples, "theta": theta, "tip": tip, "timeline": timeline}


def standard_episodes(design, seed=0):
    rng = np.random.default_rng(seed)
    spec = [(1, POLICY, False, 20), (2, POLICY, True, 20), (3, POLICY, False, 20), (4, "direct", True, 12),
            (5, POLICY, True, 8), (6, POLICY, True, 6)]
    eps = [{"id": i, "policy_id": p, "closed": c, "goal": (0.25 + 0.01 * i, 0.1 - 0.02 * i),
            "commands": commands(rng, design, k), "outcome": (2, 1, 1, 1, 0, 3)[i - 1]} for i, p, c, k in spec]
    eps[4]["end"] = False  # a killed node: START, no END
    eps[5].update(horizon=20, reason="inputs older than max_input_age_s (0.5 s) for 2 s: joint_states")
    return eps


@pytest.fixture(scope="module")
def design():
    return TendonDesign.from_yaml(PAPER)


def read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def row(rows, **match):
    (found,) = [r for r in rows if all(r[k] == v for k, v in match.items())]
    return found


# --- unit tests on synthetic bags ---------------------------------------------------------------
JOINT_OFFSET, TIP_OFFSET = (0.01, -0.02, 0.03), (0.003, -0.004)  # mean |.| 0.02 rad; 5 mm


def test_exact_servo_both_kinds_find_the_camera_offsets_and_the_lag(design, tmp_path):
    eps = standard_episodes(design)
    write_bag(tmp_path / "a.mcap", design, eps, joint_offset=JOINT_OFFSET, tip_offset=TIP_OFFSET)
    result = analyze_bags([tmp_path / "a.mcap"], tmp_path / "out")
    assert {(r["policy"], r["mode"], r["kind"]) for r in result["table2"]} == {
        (p, m, k) for p, m in (("ppo", "open"), ("ppo", "closed"), ("direct", "closed"))
        for k in ("measured_winch", "same_commands")}
    for r in result["table2"]:
        assert r["joint_error_rad"] == pytest.approx(0.02, abs=1e-12), r
        assert r["end_effector_error_mm"] == pytest.approx(5.0, abs=EXACT), r
    assert row(result["table2"], policy="ppo", mode="open", kind="same_commands")["n"] == 2
    # ep 5 has no END, ep 6 was aborted: neither is a result
    assert row(result["table2"], policy="ppo", mode="closed", kind="same_commands")["n"] == 1
    # camera 20 ms late, sampled every 10 ms: the delay is known to within a sample period
    assert set(result["lag_s"]) == {"open", "closed"}
    for lag in result["lag_s"].values():
        assert abs(lag - 0.02) <= 0.01
    assert result["camera_vs_truth"] == []


def test_a_servo_offset_moves_same_commands_but_not_measured_winch(design, tmp_path):
    eps = standard_episodes(design, seed=1)
    winch_offset = np.array([0.05, -0.03])
    write_bag(tmp_path / "b.mcap", design, eps, joint_offset=JOINT_OFFSET, tip_offset=TIP_OFFSET,
              winch_offset=winch_offset, truth=True)
    result = analyze_bags([tmp_path / "b.mcap"], tmp_path / "out")
    for r in result["table2"]:
        if r["kind"] == "measured_winch":  # the model at the measured winches: only the camera's offsets remain
            assert r["joint_error_rad"] == pytest.approx(0.02, abs=1e-12), r
            assert r["end_effector_error_mm"] == pytest.approx(5.0, abs=EXACT), r
            continue
        # the end of each step shows command k reached with the servo's offset
        group = [e for e in eps[:4] if (e["policy_id"].split("@")[0], "closed" if e["closed"] else "open")
                 == (r["policy"], r["mode"])]
        joint, tip = [], []
        for e in group:
            sim = np.asarray(solve(design, e["commands"]).joint_angles)
            real = np.asarray(solve(design, e["commands"] + winch_offset).joint_angles)
            joint.append(np.abs(real + JOINT_OFFSET - sim).mean())
            tip.append(1e3 * np.linalg.norm(end_effector(real, design.link_lengths) + TIP_OFFSET
                                            - end_effector(sim, design.link_lengths), axis=1).mean())
        assert r["n"] == len(group)
        assert r["joint_error_rad"] == pytest.approx(np.mean(joint), abs=1e-12), r
        assert r["end_effector_error_mm"] == pytest.approx(np.mean(tip), abs=EXACT), r
        assert abs(r["joint_error_rad"] - 0.02) > 1e-3  # the servo's offset shows
    # camera vs truth: the camera's own offset
    assert {(r["policy"], r["mode"]) for r in result["camera_vs_truth"]} == {
        ("ppo", "open"), ("ppo", "closed"), ("direct", "closed")}
    for r in result["camera_vs_truth"]:
        assert r["joint_error_rad"] == pytest.approx(0.02, abs=1e-12)


def test_table1_statistics_csv_columns_and_incomplete_episodes(design, tmp_path):
    eps = standard_episodes(design, seed=2)
    eps[2]["published"] = 0.5  # m: a policy node that disagrees with its own recording
    timeline = write_bag(tmp_path / "c.mcap", design, eps, tip_offset=TIP_OFFSET)["timeline"]
    out = tmp_path / "out"
    result = analyze_bags([tmp_path / "c.mcap"], out)
    # the last end_effector sample at or before END shows the last command (camera lag < step)
    final = {}
    for e in eps[:4]:
        theta = np.asarray(solve(design, e["commands"][-1]).joint_angles)
        tip = end_effector(theta, design.link_lengths) + TIP_OFFSET
        final[e["id"]] = 1e3 * float(np.linalg.norm(tip - np.asarray(e["goal"])))
    groups = {("ppo", "open"): [1, 3], ("ppo", "closed"): [2], ("direct", "closed"): [4]}
    assert [(r["policy"], r["mode"]) for r in result["table1"]] == [("direct", "closed"), ("ppo", "open"),
                                                                     ("ppo", "closed")]
    for r in result["table1"]:
        d = np.array([final[i] for i in groups[(r["policy"], r["mode"])]])
        assert r["n"] == len(d)
        assert r["mean_mm"] == pytest.approx(d.mean(), abs=EXACT)
        assert r["std_mm"] == pytest.approx(d.std(ddof=1) if len(d) > 1 else 0.0, abs=EXACT)
        assert r["median_mm"] == pytest.approx(np.median(d), abs=EXACT)
        assert r["max_mm"] == pytest.approx(d.max(), abs=EXACT)

    header, rows = read_csv(out / "table1.csv")
    assert header == list(TABLE1_COLUMNS) == "policy,mode,n,mean_mm,std_mm,median_mm,max_mm,aborted".split(",")
    assert [[float(x) for x in r[2:]] for r in rows] == [[r[c] for c in TABLE1_COLUMNS[2:]] for r in result["table1"]]
    assert [r["aborted"] for r in result["table1"]] == [0, 0, 2]  # ppo closed: episodes 5 and 6
    header, rows = read_csv(out / "table2.csv")
    assert header == list(TABLE2_COLUMNS) == \
        "policy,mode,kind,n,joint_error_rad,end_effector_error_mm".split(",")
    assert len(rows) == 6
    header, rows = read_csv(out / "episodes.csv")
    assert header == list(EPISODE_COLUMNS) == \
        ("bag,episode_id,policy,mode,goal_x_m,goal_y_m,final_distance_mm,outcome,complete,reason,steps,horizon,"
         "duration_s").split(",")
    assert [(r[0], r[1], r[2], r[3], r[7], r[8]) for r in rows] == [
        ("c.mcap", "1", "ppo", "open", "timeout", "True"), ("c.mcap", "2", "ppo", "closed", "reached", "True"),
        ("c.mcap", "3", "ppo", "open", "reached", "True"), ("c.mcap", "4", "direct", "closed", "reached", "True"),
        ("c.mcap", "5", "ppo", "closed", "incomplete", "False"), ("c.mcap", "6", "ppo", "closed", "aborted", "False")]
    assert rows[5][9:12] == [eps[5]["reason"], "6", "20"] and math.isnan(float(rows[5][6]))  # no result
    assert "no END" in rows[4][9]
    assert [r["reason"] for r in result["left_out"]] == [rows[4][9], eps[5]["reason"]]
    for r, tl in zip(rows[:4], timeline):
        assert float(r[12]) == pytest.approx((tl["end"] - tl["start"]) / 1e9, abs=1e-6)
        assert float(r[6]) == pytest.approx(final[int(r[1])], abs=EXACT)
    assert float(rows[0][4]) == eps[0]["goal"][0] and float(rows[0][5]) == eps[0]["goal"][1]
    assert any("episode 5" in n and "incomplete" in n for n in result["notes"]), result["notes"]
    (differs,) = [n for n in result["notes"] if "published" in n]
    assert "episode 3" in differs and "500.00 mm published" in differs

    report = (out / "report.md").read_text()
    for needle in ("13.27 ± 7.28", "6.30 ± 2.87", "21.27 ± 7.26", "12.97 ± 4.39", "0.176", "0.0932", "17.523",
                   "10.877", "same_commands", "measured_winch", "paper's Table II", "incomplete"):
        assert needle in report, needle
    for png in ("rollout.png", "distance_to_goal.png", "error_histograms.png"):
        assert (out / png).stat().st_size > 1000 and f"]({png})" in report
    text = format_tables(result)
    assert "Table I" in text and "Table II" in text and "13.27 ± 7.28" in text and "0.0932" in text
    assert result["report"] == out / "report.md"


def test_empty_tables_are_left_out_consistently_and_a_foreign_design_is_warned_of(design, tmp_path, capsys):
    eps = standard_episodes(design, seed=3)
    write_bag(tmp_path / "nan.mcap", design, eps, joint_offset=(math.nan, 0.0, 0.0))  # the camera lost a joint
    result = analyze_bags([tmp_path / "nan.mcap"], tmp_path / "out")
    assert result["table2"] == [] and result["table1"]  # no joint sample: no Table II row, not a row of n = 0
    text = format_tables(result)
    table2 = text.split("Table II", 1)[1]
    assert "no rows: no complete episode" in table2 and "0.000" not in table2, text
    assert any("joint_states message(s) skipped" in n for n in result["notes"]), result["notes"]
    report = (tmp_path / "out" / "report.md").read_text().split("## Table II", 1)[1].split("## Episodes")[0]
    assert "no rows: no complete episode" in report and "| ppo |" not in report

    other = TendonDesign.from_yaml(REPO / "config" / "designs" / "e2_stage1_direct.yaml")
    write_bag(tmp_path / "ok.mcap", design, eps)
    assert main([str(tmp_path / "ok.mcap"), "--out", str(tmp_path / "o2"), "--design",
                 str(REPO / "config" / "designs" / "e2_stage1_direct.yaml")]) == 0
    out = capsys.readouterr().out
    assert f"WARNING: --design has digest {other.digest()[:12]}, the bag recorded {design.digest()[:12]}" in out, out
    assert main([str(tmp_path / "ok.mcap"), "--out", str(tmp_path / "o3"), "--design", str(PAPER)]) == 0
    assert "WARNING" not in capsys.readouterr().out  # the bag's own design: nothing to warn of


def test_winch_states_a_servo_at_a_time_and_command_keepalives_change_nothing(design, tmp_path):
    """The driver publishes the servos that answered (a message may name one winch); the
    policy node sends its last command again with its stamp while a step waits: the analysis
    merges the first and reads the second as the one command it is."""
    eps = standard_episodes(design, seed=4)
    write_bag(tmp_path / "whole.mcap", design, eps, joint_offset=JOINT_OFFSET, tip_offset=TIP_OFFSET)
    write_bag(tmp_path / "split.mcap", design, eps, joint_offset=JOINT_OFFSET, tip_offset=TIP_OFFSET,
              split_winches=True, keepalive=True)
    whole = analyze_bags([tmp_path / "whole.mcap"], tmp_path / "o1")
    split = analyze_bags([tmp_path / "split.mcap"], tmp_path / "o2")
    assert split["table2"] and len(split["table2"]) == len(whole["table2"])
    for a, b in zip(whole["table2"], split["table2"]):
        assert a["n"] == b["n"] and a["joint_error_rad"] == pytest.approx(b["joint_error_rad"], abs=1e-12), (a, b)
    assert split["lag_s"] == pytest.approx(whole["lag_s"])
    assert not any("skipped" in n for n in split["notes"]), split["notes"]


def test_design_from_the_topic_in_another_namespace_or_from_the_command_line(design, tmp_path, capsys):
    eps = standard_episodes(design, seed=3)[:2]
    write_bag(tmp_path / "topic.mcap", design, eps, metadata=False, design_topic=True, namespace="/rig7")
    result = analyze_bags([tmp_path / "topic.mcap"], tmp_path / "o1")
    assert all(r["joint_error_rad"] == pytest.approx(0.0, abs=1e-12) for r in result["table2"])
    # no design at all: exit 2 naming the file; --design makes it work
    write_bag(tmp_path / "none.mcap", design, eps, metadata=False)
    assert main([str(tmp_path / "none.mcap"), "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err
    assert "none.mcap" in err and "no design" in err and "--design" in err
    assert main([str(tmp_path / "none.mcap"), "--out", str(tmp_path / "o3"), "--design", str(PAPER)]) == 0
    printed = capsys.readouterr().out
    assert "Table I" in printed and "report:" in printed


def test_a_truncated_bag_is_mended_into_the_output_folder_with_a_note(design, tmp_path):
    eps = standard_episodes(design, seed=4)
    write_bag(tmp_path / "full.mcap", design, eps, chunk_size=8192)
    data = (tmp_path / "full.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(0.7 * len(data))])  # a killed recorder: no summary, a torn chunk
    before = hashlib.sha256(cut.read_bytes()).hexdigest()
    kept = recover(cut, tmp_path / "reference.mcap")
    assert 0 < kept
    result = analyze_bags([cut], tmp_path / "out")
    assert hashlib.sha256(cut.read_bytes()).hexdigest() == before  # the input is never modified
    assert (tmp_path / "out" / "recovered" / "cut.mcap").exists()
    (note,) = [n for n in result["notes"] if "unfinished bag" in n]
    assert "cut.mcap" in note and f"{kept} messages kept" in note
    assert result["table1"] and result["episodes"]
    assert "mended" in (tmp_path / "out" / "report.md").read_text()
    analyze_bags([cut], tmp_path / "out")  # a second run replaces its own mended copy


def test_bag_directories_are_analysed_and_a_killed_one_is_mended(design, tmp_path):
    eps = standard_episodes(design, seed=4)
    write_bag(tmp_path / "file.mcap", design, eps, chunk_size=8192)
    write_bag(tmp_path / "full", design, eps, chunk_size=8192, writer=BagDirWriter)
    as_file = analyze_bags([tmp_path / "file.mcap"], tmp_path / "o1")
    as_dir = analyze_bags([tmp_path / "full"], tmp_path / "o2")  # read through its metadata.yaml
    assert as_dir["table1"] == as_file["table1"] and as_dir["table2"] == as_file["table2"]
    assert {r["bag"] for r in as_dir["episodes"]} == {"full"}
    # a killed recorder's bag: no metadata.yaml yet, the MCAP cut inside a chunk
    killed = tmp_path / "killed"
    killed.mkdir()
    data = (tmp_path / "full" / "full_0.mcap").read_bytes()
    (killed / "killed_0.mcap").write_bytes(data[: int(0.7 * len(data))])
    kept = recover_bag(killed, tmp_path / "reference")
    result = analyze_bags([killed], tmp_path / "out")
    assert sorted(p.name for p in killed.iterdir()) == ["killed_0.mcap"]  # the input is never modified
    assert (tmp_path / "out" / "recovered" / "killed" / "metadata.yaml").exists()
    (note,) = [n for n in result["notes"] if "unfinished bag" in n]
    assert str(killed) in note and f"{kept} messages kept" in note and "recover_bag" in note
    assert result["episodes"] and result["table1"]
    analyze_bags([killed], tmp_path / "out")  # a second run replaces its own mended copy


def test_bad_input_exits_2_naming_the_file_without_a_traceback(design, tmp_path, capsys):
    missing = tmp_path / "nope.mcap"
    assert main([str(missing), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert str(missing) in err and "no such file" in err
    text = tmp_path / "notes.mcap"
    text.write_text("not a bag\n")
    assert main([str(text), "--out", str(tmp_path / "o")]) == 2
    assert f"{text}: not an MCAP file" in capsys.readouterr().err
    empty = tmp_path / "empty.mcap"  # a valid MCAP without the episode topic
    bag = BagWriter(empty)
    bag.add_topic("/tentacle/joint_states", "sensor_msgs/msg/JointState", contract.TOPICS["joint_states"].qos)
    bag.close()
    assert main([str(empty), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "empty.mcap" in err and "no episode" in err
    assert main([str(empty), "--out", str(tmp_path / "o"), "--design", str(text)]) == 2
    assert "--design" in capsys.readouterr().err
    assert main(["--out", str(tmp_path / "o")]) == 2  # argparse: BAG is required
    # the installed console script: same message, exit code 2, no traceback
    env = {k: v for k, v in os.environ.items() if k != "_ROS_WHEELS_BOOTSTRAP_COMPLETE"}
    proc = subprocess.run([str(Path(sys.prefix) / "bin" / "tentacle-analyze"), str(text), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=60, env=env)
    assert proc.returncode == 2 and f"{text}: not an MCAP file" in proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    # the analysis is pure: a whole run imports no rclpy
    write_bag(tmp_path / "ok.mcap", design, standard_episodes(design)[:2])
    code = ("import sys; from tentacle_policy.analyze import main; rc = main(sys.argv[1:]); "
            "assert 'rclpy' not in sys.modules, 'rclpy imported'; sys.exit(rc)")
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path / "ok.mcap"), "--out", str(tmp_path / "o4")],
                          capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr
    assert "Table II" in proc.stdout


# --- a real recording ---------------------------------------------------------------------------
NS = "/tentacle"


def test_a_recorded_sim_rollout_shows_the_sims_noise(ros, launch, tmp_path, design):
    """3 episodes x 30 steps of 50 ms sent to the sim node (angle noise σ), recorded, analysed.

    Each step waits until the sim shows the command (so the last sample before the next
    command shows it too), hence (b) joint error = mean |N(0, σ)| = σ √(2/π); the end
    effector carries no noise, so its (b) error is the model's round-off.
    """
    from geometry_msgs.msg import Point
    from rclpy.duration import Duration
    from sensor_msgs.msg import JointState
    from tentacle_interfaces.msg import Episode

    from tentacle_ros.convert import winch_command

    sigma = 0.002
    sim = launch("tentacle_sim", "sim_node", "--ros-args", "-r", f"__ns:={NS}", "-p", f"angle_noise_std:={sigma}",
                 "-p", "publish_rate:=100.0", "-p", "seed:=3")
    recorder = launch("tentacle_policy", "recorder", "--ros-args", "-r", f"__ns:={NS}",
                      "-p", f"output_dir:={tmp_path}", "-p", "bag_name:=sim")
    node = ros.node
    cmd_pub = node.create_publisher(JointState, f"{NS}/winch_commands", contract.qos_profile("winch_commands"))
    ep_pub = node.create_publisher(Episode, f"{NS}/episode", contract.qos_profile("episode"))
    latest = {}  # the last joint_states the test received
    node.create_subscription(JointState, f"{NS}/joint_states", lambda m: latest.__setitem__("js", m),
                             contract.qos_profile("joint_states"))

    def wait(condition, what, timeout=30):
        def check():
            assert sim.alive(), f"sim node exited:\n{sim.output()}"
            assert recorder.alive(), f"recorder exited:\n{recorder.output()}"
            return condition()
        ros.wait_for(check, timeout, what)

    wait(lambda: cmd_pub.get_subscription_count() >= 2 and ep_pub.get_subscription_count() >= 1 and latest,
         "the sim and the recorder to subscribe")
    for topic in ("winch_commands", "episode", "joint_states", "winch_states", "end_effector"):
        wait(lambda: f"{NS}/{topic}: 1 publisher(s) matched" in recorder.output(), f"the recorder matching {topic}")
    wait(lambda: "design 'paper_initial'" in recorder.output(), "the recorder recording the design")

    rng = np.random.default_rng(11)
    goal = (0.25, 0.12)
    tips = {}  # episode id -> the model's tip at its last command, m
    sent = {}  # episode id -> its commands (30, 2), rad
    previous = np.asarray(solve(design, np.zeros(2)).joint_angles)
    for e in range(3):
        closed = e == 1
        start = Episode(id=e + 1, event=Episode.EVENT_START, stamp=node.get_clock().now().to_msg(),
                        goal=Point(x=goal[0], y=goal[1]), closed_loop=closed, policy_id=POLICY)
        ep_pub.publish(start)
        sent[e + 1] = []
        for _ in range(30):
            while True:  # consecutive states 10 σ apart: seeing the new one cannot be the old one
                c = rng.uniform(0.2, 1.6, 2)
                expected = np.asarray(solve(design, c).joint_angles)
                if np.abs(expected - previous).max() > 0.05 and not solve(design, c).saturated:
                    break
            t_sent = time.monotonic()
            cmd_pub.publish(winch_command(c, stamp=node.get_clock().now().to_msg()))
            wait(lambda: np.abs(np.asarray(latest["js"].position) - expected).max() < 10 * sigma,
                 "the sim to show the command")
            time.sleep(max(0.0, 0.05 - (time.monotonic() - t_sent)))  # pacing the 50 ms step
            previous = expected
            sent[e + 1].append(c)
        tip = tips[e + 1] = end_effector(previous, design.link_lengths)
        end = Episode(id=e + 1, event=Episode.EVENT_END, stamp=node.get_clock().now().to_msg(),
                      goal=start.goal, closed_loop=closed, policy_id=POLICY, outcome=Episode.OUTCOME_REACHED,
                      final_distance=float(np.linalg.norm(tip - goal)))
        ep_pub.publish(end)
    end_ns = end.stamp.sec * 10**9 + end.stamp.nanosec
    wait(lambda: latest["js"].header.stamp.sec * 10**9 + latest["js"].header.stamp.nanosec > end_ns,
         "a joint_states sample after the last END")
    assert cmd_pub.wait_for_all_acked(Duration(seconds=10)) and ep_pub.wait_for_all_acked(Duration(seconds=10))
    assert recorder.stop(signal.SIGINT) == 0, recorder.log_path.read_text()

    result = analyze_bags([tmp_path / "sim"], tmp_path / "out")  # the recorder's bag directory
    assert [(r["episode_id"], r["mode"], r["outcome"]) for r in result["episodes"]] == [
        (1, "open", "reached"), (2, "closed", "reached"), (3, "open", "reached")]
    rows = {(r["mode"], r["kind"]): r for r in result["table2"]}
    same = [rows[("open", "same_commands")], rows[("closed", "same_commands")]]
    assert [r["n"] for r in same] == [2, 1]
    # mean |N(0, σ)| = σ √(2/π); 90 steps x 3 joints: the mean's relative std is 4.6 %, so 15 % is 3.3 std
    half_normal = sigma * math.sqrt(2 / math.pi)
    pooled = sum(r["n"] * r["joint_error_rad"] for r in same) / 3  # every episode has 30 steps
    assert pooled == pytest.approx(half_normal, rel=0.15), same
    for r in same:  # per mode: 60 and 30 steps, 15 % is 2.6 and 1.9 std; 30 % is over 3.7
        assert r["joint_error_rad"] == pytest.approx(half_normal, rel=0.30), r
        assert r["end_effector_error_mm"] < 1e-6, r  # no position noise: the sim's tip is the model's
    # (a) compares with the model at noisy winch readings: that noise ε_A adds, through the
    # chain's gain J = ∂θ_J/∂θ_A (a piecewise constant matrix), to the camera's ε_J, so joint j
    # errs by N(0, σ²(1 + ‖J_j‖²)): a mean of σ √(2/π) mean_j √(1 + ‖J_j‖²), larger than (b)
    for mode, episodes in (("open", (1, 3)), ("closed", (2,))):
        c = np.concatenate([np.array(sent[e]) for e in episodes])
        h = 1e-5
        gain = np.stack([(np.asarray(solve(design, c + h * u).joint_angles)
                          - np.asarray(solve(design, c - h * u).joint_angles)) / (2 * h) for u in np.eye(2)], -1)
        expected_a = half_normal * np.sqrt(1 + (gain ** 2).sum(-1)).mean()
        # ~5 samples per step x 3 joints: the mean's relative std is under 4 %, 15 % is over 3.7 std
        assert rows[(mode, "measured_winch")]["joint_error_rad"] == pytest.approx(expected_a, rel=0.15), mode
    pooled_a = sum(rows[(m, "measured_winch")]["n"] * rows[(m, "measured_winch")]["joint_error_rad"]
                   for m in ("open", "closed")) / 3
    assert pooled_a > pooled
    # the sim publishes the state of the next tick (100 Hz) after a command: a few ms
    for lag in result["lag_s"].values():
        assert 0.0 <= lag <= 0.05, result["lag_s"]
    # the final distance from the recorded tip is the model's at the last command
    for r in result["episodes"]:
        assert r["final_distance_mm"] == pytest.approx(1e3 * float(np.linalg.norm(tips[r["episode_id"]] - goal)),
                                                       abs=1e-6)
    assert not [n for n in result["notes"] if "mismatch" in n or "published" in n], result["notes"]
    for name in ("report.md", "table1.csv", "table2.csv", "episodes.csv", "rollout.png"):
        assert (tmp_path / "out" / name).exists()

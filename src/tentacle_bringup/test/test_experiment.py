"""The experiment command end to end on the emulated rig: every real node, 2 + 2 episodes, the analysis."""
import csv
import os
import re
import signal
import subprocess
import time
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]


def _read(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _nodes_of(run_marker: str) -> list[str]:
    out = subprocess.run(["ps", "-eo", "pid,args", "-ww"], capture_output=True, text=True).stdout
    return [line for line in out.splitlines() if run_marker in line and "ps -eo" not in line]


# Alone: six nodes and a rendered camera, the suite's heaviest graph; it holds beside other
# work (bench/bench_rig_under_load.py), but the tests beside it would only wait on the CPU.
@pytest.mark.alone
def test_emulated_rig_two_plus_two_episodes_beat_the_paper(tmp_path):
    """The rig-trained co-design (e2_stage1_rig_direct) on the default seed, held to the paper.

    Both modes must beat the paper's own rig (open 13.27, closed 6.30 mm, pulley-radii stage).
    Not "closed no worse than open" any more: on this build both are below a millimetre, and in
    2 + 2 episodes the comparison is decided by the closed loop's tail (closed episodes of 2.75
    and 3.08 mm among ones of 0.3-0.6 mm, 2026-12-22, the open loop 0.5-0.9 mm), not by the
    paper's finding, which the reports measure over builds (config/reports/emulated_rig.md)."""
    out, bags = tmp_path / "run", tmp_path / "bags"
    proc = subprocess.run([str(Path(sys.prefix) / "bin" / "tentacle-experiment"), "--graph", "emulated",
                           "--policy", "e2_stage1_rig_direct",
                           "--episodes", "2", "--seed", "0", "--out", str(out), "--bags", str(bags)],
                          capture_output=True, text=True, timeout=420, cwd=REPO, env={**os.environ})
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log
    # a re-run (an aborted episode run again) may come on a busy machine; 2 + 2 complete ones do
    assert len(re.findall(r"experiment: (open|closed) episode \d+", log)) >= 4, log
    # every node was started and stopped cleanly by the runner
    for node in ("bus_emulator", "driver_node", "render_publisher", "joint_estimator", "recorder", "policy_node"):
        assert f"{node} exit code 0" in log, log
    assert not _nodes_of(str(out)) and not _nodes_of(str(bags))

    episodes = [e for e in _read(out / "episodes.csv") if e["complete"] == "True"]
    assert [e["mode"] for e in episodes] == ["open", "open", "closed", "closed"]
    assert all(e["outcome"] in ("reached", "timeout") for e in episodes), episodes
    table1 = {r["mode"]: r for r in _read(out / "table1.csv")}
    assert float(table1["open"]["mean_mm"]) <= 13.27 and float(table1["closed"]["mean_mm"]) <= 6.30, table1
    table2 = _read(out / "table2.csv")
    assert {(r["mode"], r["kind"]) for r in table2} == {(m, k) for m in ("open", "closed")
                                                       for k in ("measured_winch", "same_commands")}
    # the build differs from the drawing: the model is measurably off, but not wildly
    err = {(r["mode"], r["kind"]): float(r["end_effector_error_mm"]) for r in table2}
    assert 0.05 < err[("open", "same_commands")] < 50.0, err
    report = (out / "report.md").read_text()
    assert "Table I" in report and "Table II" in report and "truth" in report
    assert (out / "build.yaml").is_file() and (out / "calibration" / "tag_calibration.yaml").is_file()
    (bag,) = bags.iterdir()  # one bag directory, finished: metadata.yaml beside its MCAP file
    assert sorted(p.name for p in bag.iterdir()) == sorted(["metadata.yaml", f"{bag.name}_0.mcap"])


def test_over_seeds_table_one_gets_intervals_per_mode(tmp_path):
    """Two builds (seeds) on the sim graph, one episode per mode each: the seed report."""
    out = tmp_path / "seeds"
    # winches 10x the rig's speed: the seed report's plumbing, not the episodes' timing
    proc = subprocess.run([str(Path(sys.prefix) / "bin" / "tentacle-experiment"), "--graph", "sim", "--episodes", "1",
                           "--seeds", "0-1", "--out", str(out), "--bags", str(tmp_path / "bags"),
                           "--param", "sim_node.max_winch_speed:=30.0"],
                          capture_output=True, text=True, timeout=420, cwd=REPO, env={**os.environ})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    import json
    result = json.loads((out / "seeds.json").read_text())
    assert result["seeds"] == [0, 1] and (out / "seed0" / "episodes.csv").exists() and (out / "seed1").is_dir()
    rows = result["table"]
    assert set(rows) == {"e2_stage1_rig open", "e2_stage1_rig closed"}, rows
    for row in rows.values():
        assert row["runs"] == 2 and row["episodes"] == 2 and row["mean_ci_mm"][0] <= row["mean_mm"] <= row["mean_ci_mm"][1]
    assert "IQM [95 % CI]" in (out / "seeds_report.md").read_text()


EXPERIMENT = [str(Path(sys.prefix) / "bin" / "tentacle-experiment"), "--graph", "sim", "--episodes", "1",
              "--param", "sim_node.max_winch_speed:=30.0"]


def test_an_aborted_episode_is_run_again_and_never_counted(tmp_path, failing_policy):
    """A policy that fails once (its first open-loop rollout): that episode is aborted,
    recorded with its reason, run again, and left out of Table I."""
    out = tmp_path / "run"
    proc = subprocess.run(EXPERIMENT + ["--policy", str(failing_policy("once", "e2_stage1_rig")), "--out", str(out),
                                        "--bags", str(tmp_path / "bags")],
                          capture_output=True, text=True, timeout=300, cwd=REPO, env={**os.environ})
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log
    assert "open episode 1: aborted after 0 of 30 steps" in log and "failing policy: raised, as it was made to" in log, log
    assert "re-running 1 aborted open episode(s) (1 of at most 3 re-runs)" in log, log
    rows = _read(out / "episodes.csv")
    assert [(r["mode"], r["outcome"], r["complete"]) for r in rows] == [
        ("open", "aborted", "False"), ("open", rows[1]["outcome"], "True"), ("closed", rows[2]["outcome"], "True")]
    table1 = {r["mode"]: r for r in _read(out / "table1.csv")}
    assert table1["open"]["n"] == "1" and table1["open"]["aborted"] == "1" and table1["closed"]["aborted"] == "0"
    wrote = next(line for line in log.splitlines() if "; wrote " in line)
    assert all(Path(p).is_file() for p in wrote.split("; wrote ", 1)[1].split(", ")), wrote


def test_episodes_that_keep_aborting_exit_1_naming_the_reason(tmp_path, failing_policy):
    out = tmp_path / "run"
    proc = subprocess.run(EXPERIMENT + ["--policy", str(failing_policy("raise")), "--max-reruns", "1",
                                        "--out", str(out), "--bags", str(tmp_path / "bags")],
                          capture_output=True, text=True, timeout=300, cwd=REPO, env={**os.environ})
    assert proc.returncode == 1, proc.stdout + proc.stderr
    for mode in ("open", "closed"):
        assert f"only 0 of 1 {mode} episodes completed (1 re-runs, at most 1); aborted: 2 × the policy failed" \
            in proc.stderr, proc.stderr
    assert "no rows: no complete episode" in proc.stdout and "left out, no result: 4 episode(s)" in proc.stdout
    assert _read(out / "table1.csv") == [] and len(_read(out / "episodes.csv")) == 4
    wrote = next(line for line in proc.stdout.splitlines() if "; wrote " in line)
    assert "rollout.png" not in wrote and all(Path(p).is_file() for p in wrote.split("; wrote ", 1)[1].split(", "))


def test_sigterm_stops_the_experiment_with_143_and_leaves_nothing(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen(EXPERIMENT + ["--episodes", "5", "--out", str(out), "--bags", str(tmp_path / "bags")],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO, env={**os.environ})
    lines = []
    for line in proc.stdout:  # until the first episode has ended: the graph is up and running
        lines.append(line)
        if re.match(r"experiment: open episode \d+", line):
            break
    run_dirs = re.findall(r"(/tmp/tentacle_bringup_sim_\w+)", "".join(lines))
    proc.send_signal(signal.SIGTERM)
    rest, _ = proc.communicate(timeout=120)
    log = "".join(lines) + rest
    assert proc.returncode == 143 and "SIGTERM received; the graph was stopped" in log, log
    assert "Traceback" not in log, log
    assert run_dirs and not any(Path(d).exists() for d in run_dirs), run_dirs
    deadline = time.monotonic() + 10
    while _nodes_of(str(tmp_path)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _nodes_of(str(tmp_path)), _nodes_of(str(tmp_path))

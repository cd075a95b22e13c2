"""The experiment command end to end on the emulated rig: every real node, 2 + 2 episodes, the analysis."""
import csv
import os
import subprocess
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


# Alone: beside a CPU-bound test the emulated rig aborts episodes (issue 22: its bus emulator
# answers at the pace of its physics, and the driver gives a servo up after 3 missed reads).
@pytest.mark.alone
def test_emulated_rig_two_plus_two_episodes_closed_loop_no_worse(tmp_path):
    """The default policy (e2_stage1_rig, trained to close the loop) on the default seed."""
    out, bags = tmp_path / "run", tmp_path / "bags"
    proc = subprocess.run([str(Path(sys.prefix) / "bin" / "tentacle-experiment"), "--graph", "emulated",
                           "--episodes", "2", "--seed", "0", "--out", str(out), "--bags", str(bags)],
                          capture_output=True, text=True, timeout=420, cwd=REPO, env={**os.environ})
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log
    assert log.count("experiment: episode ") == 4, log
    # every node was started and stopped cleanly by the runner
    for node in ("bus_emulator", "driver_node", "render_publisher", "joint_estimator", "recorder", "policy_node"):
        assert f"{node} exit code 0" in log, log
    assert not _nodes_of(str(out)) and not _nodes_of(str(bags))

    episodes = _read(out / "episodes.csv")
    assert [e["mode"] for e in episodes] == ["open", "open", "closed", "closed"]
    assert all(e["outcome"] in ("reached", "timeout") for e in episodes), episodes
    table1 = {r["mode"]: r for r in _read(out / "table1.csv")}
    # the paper's finding: closing the loop on the camera corrects part of the build's error
    assert float(table1["closed"]["mean_mm"]) <= float(table1["open"]["mean_mm"]), table1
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

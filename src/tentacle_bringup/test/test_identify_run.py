"""Excitation run -> identify -> identified.yaml, through the real commands on the sim graph.

The sim node is the exact model of the design it is given, so identification from its bag
must return the drawing itself (to the solver's precision) and name the winch-radius gauge
as not identifiable. The recovery of a perturbed build and the graceful degradation on
hysteresis are tested without ROS in tentacle_policy/test/test_identify.py; the emulated
rig's figures are the `identify` command's (README of tentacle_policy).
"""
import csv
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml
from tentacle_model import TendonDesign

REPO = Path(__file__).resolve().parents[3]
BIN = Path(sys.prefix) / "bin"
DESIGN = REPO / "config" / "designs" / "e2_stage1_rig.yaml"


def _run(args, timeout):
    proc = subprocess.run([str(BIN / args[0]), *args[1:]], capture_output=True, text=True, timeout=timeout,
                          cwd=REPO, env={**os.environ})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout + proc.stderr


def test_an_excitation_bag_identifies_the_sim_nodes_design(tmp_path):
    out, bags = tmp_path / "run", tmp_path / "bags"
    # winches 10x the rig's speed: each of the 123 steps still settles by the policy node's rule
    # (settle_time_s unchanged, so identify finds as many settled samples), in half the time
    log = _run(["tentacle-experiment", "--graph", "sim", "--excitation", "--episodes", "1", "--out", str(out),
                "--bags", str(bags), "--param", "sim_node.max_winch_speed:=30.0"], timeout=400)
    assert re.search(r"experiment: excitation episode \d+: (reached|timeout) after (\d+) of \2 steps", log), log
    with open(out / "table2.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["mode"] for r in rows} == {"excitation"}  # in Table II, and not in Table I:
    with open(out / "table1.csv", newline="") as fh:
        assert list(csv.DictReader(fh)) == []
    (bag,) = bags.iterdir()

    fit = tmp_path / "fit"
    log = _run(["identify", str(bag), "--design", str(DESIGN), "--out", str(fit), "--bootstrap", "3"], timeout=300)
    identified = TendonDesign.from_yaml(fit / "identified.yaml")  # loads and validates
    drawing = TendonDesign.from_yaml(DESIGN)
    assert np.abs(identified.flexion_radii - drawing.flexion_radii).max() < 1e-6
    assert np.abs(identified.pre_elongation - drawing.pre_elongation).max() < 1e-6
    assert np.array_equal(identified.winch_radii, drawing.winch_radii)  # the gauge, held
    meta = yaml.safe_load((fit / "identified.yaml").read_text())["meta"]
    # one sample per step of 123; a fixed-period step on the sim graph may hold no camera sample
    assert meta["source_bags"] == [str(bag)] and meta["samples"] >= 80, log
    assert max(meta["residuals_after"]["joint_rms_rad"]) < 1e-4
    report = (fit / "report.md").read_text()
    assert "Rank 15 of 17" in report and report.count("null direction") == 2 and "R^A[1]" in report
    assert (fit / "residuals.png").stat().st_size > 0 and (fit / "singular_values.png").stat().st_size > 0

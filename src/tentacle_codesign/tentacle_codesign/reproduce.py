"""``tentacle-codesign reproduce DIR``: re-run one recorded training run and say whether it matches bit for bit.

A run directory (``train`` writes it; a report's sweep holds one per goal and method) records
everything its result depends on: ``config.json`` (the RunConfig, seed and torch thread count
included) and the design file it names. This re-trains that configuration in a scratch
directory and compares, exactly:

* every tensor of the saved policy (``policy.pt``: actor, critic, log-std, observation
  statistics), with ``torch.equal``;
* the evaluation in ``metrics.json`` (final distances, returns) and the environment steps.

A match is the claim "same config + seed (+ threads) -> same numbers" checked; a mismatch
names the first item that differs. Wall times are not compared.
"""
from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import torch

from .training import Run, RunConfig

COMPARED_METRICS = ("env_steps", "updates", "evaluation")


def pick_run(directory: str | Path, name: str | None = None) -> Path:
    """The run directory to reproduce: ``directory`` itself when it holds config.json, else its
    sub-directory ``name`` (a report's sweep), else (no name) its first sub-run in name order."""
    directory = Path(directory)
    if name is None and (directory / "config.json").is_file():
        return directory
    runs = sorted(p.parent for p in directory.glob("*/config.json"))
    if name is not None:
        chosen = directory / name
        if not (chosen / "config.json").is_file():
            raise ValueError(f"--run: {chosen} is not a run directory (no config.json); runs here: "
                             f"{[p.name for p in runs]}")
        return chosen
    if not runs:
        raise ValueError(f"DIR: {directory} holds no training run (no config.json in it or its sub-directories)")
    return runs[0]


def _differences(a, b, where: str) -> list[str]:
    """Paths at which two JSON values differ (floats compared exactly; NaN equals NaN)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{where}.{k}: only in {'the record' if k in a else 'the re-run'}")
            else:
                out += _differences(a[k], b[k], f"{where}.{k}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{where}: {len(a)} entries recorded, {len(b)} re-run"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _differences(x, y, f"{where}[{i}]")]
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return []
    return [] if a == b else [f"{where}: recorded {a!r}, re-run {b!r}"]


def compare(recorded: Path, rerun: Path) -> list[str]:
    """Every difference between two finished run directories' policies and metrics (empty: a match)."""
    out = []
    p0 = torch.load(recorded / "policy.pt", map_location="cpu", weights_only=False)["agent"]
    p1 = torch.load(rerun / "policy.pt", map_location="cpu", weights_only=False)["agent"]
    for key in sorted(set(p0) | set(p1)):
        if key not in p0 or key not in p1 or not torch.equal(p0[key], p1[key]):
            diff = "" if key not in p0 or key not in p1 else \
                f" (max |Δ| {float((p0[key].double() - p1[key].double()).abs().max()):.3g})"
            out.append(f"policy.pt: tensor {key} differs{diff}")
    m0 = json.loads((recorded / "metrics.json").read_text())
    m1 = json.loads((rerun / "metrics.json").read_text())
    for key in COMPARED_METRICS:
        out += _differences(m0.get(key), m1.get(key), f"metrics.{key}")
    return out


def reproduce(directory: str | Path, name: str | None = None, scratch: str | Path | None = None,
              log=print) -> tuple[Path, list[str]]:
    """Re-train the recorded run and compare; returns (the recorded run, its differences)."""
    recorded = pick_run(directory, name)
    for f in ("config.json", "metrics.json", "policy.pt"):
        if not (recorded / f).is_file():
            raise ValueError(f"DIR: {recorded} has no {f}: reproduce a finished run")
    config = RunConfig.from_dict(json.loads((recorded / "config.json").read_text()))
    with tempfile.TemporaryDirectory(prefix="reproduce_", dir=scratch) as tmp:
        log(f"reproduce: {recorded} (method {config.method}, seed {config.seed}, threads {config.threads}, "
            f"{config.budget_steps:,} steps)")
        Run(config, Path(tmp) / "run", log=lambda s: None).train()
        return recorded, compare(recorded, Path(tmp) / "run")

"""A sweep of training runs (E1's goals × methods), each ``tentacle-codesign train`` (or, for an
outer method of the registry, its own command: ``cmaes``, baseline (c)) in its own process:
local worker processes by default, Ray tasks on a cluster when given its address.

Either way a run's files land in ``RUN_DIR/NAME`` and its configuration and output in
``RUN_DIR/configs/NAME.{yaml,log}``; a finished run (same configuration) is reused and an
interrupted one resumed from its checkpoint when the sweep is repeated.

On Ray, a task needs no shared filesystem: it receives the run's configuration, the design
file it names (when that path is relative, at the same relative path) and any interrupted
run directory, trains in a scratch directory of the worker, and returns the run directory
as a tar archive, which the driver unpacks into ``RUN_DIR/NAME``. Each worker node needs
this package installed in the Python that Ray runs (the same venv, for a local instance).
One CPU is requested per task (training uses one torch thread).
"""
from __future__ import annotations

import dataclasses
import io
import json
import subprocess
import sys
import tarfile
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import yaml

from . import registry
from .training import RunConfig, same_config


@dataclasses.dataclass
class Job:
    """One run of a sweep: ``tentacle-codesign COMMAND --config FILE`` with ``config`` as FILE.

    ``command`` is "train" (a :class:`RunConfig` mapping) or an outer method's name, its command
    (``cmaes``, baseline (c): run fields plus ``cmaes:``); :meth:`of` picks it by the method."""

    command: str
    config: dict

    def __post_init__(self):
        if self.command != "train" and self.command not in registry.names("outer"):
            raise ValueError(f"sweep job: command must be 'train' or an outer method's "
                             f"{registry.names('outer')}, got {self.command!r}")
        # parse now: a bad configuration fails before anything runs
        RunConfig.from_dict(self.config) if self.command == "train" else self.outer.parse(self.config)
        self.config = json.loads(json.dumps(self.config))

    @classmethod
    def train(cls, config: RunConfig) -> "Job":
        return cls("train", config.to_dict())

    @classmethod
    def of(cls, config: dict) -> "Job":
        """The job of a run config mapping, by its ``method``: ``train`` (the resolved RunConfig) for
        an inner method, the method's own command for an outer one."""
        spec = registry.get(config.get("method"))
        return cls.train(RunConfig.from_dict(config)) if spec.kind == "inner" else cls(spec.name, config)

    @property
    def outer(self):
        """The outer method's class (:class:`~tentacle_codesign.method.OuterLoop`) of a non-train job."""
        return registry.get(self.command, kind="outer").cls

    @property
    def design(self) -> str:
        return str(self.config["design"])

    def finished(self, out: Path) -> bool | None:
        """None: no finished run in ``out``; True: one of this configuration; False: another."""
        record = out / ("metrics.json" if self.command == "train" else self.outer.record)
        if not record.exists():
            return None
        stored = json.loads(record.read_text())
        if self.command == "train":
            return same_config(stored["config"], RunConfig.from_dict(self.config))
        return self.outer.same_run(stored, self.config)

    def argv(self, config_path: Path, out: Path) -> list[str]:
        resume = ["--resume"] if self.command == "train" and (out / "checkpoint.pt").exists() else []
        return [sys.executable, "-m", "tentacle_codesign.cli", self.command, "--config", str(config_path),
                "--run-dir", str(out)] + resume  # the config carries its torch thread count


def _tar(directory: Path) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        if directory.exists():
            tar.add(directory, arcname=".")
    return buf.getvalue()


def _untar(data: bytes, directory: Path) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(directory, filter="data")


def train_in_scratch(name: str, job: Job, design_yaml: str, previous: bytes) -> tuple[int, str, bytes]:
    """Train one run in a scratch directory (the body of a Ray task; see the module docstring).

    Returns (exit code, the command's output, tar of the run directory)."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        if not Path(job.design).is_absolute():
            (root / job.design).parent.mkdir(parents=True, exist_ok=True)
            (root / job.design).write_text(design_yaml)
        (root / "config.yaml").write_text(yaml.safe_dump(job.config, sort_keys=False))
        out = root / name
        if previous:
            _untar(previous, out)
        proc = subprocess.run(job.argv(root / "config.yaml", out), capture_output=True, text=True, cwd=root)
        return proc.returncode, proc.stdout + proc.stderr, _tar(out)


def run_sweep(runs: dict[str, Job], run_dir: Path, jobs: int = 1, log=print,
              ray_address: str | None = None) -> dict[str, dict]:
    """Train every run of ``runs`` (name -> :class:`Job`) into ``run_dir/name``.

    Args:
        jobs: local processes at once (ignored on Ray: the cluster's CPUs decide).
        ray_address: a Ray cluster's address (``ray.init(address=...)``), or None for local processes.
    Returns:
        name -> the run's metrics.json.
    """
    if int(jobs) < 1:
        raise ValueError(f"--jobs: must be >= 1, got {jobs}")
    (run_dir / "configs").mkdir(parents=True, exist_ok=True)
    pending, results = [], {}

    def record(name: str, rc: int, message: str) -> None:
        results[name] = rc
        log(f"{name}: {'ok' if rc == 0 else 'FAILED'} ({message})")

    for name, job in runs.items():
        done = job.finished(run_dir / name)
        if done is None:
            (run_dir / "configs" / f"{name}.yaml").write_text(yaml.safe_dump(job.config, sort_keys=False))
            pending.append(name)
        elif done:
            record(name, 0, "reused")
        else:
            record(name, 2, f"{run_dir / name} holds a finished run with a different configuration")

    def finished(name: str, rc: int, output: str) -> None:
        (run_dir / "configs" / f"{name}.log").write_text(output)
        record(name, rc, (output.strip().splitlines() or ["done"])[-1])

    if ray_address is None:
        def local(name: str):
            proc = subprocess.run(runs[name].argv(run_dir / "configs" / f"{name}.yaml", run_dir / name),
                                  capture_output=True, text=True)
            return name, proc.returncode, proc.stdout + proc.stderr
        with ThreadPoolExecutor(max_workers=int(jobs)) as pool:
            for name, rc, output in pool.map(local, pending):
                finished(name, rc, output)
    elif pending:
        _run_on_ray(runs, pending, run_dir, ray_address, finished, log)
    failed = [name for name, rc in results.items() if rc != 0]
    if failed:
        raise RuntimeError(f"sweep: {len(failed)} run(s) failed: {failed}; see {run_dir}/configs/*.log")
    return {name: json.loads((run_dir / name / "metrics.json").read_text()) for name in runs}


def _run_on_ray(runs, pending, run_dir: Path, address: str, finished, log) -> None:
    try:
        import ray
    except ImportError:
        raise ValueError("--ray: the ray package is not installed in this Python") from None
    ray.init(address=address, log_to_driver=False)
    try:
        task = ray.remote(num_cpus=1)(train_in_scratch)
        refs = {}
        for name in pending:
            job = runs[name]
            refs[task.remote(name, job, Path(job.design).read_text(), _tar(run_dir / name))] = name
        log(f"ray: {len(refs)} run(s) submitted to {address}")
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            name = refs.pop(done[0])
            rc, output, archive = ray.get(done[0])
            _untar(archive, run_dir / name)
            finished(name, rc, output)
    finally:
        ray.shutdown()

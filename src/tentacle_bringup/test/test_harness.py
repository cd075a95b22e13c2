"""The test harness itself (the root conftest.py): parallel workers are isolated, and a test
marked ``alone`` has the machine to itself.

Runs pytest on fabricated tests in a subprocess with two xdist workers, as ./test does.
"""
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[3]

TESTS = textwrap.dedent('''
    import json, os, time
    import pytest

    def _log(name):
        start = time.monotonic()
        time.sleep(0.6)
        out = os.path.join(os.environ["HARNESS_OUT"], f"{name}.json")
        open(out, "w").write(json.dumps({"start": start, "end": time.monotonic(),
                                   "domain": os.environ["ROS_DOMAIN_ID"], "home": os.environ["TENTAMORPH_HOME"],
                                   "worker": os.environ.get("PYTEST_XDIST_WORKER")}))

    @pytest.mark.alone
    def test_alone():
        _log("alone")

    @pytest.mark.parametrize("k", range(6))
    def test_shared(k):
        _log(f"shared{k}")
''')


def test_workers_are_isolated_and_an_alone_test_runs_by_itself(tmp_path):
    case = tmp_path / "case"
    case.mkdir()
    (case / "conftest.py").write_text((REPO / "conftest.py").read_text())
    (case / "test_fabricated.py").write_text(TESTS)
    base = tmp_path / "out"
    base.mkdir()
    # a pytest of its own: not this run's locks, domain or home (it would wait for this very test)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("TENTAMORPH_", "PYTEST_", "ROS_DOMAIN_ID"))}
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-n", "2",
                           "--dist", "worksteal", str(case)],
                          capture_output=True, text=True, timeout=180, cwd=case, env={**env, "HARNESS_OUT": str(base)})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    runs = {p.stem: json.loads(p.read_text()) for p in base.glob("*.json")}
    assert len(runs) == 7, sorted(runs)
    shared = [r for name, r in runs.items() if name != "alone"]
    # two workers really ran side by side, each in its own ROS domain and TENTAMORPH_HOME
    assert {r["worker"] for r in shared} == {"gw0", "gw1"}
    for key in ("domain", "home"):
        by_worker = {r["worker"]: r[key] for r in runs.values()}
        assert len(set(by_worker.values())) == 2, by_worker
    assert any(a["start"] < b["end"] and b["start"] < a["end"] for a in shared for b in shared if a is not b)
    # ... but nothing overlapped the alone test (the first collected: without the lock the other
    # worker would run shared tests meanwhile)
    alone = runs["alone"]
    assert not [r for r in shared if r["start"] < alone["end"] and alone["start"] < r["end"]]

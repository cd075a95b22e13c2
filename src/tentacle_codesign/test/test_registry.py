"""The method registry (tentacle_codesign.registry): a method registered from this file, its
class and config dataclass and nothing else, trains through the CLI with its own config section;
the CLI's choices and the experiments' key lists follow the table; the shipped methods' run
configurations keep the fields and the order that recorded runs hold.

The CLI runs in this process (``cli.main``): a registration here is not seen by a subprocess.
"""
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from tentacle_model import TendonDesign
from tentacle_codesign import experiments, registry
from tentacle_codesign.cli import main
from tentacle_codesign.direct import DirectMethod
from tentacle_codesign.method import FixedDesign, OuterLoop
from tentacle_codesign.reproduce import compare
from tentacle_codesign.sweep import Job
from tentacle_codesign.training import RunConfig

REPO = Path(__file__).resolve().parents[3]
PAPER_DESIGN = REPO / "config" / "designs" / "paper_initial.yaml"


@dataclasses.dataclass
class ToyConfig:
    """The toy's one setting: every band's pre-elongation raised by ``stretch`` (m, >= 0)."""

    stretch: float = 0.0

    def __post_init__(self):
        if not (math.isfinite(self.stretch) and self.stretch >= 0):
            raise ValueError(f"toy.stretch: must be finite and >= 0 (m), got {self.stretch!r}")


class ToyMethod(FixedDesign):
    """PPO on the base design with its bands stretched by ``toy.stretch``; the design never moves."""

    name = "toy"

    def __init__(self, config, space, base, ppo_config):
        stretched = base.with_changes(pre_elongation=base.pre_elongation + config.toy.stretch)
        super().__init__(config, space, stretched, ppo_config)


class ToyCodesign(DirectMethod):
    """Direct co-design under another name and section: a co-design method for E2's lists."""

    name = "toyco"


@dataclasses.dataclass
class RoundsConfig:
    rounds: int = 1


class ToyOuter(OuterLoop):
    """An outer loop that writes its configuration as its record."""

    name, record = "toyouter", "toyouter.json"

    @staticmethod
    def parse(config):
        if int((config.get("toyouter") or {}).get("rounds", 1)) < 1:
            raise ValueError("toyouter.rounds: must be an integer >= 1")
        return config

    @staticmethod
    def run(config, run_dir, log=print):
        Path(run_dir).mkdir(parents=True, exist_ok=True)
        (Path(run_dir) / "toyouter.json").write_text(json.dumps(config))
        return config

    @staticmethod
    def same_run(stored, config):
        return stored == config


@pytest.fixture
def toys():
    """The three toys registered for one test, and gone afterwards."""
    specs = (registry.register(ToyMethod, ToyConfig, summary="the test's toy: a fixed design, bands stretched"),
             registry.register(ToyCodesign, ToyConfig, summary="the test's co-design toy", moves_design=True),
             registry.register(ToyOuter, RoundsConfig, kind="outer", summary="the test's outer loop"))
    yield specs
    for spec in specs:
        registry.unregister(spec.name)


def toy_config(tmp_path, name="toy.yaml", **changes) -> Path:
    cfg = {"method": "toy", "design": str(PAPER_DESIGN), "seed": 2, "num_envs": 8, "budget_steps": 192,
           "checkpoint_every": 1, "threads": 1, "free": ["flexion_radii"],
           "task": {"paper_goal": [0.13, 0.3], "horizon": 8, "max_step": 0.4},
           "ppo": {"num_steps": 8, "num_minibatches": 2, "update_epochs": 1, "hidden": [16, 16]},
           "toy": {"stretch": 0.002}, **changes}
    path = tmp_path / name
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_a_method_registered_here_trains_through_the_cli(tmp_path, toys, capsys):
    out = tmp_path / "toy"
    assert main(["train", "--config", str(toy_config(tmp_path)), "--run-dir", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["method"] == "toy" and metrics["updates"] == 3
    config = metrics["config"]
    assert config == json.loads((out / "config.json").read_text())
    assert config["toy"] == {"stretch": 0.002}
    # its section after the always-recorded ones; the co-design toy's is in its own runs only
    assert list(config)[:8] == ["method", "design", "task", "ppo", "direct", "morph", "toy", "stages"]
    assert "toyco" not in config
    # the section reached the method: the design is the base design, stretched
    paper = TendonDesign.from_yaml(PAPER_DESIGN)
    np.testing.assert_allclose(TendonDesign.from_yaml(out / "design.yaml").pre_elongation,
                               paper.pre_elongation + 0.002, rtol=0, atol=1e-15)

    # stop and resume with the section: the same run, bit for bit; another section value is another run
    split = tmp_path / "split"
    assert main(["train", "--config", str(toy_config(tmp_path)), "--run-dir", str(split), "--stop-after", "1"]) == 0
    other = toy_config(tmp_path, "other.yaml", toy={"stretch": 0.003})
    capsys.readouterr()
    assert main(["train", "--config", str(other), "--run-dir", str(split), "--resume"]) == 2
    assert "differs in ['toy']" in capsys.readouterr().err
    assert main(["train", "--config", str(toy_config(tmp_path)), "--run-dir", str(split), "--resume"]) == 0
    assert compare(out, split) == []


@pytest.mark.parametrize("changes, message", [
    ({"toy": {"stretch": -0.001}}, "toy.stretch: must be finite and >= 0 (m), got -0.001"),
    ({"toy": {"strech": 0.001}}, "toy: unknown field(s) ['strech']"),
    ({"toy": [0.001]}, "toy: must be a mapping of ToyConfig's fields"),
    ({"method": "fixed"}, "toy: the config section of method 'toy'; this run's method is 'fixed'"),
    ({"method": "toyouter"}, "method: 'toyouter' is an outer loop over training runs"),
    ({"method": "nope"}, "method: must be one of ('fixed', 'direct', 'morph', 'toy', 'toyco'), got 'nope'"),
])
def test_a_bad_section_is_refused_naming_the_field(tmp_path, toys, capsys, changes, message):
    code = main(["train", "--config", str(toy_config(tmp_path, **changes)), "--run-dir", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err, err
    assert not (tmp_path / "x").exists()


def _help(capsys, *argv) -> str:
    """The command's --help, its whitespace runs made single spaces (argparse wraps lines)."""
    with pytest.raises(SystemExit):
        main([*argv, "--help"])
    return " ".join(capsys.readouterr().out.split())


def test_cli_choices_and_experiment_keys_follow_the_registry(tmp_path, capsys):
    # the shipped table gives exactly the lists that were written out by hand before it
    assert "--method {fixed,direct,morph}" in _help(capsys, "train")
    assert "--method {direct,morph}" in _help(capsys, "experiment")
    assert "toyouter" not in _help(capsys)
    assert experiments.e1_keys() == {
        "experiment", "method", "baselines", "design", "free", "seed", "num_envs", "budget_steps", "threads",
        "checkpoint_every", "task", "ppo", "direct", "morph", "stages", "cmaes", "by_method", "bounds", "paper_goals",
        "paper_result_mm", "notes"}
    assert experiments.e2_keys() == {
        "experiment", "method", "design", "seed", "num_envs", "checkpoint_every", "task", "ppo", "direct", "stages",
        "morph", "bounds", "by_method", "stage1", "stage2", "paper_result_mm", "notes"}
    run_keys = ("design", "free", "seed", "num_envs", "budget_steps", "checkpoint_every", "task", "ppo", "direct",
                "morph", "stages", "bounds", "threads")
    assert experiments.run_keys() == run_keys
    assert registry.get("cmaes").kind == "outer" and registry.names("outer") == ("cmaes",)

    toy, toyco, toyouter = (registry.register(ToyMethod, ToyConfig, summary="stretched toy"),
                            registry.register(ToyCodesign, ToyConfig, summary="co-design toy", moves_design=True),
                            registry.register(ToyOuter, RoundsConfig, kind="outer", summary="outer toy"))
    try:
        train_help = _help(capsys, "train")
        assert "--method {fixed,direct,morph,toy,toyco}" in train_help and "toy: stretched toy" in train_help
        assert "--method {direct,morph,toyco}" in _help(capsys, "experiment")   # E2 co-designs
        assert "outer toy" in _help(capsys) and "toyouter: section" in _help(capsys, "toyouter")
        assert experiments.e1_keys() == experiments.E1_FIELDS | {"direct", "morph", "cmaes", "toy", "toyco", "toyouter"}
        assert experiments.e2_keys() == experiments.E2_FIELDS | {"direct", "morph", "toyco"}
        assert experiments.run_keys() == run_keys   # a new method's section goes to its own runs only

        cfg = {"direct": {"batch": 2}, "morph": {"alpha": 1.0}, "stages": {"refine_steps": 2},
               "toy": {"stretch": 0.001}, "toyco": {"stretch": 0.0}, "cmaes": {"popsize": 3}, "toyouter": {"rounds": 2}}
        assert list(experiments._method_data(cfg, "toy")) == ["direct", "morph", "toy", "method"]   # no stages
        assert list(experiments._method_data(cfg, "toyco")) == ["direct", "morph", "stages", "toyco", "method"]
        assert list(experiments._method_data(cfg, "toyouter")) == ["direct", "morph", "toyouter", "method"]

        e1 = {"experiment": "e1", "method": "direct", "baselines": ["toy", "toyouter", "cmaes"],
              "design": str(PAPER_DESIGN), "free": ["flexion_radii"], "paper_goals": [[0.13, 0.3]],
              "task": {"horizon": 8}, "toy": {"stretch": 0.001}, "toyouter": {"rounds": 2}, "cmaes": {"popsize": 3}}
        runs = experiments.e1_runs(e1)
        assert {name: job.command for name, job in runs.items()} == {
            "goal1_direct": "train", "goal1_toy": "train", "goal1_toyouter": "toyouter", "goal1_cmaes": "cmaes"}
        assert runs["goal1_toy"].config["toy"] == {"stretch": 0.001} and "toy" not in runs["goal1_direct"].config
        assert runs["goal1_toyouter"].argv(tmp_path / "c.yaml", tmp_path / "o")[2:4] == ["tentacle_codesign.cli",
                                                                                        "toyouter"]
        with pytest.raises(ValueError, match=r"toyouter.rounds: must be an integer >= 1"):
            experiments.e1_runs({**e1, "toyouter": {"rounds": 0}})   # a job parses its config first

        # an outer method's command runs its loop; the sweep sees its record
        path = tmp_path / "outer.yaml"
        path.write_text(yaml.safe_dump({"method": "toyouter", "toyouter": {"rounds": 2}}))
        assert main(["toyouter", "--config", str(path), "--run-dir", str(tmp_path / "o"), "--threads", "3"]) == 0
        record = {"method": "toyouter", "toyouter": {"rounds": 2}, "threads": 3}
        assert json.loads((tmp_path / "o" / "toyouter.json").read_text()) == record
        assert Job.of(record).finished(tmp_path / "o") is True and Job.of(record).finished(tmp_path / "p") is None
    finally:
        for spec in (toy, toyco, toyouter):
            registry.unregister(spec.name)
    assert "--method {fixed,direct,morph}" in _help(capsys, "train") and "toy" not in experiments.e1_keys()


def test_registration_errors_name_the_rule(toys):
    with pytest.raises(ValueError, match=r"method 'toy': already registered \(ToyMethod\)"):
        registry.register(ToyMethod)
    with pytest.raises(ValueError, match=r"method 'toy2': an inner method's class must subclass Method"):
        registry.register(type("Toy2", (OuterLoop,), {"name": "toy2"}))
    with pytest.raises(ValueError, match=r"method name \(Toy3.name\): must be lower-case"):
        registry.register(type("Toy3", (FixedDesign,), {"name": "Toy 3"}))
    with pytest.raises(ValueError, match=r"config section 'toy' is already method 'toy''s"):
        registry.register(type("Toy4", (FixedDesign,), {"name": "toy4"}), ToyConfig, section="toy")
    with pytest.raises(ValueError, match=r"kind must be one of \('inner', 'outer'\)"):
        registry.register(type("Toy5", (FixedDesign,), {"name": "toy5"}), kind="middle")
    assert "toy2" not in registry.names() and "toy4" not in registry.names()


def test_the_shipped_methods_keep_their_recorded_configuration():
    """Recorded runs are compared by their configuration (same_config, resume, a sweep's reuse):
    every method records direct's and morph's sections, in the order it always did."""
    order = ["method", "design", "task", "ppo", "direct", "morph", "stages", "free", "bounds", "seed", "budget_steps",
             "num_envs", "checkpoint_every", "eval_episodes", "threads", "fresh_eval_goals"]
    for method in ("fixed", "direct", "morph"):
        c = RunConfig.from_dict({"method": method, "design": "d.yaml", "task": {"goal": [0.3, 0.1]},
                                 "direct": {"batch": 3}, "morph": {"hidden": [8, 4]}})
        d = c.to_dict()
        assert list(d) == order, method
        assert d["direct"] == dataclasses.asdict(c.direct) and d["direct"]["batch"] == 3
        assert d["morph"]["hidden"] == [8, 4] and list(d["morph"])[:3] == ["alpha", "extract_every", "ee_scale"]
        assert RunConfig.from_dict(json.loads(json.dumps(d))).to_dict() == d
    with pytest.raises(ValueError, match=r"stages: .* method 'fixed' keeps it"):
        RunConfig.from_dict({"method": "fixed", "design": "d.yaml", "task": {"goal": [0.3, 0.1]},
                             "stages": {"refine_steps": 2}})
    with pytest.raises(ValueError, match=r"config: unknown field\(s\) \['cmaes'\]"):
        RunConfig.from_dict({"method": "fixed", "design": "d.yaml", "task": {"goal": [0.3, 0.1]}, "cmaes": {}})

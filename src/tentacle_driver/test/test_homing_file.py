"""The homing file: ~/home's zero offsets, kept outside the config and applied on top of it."""
import pytest
import yaml

from tentacle_driver import config


@pytest.fixture
def home(tmp_path, monkeypatch):
    monkeypatch.setenv("TENTAMORPH_HOME", str(tmp_path / "home"))
    return tmp_path / "home"


def test_homing_file_over_the_config(home):
    shipped = config.resolve(config.DEFAULT_CONFIG)
    text = shipped.read_text()
    cfg, found = config.load_homed(shipped)
    assert found is None and [w.zero_offset for w in cfg.winches] == [0, 0]
    path = config.save_homing(shipped, cfg, [1500, -6500])
    assert path == home / "driver" / "xm430_rig.homing.yaml"
    homed, found = config.load_homed(shipped)
    assert found == path and [w.zero_offset for w in homed.winches] == [1500, -6500]
    assert homed.with_zero_offsets([0, 0]) == cfg  # only the zero offsets come from the homing file
    assert shipped.read_text() == text


def test_a_bad_homing_file_names_itself_and_the_rule(home):
    shipped = config.resolve(config.DEFAULT_CONFIG)
    cfg = config.load(shipped)
    path = config.save_homing(shipped, cfg, [1, 2])
    data = yaml.safe_load(path.read_text())
    for edit, message in ((lambda d: d["winches"][1].update(id=7), r"servo IDs \[1, 7\] differ from the config's \[1, 2\]"),
                          (lambda d: d["winches"][0].update(zero_offset=1.5), r"winches\[0\].zero_offset: must be an integer"),
                          (lambda d: d.pop("winches"), "winches: must be a list of")):
        bad = yaml.safe_load(yaml.safe_dump(data))
        edit(bad)
        path.write_text(yaml.safe_dump(bad))
        with pytest.raises(config.ConfigError, match=message) as info:
            config.load_homed(shipped)
        assert str(path) in str(info.value)
    with pytest.raises(config.ConfigError, match="zero_offset: need 2 values, got 1"):
        config.save_homing(shipped, cfg, [1])


def test_resolve_names_the_parameter(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(config.ConfigError, match="^config: 'config/driver/none.yaml' not found"):
        config.resolve("config/driver/none.yaml")
    assert config.resolve_design("config/designs/paper_initial.yaml").is_file()

"""tentacle_model.paths: the one rule for finding shipped files and placing outputs."""
from pathlib import Path

import pytest

from tentacle_model.paths import (DESIGNS, POLICIES, InputNotFoundError, resolve_input, resolve_inputs, share_dir,
                                  user_output_dir)


def test_the_working_directory_comes_before_the_share(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    shipped = share_dir("tentacle_model") / "config" / "designs" / "paper_initial.yaml"
    assert resolve_input("config/designs/paper_initial.yaml", *DESIGNS) == shipped
    assert resolve_input("paper_initial.yaml", *DESIGNS) == shipped  # a bare name: also under subdir
    own = tmp_path / "config" / "designs" / "paper_initial.yaml"
    own.parent.mkdir(parents=True)
    own.write_text("mine")
    assert resolve_input("config/designs/paper_initial.yaml", *DESIGNS) == own
    assert resolve_input("paper_initial.yaml", *DESIGNS) == own
    assert resolve_input(str(shipped), *DESIGNS) == shipped  # absolute: as given


def test_accept_and_the_error_names_the_field_and_every_place(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "e2_stage1_rig").mkdir()  # no policy.json: not an artifact, the share's is taken
    found = resolve_input("e2_stage1_rig", *POLICIES, accept=lambda d: (d / "policy.json").is_file())
    assert found == share_dir("tentacle_policy") / "config" / "policies" / "e2_stage1_rig"
    with pytest.raises(InputNotFoundError) as info:
        resolve_input("nope.yaml", *DESIGNS, field="parameter design_file")
    message = str(info.value)
    assert message.startswith("parameter design_file: 'nope.yaml' not found")
    assert str(tmp_path / "nope.yaml") in message and str(share_dir("tentacle_model")) in message
    with pytest.raises(InputNotFoundError, match="--design: must name a file"):
        resolve_input("", *DESIGNS, field="--design")
    values = {"design": "paper_initial.yaml", "other": "x", "empty": ""}
    resolve_inputs(values, {"design": DESIGNS, "empty": DESIGNS}, "--{}")
    assert values == {"design": str(share_dir("tentacle_model") / "config/designs/paper_initial.yaml"),
                      "other": "x", "empty": ""}


def test_user_output_dir(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("TENTAMORPH_HOME", raising=False)
    monkeypatch.setenv("ROS_HOME", str(tmp_path / "ros"))
    assert user_output_dir("bags") == tmp_path / "bags" and user_output_dir("runs") == tmp_path / "runs"
    assert user_output_dir("driver") == tmp_path / "ros" / "tentamorph" / "driver"
    monkeypatch.delenv("ROS_HOME")
    assert user_output_dir("vision") == Path.home() / ".ros" / "tentamorph" / "vision"
    monkeypatch.setenv("TENTAMORPH_HOME", str(tmp_path / "tm"))
    assert user_output_dir("vision") == tmp_path / "tm" / "vision"
    assert not (tmp_path / "tm").exists()  # a place, not created
    with pytest.raises(ValueError, match="kind: must be one of"):
        user_output_dir("share")


def test_every_named_default_is_shipped_where_its_kind_says(tmp_path, monkeypatch):
    # The default file names are spelled once, in tentacle_model.paths; each names a shipped file.
    import json

    from tentacle_model import paths

    monkeypatch.chdir(tmp_path)  # found in the share, not in a working directory that happens to hold it
    for kind, name in ((paths.DESIGNS, paths.DESIGN_FILE), (paths.VISION, paths.CAMERA_INFO_FILE),
                       (paths.VISION, paths.TAGS_FILE), (paths.VISION, paths.BOARD_FILE),
                       (paths.VISION, paths.TAG_CALIBRATION_FILE), (paths.DRIVER, paths.DRIVER_FILE),
                       (paths.EMULATION, paths.PHYSICAL_CHAIN_FILE)):
        path = paths.shipped(kind, name)
        assert path in vars(paths).values(), path  # it has its DEFAULT_* name
        assert resolve_input(path, *kind, accept=Path.is_file) == share_dir(kind[0]) / path
    shipped_policy = resolve_input("e2_stage1_rig", *POLICIES) / paths.POLICY_FILE
    assert json.loads(shipped_policy.read_text())["format"] == paths.POLICY_FORMAT

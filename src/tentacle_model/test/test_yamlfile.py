"""tentacle_model.yamlfile: the rig's one YAML reader, one line naming the file and the problem."""
import pytest

from tentacle_model.yamlfile import YamlFileError, read_yaml, read_yaml_mapping


class OwnError(ValueError):
    pass


@pytest.mark.parametrize("text, problem", [
    (b"a: [1\nb: 2\n", "not valid YAML: expected ',' or ']'"),
    (b"a:\n\t- 1\n", "not valid YAML: found character '\\t'"),
    (b"\xff\xfe\x00", "not a UTF-8 text file (invalid start byte at byte 0)"),
    (b"- 1\n- 2\n", "must be a mapping (key: value lines), got list"),
])
def test_every_problem_is_one_line_naming_what_and_the_file(tmp_path, text, problem):
    path = tmp_path / "f.yaml"
    path.write_bytes(text)
    with pytest.raises(OwnError) as info:  # the caller's own error type
        read_yaml_mapping(path, "tag map", OwnError)
    assert str(info.value).startswith(f"tag map {path}: {problem}") and "\n" not in str(info.value)


def test_a_missing_file_an_empty_one_and_the_default_error(tmp_path):
    with pytest.raises(YamlFileError, match=r"^\S+none.yaml: cannot read \(No such file or directory\)$"):
        read_yaml(tmp_path / "none.yaml")
    (tmp_path / "empty.yaml").write_text("# nothing\n")
    assert read_yaml(tmp_path / "empty.yaml") is None and read_yaml_mapping(tmp_path / "empty.yaml") == {}
    (tmp_path / "list.yaml").write_text("[1, 2]\n")
    assert read_yaml(tmp_path / "list.yaml") == [1, 2]  # only read_yaml_mapping insists on a mapping

"""Reading YAML files with one-line errors (PyYAML's own text spans several lines).

Every package's file readers use this, so a broken file always reads the same way, one line
naming the file and the problem:

- ``<what> <file>: cannot read (<reason>)``: missing, a directory, no permission;
- ``<what> <file>: not a UTF-8 text file (<reason> at byte B)``;
- ``<what> <file>: not valid YAML: <problem> at line L, column C (<context>)``;
- ``<what> <file>: must be a mapping (key: value lines), got <type>`` (:func:`read_yaml_mapping`).

``what`` says which file it is (``camera_info file``, ``config``); '' leaves it out. The
error type is the caller's (``error=``: a ConfigError, a DesignError, ...), so each reader
keeps raising the one exception its callers catch; by default :class:`YamlFileError`.
"""
from __future__ import annotations

from pathlib import Path

import yaml


class YamlFileError(ValueError):
    """A YAML file that cannot be used; the one-line message names the file and the problem."""


def yaml_error_text(exc: yaml.YAMLError) -> str:
    """``not valid YAML: <problem> at line L, column C`` on one line (no file name)."""
    problem = getattr(exc, "problem", None) or str(exc)
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    context = getattr(exc, "context", None)
    text = f"not valid YAML: {problem}{where}" + (f" ({context})" if context else "")
    return " ".join(text.split())


def _where(path: Path, what: str) -> str:
    return f"{what} {path}" if what else str(path)


def read_yaml(path: str | Path, what: str = "", error: type[Exception] = YamlFileError, os_error: bool = False):
    """The parsed YAML of the file ``path`` (None for an empty file).

    Raises ``error`` with one line naming ``what``, the path and the problem (module
    docstring) when the file cannot be read, is not UTF-8 text or is not valid YAML;
    ``os_error``: a file that cannot be read raises the OSError itself (for readers whose
    callers tell a missing file from a bad one, as TendonDesign.from_yaml's do).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        if os_error:
            raise
        raise error(f"{_where(path, what)}: cannot read ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise error(f"{_where(path, what)}: not a UTF-8 text file ({exc.reason} at byte {exc.start})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise error(f"{_where(path, what)}: {yaml_error_text(exc)}") from None


def read_yaml_mapping(path: str | Path, what: str = "", error: type[Exception] = YamlFileError) -> dict:
    """:func:`read_yaml` of a file that must hold a mapping; an empty file is ``{}``.

    Every config file of the rig is a mapping at its top level: a list or a bare value is
    ``error`` (``must be a mapping``) here, before any field is looked at.
    """
    data = read_yaml(path, what, error)
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise error(f"{_where(Path(path), what)}: must be a mapping (key: value lines), got "
                    f"{type(data).__name__}")
    return data

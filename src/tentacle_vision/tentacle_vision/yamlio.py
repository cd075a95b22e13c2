"""Reading a design file with this package's error style: one line naming the file.

The camera, tag map, tag calibration and board files are read by
:func:`tentacle_model.yamlfile.read_yaml_mapping`, the rig's one YAML reader; a design file
is the model's (:meth:`TendonDesign.from_yaml`, which lets OSError through), so here a
missing design file becomes the same one-line DesignError as every other problem.
"""
from __future__ import annotations

from pathlib import Path


def read_design(path: str | Path):
    """The :class:`tentacle_model.TendonDesign` of a design file; every problem (also a missing
    or unreadable file) is a DesignError (a ValueError) naming the file."""
    from tentacle_model import DesignError, TendonDesign

    try:
        return TendonDesign.from_yaml(path)
    except OSError as exc:
        raise DesignError(f"design file {path}: cannot read ({exc.strerror})") from None

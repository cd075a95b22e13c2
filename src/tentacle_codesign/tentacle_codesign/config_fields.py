"""The one check every config section's ``from_dict`` makes before building its dataclass."""
from __future__ import annotations

import dataclasses


def check_fields(cls, data: dict, section: str, known: set | None = None) -> None:
    """Raise ValueError naming ``section`` if ``data`` has a key that is not a field of ``cls``
    (or, given ``known``, not one of those keys: a mapping some fields of which are built apart)."""
    known = {f.name for f in dataclasses.fields(cls)} if known is None else set(known)
    unknown = [k for k in data if k not in known]
    if unknown:
        raise ValueError(f"{section}: unknown field(s) {unknown}; known fields are {sorted(known)}")

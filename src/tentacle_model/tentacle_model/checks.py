"""One range check for numbers in configuration: the rule in words, and the check itself.

A node parameter (:func:`tentacle_ros.params.declare`), an argument of a pure function or a
field of a config file that must be, say, "an integer >= 1" or "a finite number > 0 and <= 1"
is checked here, so every such error reads the same way: ``<field>: must be <rule>[ (<unit>)],
got <value>``. Pure Python (numpy integers count as integers; ``True`` does not).
"""
from __future__ import annotations

import math
from numbers import Integral, Real

KIND_WORDS = {int: "an integer", float: "a finite number"}


def _text(x) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def number_rule(kind: type = float, minimum=None, maximum=None, positive: bool = False) -> str:
    """The rule in words, e.g. ``a finite number > 0 and <= 1000`` or ``an integer >= 1``."""
    bounds = ([f">= {_text(minimum)}"] if minimum is not None else []) + (["> 0"] if positive else []) \
        + ([f"<= {_text(maximum)}"] if maximum is not None else [])
    return " ".join([KIND_WORDS[kind], " and ".join(bounds)]) if bounds else KIND_WORDS[kind]


def number_fits(value, kind: type = float, minimum=None, maximum=None, positive: bool = False) -> bool:
    """Whether ``value`` is a ``kind`` (int: an integer; float: any real number) that is finite
    and inside the bounds (``minimum``/``maximum`` inclusive, ``positive``: > 0)."""
    if isinstance(value, bool) or not isinstance(value, Integral if kind is int else Real):
        return False
    return (math.isfinite(value) and (minimum is None or value >= minimum)
            and (maximum is None or value <= maximum) and (not positive or value > 0))


def check_number(field: str, value, kind: type = float, *, minimum=None, maximum=None, positive: bool = False,
                 unit: str = "", error: type[Exception] = ValueError):
    """``value`` as a ``kind`` if it follows the rule, else ``error`` naming the field, the rule
    (in the unit ``unit``, SI) and the value, e.g. ``levels: must be an integer >= 1, got 0``."""
    if not number_fits(value, kind, minimum, maximum, positive):
        rule = number_rule(kind, minimum, maximum, positive)
        raise error(f"{field}: must be {rule}{f' ({unit})' if unit else ''}, got {value!r}")
    return kind(value)

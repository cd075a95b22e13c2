"""Declaring a node's parameters: one call documents, declares and checks each one.

Every node of the workspace declares each of its parameters with :func:`declare`, which
gives it a ``rcl_interfaces/ParameterDescriptor`` with

* ``description``: what it is, with its unit (SI) when it has one;
* ``additional_constraints``: the rule its value must follow, in words (``> 0 and <= 1000``);
* ``floating_point_range`` / ``integer_range``: the range, where it has two ends;
* ``read_only``: every node here reads its parameters once, when it is constructed, so a
  later change would be ignored (and for a port, a design or a servo ID, unsafe):
  ``set_parameters`` is refused;
* ``dynamic_typing``: ``-p rate:=100`` (an integer) is as good as ``100.0``; the type is
  checked here instead, with a message that names the parameter.

The value (``-p name:=value``, ``--params-file FILE.yaml``, else the default) is checked at
once: a bad one raises :class:`ParameterError` naming the parameter, the rule and the value,
which :func:`tentacle_ros.node_main.spin_node` prints as one line (exit code 1).
Imports rclpy: only node modules use it.
"""
from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterException
from tentacle_model.checks import KIND_WORDS, number_fits, number_rule

_TYPE_WORDS = {bool: "true or false", str: "a string", **KIND_WORDS}


class ParameterError(ValueError):
    """A node parameter breaks its rule; the message names the parameter, the rule and the value."""


def declare(node, name: str, default, description: str, *, unit: str = "", minimum=None, maximum=None,
            positive: bool = False, item_type: type | None = None):
    """Declare the read-only parameter ``name`` of ``node`` and return its checked value.

    Parameters
    ----------
    node : rclpy.node.Node
        The node, in its ``__init__``.
    name : str
        Parameter name.
    default : bool | int | float | str | list
        Value when neither ``-p`` nor a params file sets one. Its type is the parameter's:
        a float parameter also takes an integer (returned as a float); a list parameter is a
        list of ``item_type`` (default: the type of ``default[0]``).
    description : str
        What it is, for ``describe_parameters``; must not be empty.
    unit : str
        SI unit of a number (``'Hz'``, ``'rad/s'``, ``'s'``), appended to the description.
    minimum, maximum : int or float, optional
        Inclusive bounds of a number (or of each item of a number list).
    positive : bool
        The number must be > 0.
    item_type : type, optional
        Item type (bool, int, float, str) of a list parameter whose default is empty.

    Returns
    -------
    bool | int | float | str | list
        The value, of the parameter's type.

    Raises
    ------
    ParameterError
        The value breaks the rule (wrong type, out of range).
    """
    if not description:
        raise ValueError(f"{name}: a parameter needs a description")
    kind = _kind(default)
    if kind is list:
        item_type = item_type or (_kind(default[0]) if len(default) else None)
        if item_type not in _TYPE_WORDS:
            raise ValueError(f"{name}: a list parameter needs item_type (bool, int, float or str)")
    rule = _rule(kind, item_type, minimum, maximum, positive)
    descriptor = ParameterDescriptor(description=f"{description} [{unit}]" if unit else description,
                                     additional_constraints=rule, read_only=True, dynamic_typing=True)
    number = item_type if kind is list else kind
    if number in (int, float) and minimum is not None and maximum is not None:
        if number is float:
            descriptor.floating_point_range = [FloatingPointRange(from_value=float(minimum), to_value=float(maximum))]
        else:
            descriptor.integer_range = [IntegerRange(from_value=int(minimum), to_value=int(maximum), step=1)]
    try:
        value = node.declare_parameter(name, default, descriptor).value
    except ParameterException:
        # rclpy refused a double outside the descriptor's range (its own wording, without the
        # rule): read the value without the range, to refuse it below with the rule
        value = node.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True)).value
    if kind is list:
        ok = isinstance(value, list) and all(_fits(v, item_type, minimum, maximum, positive) for v in value)
    else:
        ok = _fits(value, kind, minimum, maximum, positive)
    if not ok:
        raise ParameterError(f"{name}: must be {rule}{f' ({unit})' if unit else ''}, got {value!r}")
    if kind is float:
        return float(value)
    if kind is list and item_type is float:
        return [float(v) for v in value]
    return value


def _kind(value) -> type:
    for kind in (bool, int, float, str, list):  # bool before int: True is an int
        if isinstance(value, kind):
            return kind
    raise ValueError(f"parameter default {value!r}: must be a bool, int, float, str or list")


def _fits(value, kind, minimum, maximum, positive) -> bool:
    if kind is bool or kind is str:
        return isinstance(value, kind)
    return number_fits(value, kind, minimum, maximum, positive)


def _rule(kind, item_type, minimum, maximum, positive) -> str:
    """The rule in words, e.g. 'a finite number > 0 and <= 1000' (numbers: tentacle_model.checks)."""
    one = item_type if kind is list else kind
    words = number_rule(one, minimum, maximum, positive) if one in (int, float) else _TYPE_WORDS[one]
    return f"a list, each item {words}" if kind is list else words

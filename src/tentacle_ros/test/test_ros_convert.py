"""Model <-> message conversions and the checks a winch command passes before it may move anything."""
import math

import numpy as np
import pytest

from tentacle_model import DesignError
from tentacle_model.commands import CommandError, clamp_to_limits, parse_winch_command
from tentacle_ros.convert import design_from_msg, design_to_msg, joint_state, winch_command
from tentacle_model.sampling import random_design


def test_design_round_trip_is_exact(paper_design):
    msg = design_to_msg(paper_design, "paper_initial")
    assert (msg.name, msg.digest) == ("paper_initial", paper_design.digest())
    assert (msg.num_winches, msg.num_joints) == (2, 3)
    # row-major: row 2 of R^F follows row 1
    assert list(msg.flexion_radii) == [0.005, 0.005, 0.005, 0.005, 0.01, 0.02]
    assert list(msg.joint_limits[:2]) == paper_design.joint_limits[0].tolist()
    assert design_from_msg(msg) == paper_design
    rng = np.random.default_rng(3)
    for m, n in ((1, 1), (3, 5), (4, 2)):
        d = random_design(rng, m, n)
        back = design_from_msg(design_to_msg(d))
        assert back == d and back.digest() == d.digest()


@pytest.mark.parametrize("change, field", [
    (dict(flexion_radii=[0.005] * 5), "flexion_radii"),
    (dict(winch_limits=[0.0, 1.0, 2.0]), "winch_limits"),
    (dict(stiffness=-1.0), "stiffness"),
    (dict(extension_radius=math.nan), "extension_radius"),
    (dict(link_lengths=[0.1, 0.0, 0.1]), "link_lengths"),
    (dict(joint_limits=[1.0, -1.0] * 3), "joint_limits"),
    (dict(num_joints=0), "num_joints"),
    (dict(digest="0" * 64), "digest"),
])
def test_bad_design_messages_name_the_field(paper_design, change, field):
    msg = design_to_msg(paper_design)
    for key, value in change.items():
        setattr(msg, key, value)
    if "digest" not in change:
        msg.digest = ""  # an empty digest is not checked: the field's own rule must fire
    with pytest.raises(DesignError, match=f"^{field}"):
        design_from_msg(msg)


def test_commands_by_position_or_by_name():
    assert parse_winch_command([], [0.5, -1.0], 2).tolist() == [0.5, -1.0]
    assert parse_winch_command(["winch_2", "winch_1"], [2.0, 1.0], 2).tolist() == [1.0, 2.0]
    angles = parse_winch_command(["winch_1", "winch_2", "winch_3"], np.array([1, 2, 3.0]), 3)
    assert angles.dtype == np.float64 and angles.tolist() == [1, 2, 3]


@pytest.mark.parametrize("names, positions, rule", [
    ([], [0.1], "position must have 2 values"),
    ([], [0.1, 0.2, 0.3], "position must have 2 values"),
    (["winch_1", "winch_3"], [0.1, 0.2], "name must list"),
    (["winch_1", "winch_1"], [0.1, 0.2], "name must list"),
    (["winch_1"], [0.1], "name must list"),
    (["winch_1", "winch_2"], [0.1], "name has 2 entries but position has 1"),
    (["winch_1", "winch_2"], [0.1, math.nan], "winch_2 is not finite"),
    ([], [math.inf, 0.0], "winch_1 is not finite"),
])
def test_bad_commands_are_refused_with_the_rule(names, positions, rule):
    with pytest.raises(CommandError, match=rule):
        parse_winch_command(names, positions, 2)


def test_clamp_to_limits_reports_what_it_clipped(paper_design):
    lim = paper_design.winch_limits
    clamped, which = clamp_to_limits(np.array([1.0, 10.0]), lim)
    assert clamped.tolist() == [1.0, lim[1, 1]] and which == [1]
    clamped, which = clamp_to_limits(np.array([-7.0, -7.0]), lim)
    assert clamped.tolist() == lim[:, 0].tolist() and which == [0, 1]
    assert clamp_to_limits(np.array([0.0, 0.0]), lim)[1] == []


def test_message_builders():
    cmd = winch_command([1, 2.5])
    assert list(cmd.name) == ["winch_1", "winch_2"] and list(cmd.position) == [1.0, 2.5]
    assert parse_winch_command(cmd.name, cmd.position, 2).tolist() == [1.0, 2.5]
    js = joint_state(cmd.header.stamp, ["joint_1"], [0.1], velocity=[0.2], effort=[0.3])
    assert (list(js.position), list(js.velocity), list(js.effort)) == ([0.1], [0.2], [0.3])
    assert list(joint_state(cmd.header.stamp, ["a"], [1.0]).effort) == []

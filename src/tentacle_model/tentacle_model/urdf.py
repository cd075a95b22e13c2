"""A URDF of a design (pure: text in, text out), and a check of a URDF against a design.

The robot: links ``base``, ``link_1``..``link_N`` and ``tip`` (the frames of
:mod:`tentacle_model.frames`), revolute joints ``joint_1``..``joint_N`` about z (the
names of ``joint_states``, :func:`tentacle_model.names.joint_names`) and a fixed
``tip_joint``. Joint j sits at the end of link j - 1 (at the base origin for j = 1), so
its origin is (L_{j-1}, 0, 0) in its parent; its limits are the design's joint_limits.

The joints are passive (tendons drive them, nothing drives a joint alone), but URDF
requires ``effort`` and ``velocity`` on a revolute joint: ``effort`` is the largest
torque the joint's elastic extension tendon exerts within the limits,
k · R^e · max |R^e θ + l_pre| over θ in [lower, upper] (N m); ``velocity`` is a nominal
bound for display and planning tools (:data:`JOINT_VELOCITY`, rad/s).

Visuals are for display only: a box per link (its length L_j along x, centred on the
link), a cylinder at each joint and a small sphere at the tip.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from .design import TendonDesign
from .frames import BASE_FRAME, TIP_FRAME, link_frame
from .names import joint_names

ROBOT_NAME = "tentacle"
TIP_JOINT = "tip_joint"
JOINT_VELOCITY = 10.0  # rad/s: nominal, no joint has a rated speed
LINK_WIDTH = 0.02  # m, display size of a link's box across the chain
LINK_HEIGHT = 0.01  # m, display size of a link's box along z
#: Tolerance of :func:`check_urdf` on lengths (m) and angles (rad): a URDF prints numbers
#: with repr(), so a true copy agrees far below this.
TOLERANCE = 1e-9


class UrdfError(ValueError):
    """A URDF that is not the design's; the message names the element and the rule."""


def joint_effort(design: TendonDesign) -> np.ndarray:
    """(N,) largest elastic-tendon torque of each joint within its limits, N m."""
    stretch = design.extension_radius * design.joint_limits + design.pre_elongation[:, None]
    return design.stiffness * design.extension_radius * np.abs(stretch).max(axis=1)


def _xyz(x: float, y: float = 0.0, z: float = 0.0) -> str:
    return f"{x!r} {y!r} {z!r}"


#: Display colours (r, g, b, a), defined once at the robot level and used by name.
MATERIALS = {"mount": "0.3 0.3 0.3 1.0", "link": "0.2 0.4 1.0 1.0", "joint": "0.1 0.1 0.1 1.0",
             "tip": "0.9 0.1 0.1 1.0"}


def _visual(parent: ET.Element, shape: str, size: dict, xyz: str, material: str) -> None:
    visual = ET.SubElement(parent, "visual")
    ET.SubElement(visual, "origin", xyz=xyz, rpy="0.0 0.0 0.0")
    geometry = ET.SubElement(visual, "geometry")
    ET.SubElement(geometry, shape, {k: str(v) for k, v in size.items()})
    ET.SubElement(visual, "material", name=material)


def design_urdf(design: TendonDesign, name: str = ROBOT_NAME) -> str:
    """The URDF (XML text) of ``design``; see the module docstring for its contents."""
    lengths = design.link_lengths.tolist()
    robot = ET.Element("robot", name=name)
    for material, rgba in MATERIALS.items():
        ET.SubElement(ET.SubElement(robot, "material", name=material), "color", rgba=rgba)
    base = ET.SubElement(robot, "link", name=BASE_FRAME)
    # the mount block behind joint 1, where the winches sit
    _visual(base, "box", {"size": _xyz(0.04, 0.06, 0.02)}, _xyz(-0.02), "mount")
    for j, length in enumerate(lengths):
        link = ET.SubElement(robot, "link", name=link_frame(j + 1))
        _visual(link, "box", {"size": _xyz(length, LINK_WIDTH, LINK_HEIGHT)}, _xyz(length / 2), "link")
        _visual(link, "cylinder", {"radius": 0.6 * LINK_WIDTH, "length": 1.2 * LINK_HEIGHT}, _xyz(0.0),
                "joint")
    tip = ET.SubElement(robot, "link", name=TIP_FRAME)
    _visual(tip, "sphere", {"radius": 0.008}, _xyz(0.0), "tip")

    effort = joint_effort(design).tolist()
    parents = [BASE_FRAME] + [link_frame(j + 1) for j in range(design.num_joints)]
    for j, joint_name in enumerate(joint_names(design.num_joints)):
        joint = ET.SubElement(robot, "joint", name=joint_name, type="revolute")
        ET.SubElement(joint, "parent", link=parents[j])
        ET.SubElement(joint, "child", link=link_frame(j + 1))
        ET.SubElement(joint, "origin", xyz=_xyz(lengths[j - 1] if j else 0.0), rpy="0.0 0.0 0.0")
        ET.SubElement(joint, "axis", xyz="0 0 1")
        lower, upper = design.joint_limits[j].tolist()
        ET.SubElement(joint, "limit", lower=repr(lower), upper=repr(upper), effort=repr(effort[j]),
                      velocity=repr(JOINT_VELOCITY))
    joint = ET.SubElement(robot, "joint", name=TIP_JOINT, type="fixed")
    ET.SubElement(joint, "parent", link=parents[-1])
    ET.SubElement(joint, "child", link=TIP_FRAME)
    ET.SubElement(joint, "origin", xyz=_xyz(lengths[-1]), rpy="0.0 0.0 0.0")
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def _numbers(element: ET.Element, attribute: str, where: str, count: int) -> list[float]:
    text = element.get(attribute)
    try:
        values = [float(v) for v in (text or "").split()]
    except ValueError:
        values = []
    if len(values) != count:
        raise UrdfError(f"{where}: {attribute} must be {count} number(s), got {text!r}")
    return values


def _expect(where: str, got, want) -> None:
    if not np.allclose(got, want, rtol=0, atol=TOLERANCE):
        raise UrdfError(f"{where}: must be {want} for this design, got {got}")


def check_urdf(urdf: str, design: TendonDesign) -> None:
    """Check that ``urdf`` describes ``design``'s chain.

    Checked: the links ``base``, ``link_1``..``link_N``, ``tip``; for each joint j its
    name, type revolute, parent and child, origin (L_{j-1}, 0, 0) m with no rotation, axis
    (0, 0, 1) and limits lower/upper (rad) equal to the design's; the fixed ``tip_joint``
    at (L_N, 0, 0). Visuals and effort/velocity are not checked.

    Raises
    ------
    UrdfError
        Naming the first element that differs and what it must be.
    """
    try:
        robot = ET.fromstring(urdf)
    except ET.ParseError as exc:
        raise UrdfError(f"urdf: not well-formed XML ({exc})") from None
    if robot.tag != "robot":
        raise UrdfError(f"urdf: the root element must be <robot>, got <{robot.tag}>")
    n, lengths = design.num_joints, design.link_lengths
    links = [e.get("name") for e in robot.findall("link")]
    want_links = [BASE_FRAME] + [link_frame(j + 1) for j in range(n)] + [TIP_FRAME]
    if sorted(links) != sorted(want_links):
        raise UrdfError(f"links: must be {want_links} (any order), got {links}")
    joints = {e.get("name"): e for e in robot.findall("joint")}
    want_joints = joint_names(n) + [TIP_JOINT]
    if sorted(joints) != sorted(want_joints):
        raise UrdfError(f"joints: must be {want_joints} (any order), got {list(joints)}")
    for j, name in enumerate(want_joints):
        joint, where = joints[name], f"joint {name}"
        parent = BASE_FRAME if j == 0 else link_frame(j)
        child = TIP_FRAME if j == n else link_frame(j + 1)
        kind = "fixed" if j == n else "revolute"
        if joint.get("type") != kind:
            raise UrdfError(f"{where}: type must be {kind}, got {joint.get('type')!r}")
        for tag, want in (("parent", parent), ("child", child)):
            found = joint.find(tag)
            if found is None or found.get("link") != want:
                got = None if found is None else found.get("link")
                raise UrdfError(f"{where}: {tag} link must be {want!r}, got {got!r}")
        origin = joint.find("origin")
        if origin is None:
            raise UrdfError(f"{where}: needs an <origin> (at the end of the previous link)")
        offset = float(lengths[j - 1]) if j else 0.0
        _expect(f"{where}: origin xyz (m)", _numbers(origin, "xyz", where + " origin", 3), [offset, 0.0, 0.0])
        _expect(f"{where}: origin rpy (rad)", _numbers(origin, "rpy", where + " origin", 3), [0.0, 0.0, 0.0])
        if kind == "fixed":
            continue
        axis, limit = joint.find("axis"), joint.find("limit")
        if axis is None or limit is None:
            raise UrdfError(f"{where}: needs an <axis> and a <limit>")
        _expect(f"{where}: axis", _numbers(axis, "xyz", where + " axis", 3), [0.0, 0.0, 1.0])
        lower, upper = design.joint_limits[j].tolist()
        _expect(f"{where}: limit lower (rad)", _numbers(limit, "lower", where + " limit", 1), [lower])
        _expect(f"{where}: limit upper (rad)", _numbers(limit, "upper", where + " limit", 1), [upper])

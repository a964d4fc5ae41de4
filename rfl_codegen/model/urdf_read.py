"""A small URDF reader: the ``<link>``/``<inertial>`` and ``<joint>`` elements the model needs, nothing else.

The standard library's XML parser reads the file; meshes, visuals, collisions, materials, transmissions
and Gazebo extensions are not looked at (so reading needs no mesh library: ``pip install rfl_codegen``
stays light).  The objects have the attributes the lowering in :mod:`rfl_codegen.model.urdf` reads:

* :class:`Link`: ``name``, ``inertial`` (``mass``, ``inertia`` 3x3, ``origin`` 4x4) or None;
* :class:`Joint`: ``name``, ``type``, ``parent``, ``child``, ``origin`` (4x4), ``axis`` (3, or None when
  the joint has no ``<axis>``), ``limit`` (``lower``, ``upper``, ``effort``, ``velocity``, each a float
  or None), ``dynamics`` (``damping``, ``friction``) or None, ``mimic`` (the joint it mimics) or None.

URDF's defaults apply: an ``<origin>`` without ``xyz`` or ``rpy`` is zero there, an ``<axis>`` without
``xyz`` is (1, 0, 0), ``rpy`` is R = Rz(yaw) Ry(pitch) Rx(roll).  What the format requires and the file
lacks (a joint's type, parent or child, a link's or joint's name) is refused naming the element.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from ..errors import SpecError
from .chain import rpy_matrix


@dataclass
class Inertial:
    mass: float | None
    inertia: np.ndarray | None  # 3x3 about the centre of mass, in the inertial frame
    origin: np.ndarray  # 4x4: the inertial frame in the link frame


@dataclass
class Link:
    name: str
    inertial: Inertial | None


@dataclass
class Limit:
    lower: float | None
    upper: float | None
    effort: float | None
    velocity: float | None


@dataclass
class Dynamics:
    damping: float | None
    friction: float | None


@dataclass
class Joint:
    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray | None
    limit: Limit | None
    dynamics: Dynamics | None
    mimic: str | None


@dataclass
class Model:
    name: str
    links: list[Link]
    joints: list[Joint]


def _floats(el, attr: str, default):
    text = None if el is None else el.get(attr)
    if text is None:
        return default
    vals = [float(x) for x in text.split()]  # counts and numbers were checked before (urdf._check_numeric_attributes)
    return vals[0] if isinstance(default, float) or default is None else np.array(vals)


def _origin(el) -> np.ndarray:
    T = np.eye(4)
    if el is None:
        return T
    T[:3, :3] = rpy_matrix(_floats(el, "rpy", np.zeros(3)))
    T[:3, 3] = _floats(el, "xyz", np.zeros(3))
    return T


def _inertial(el) -> Inertial | None:
    if el is None:
        return None
    m = el.find("mass")
    i = el.find("inertia")
    inertia = None
    if i is not None:
        v = {k: _floats(i, k, 0.0) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        inertia = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]],
                            [v["ixz"], v["iyz"], v["izz"]]])
    return Inertial(mass=_floats(m, "value", None) if m is not None else None, inertia=inertia,
                    origin=_origin(el.find("origin")))


def _required(source: str, el, what: str, attr: str) -> str:
    v = el.get(attr) if el is not None else None
    if v is None:
        raise SpecError(source, what, f"missing {attr!r}" if el is not None else "missing element")
    return v


def read_urdf(source: str, root: ET.Element) -> Model:
    """The model of the parsed URDF document ``root`` (a ``<robot>`` element) of file ``source``."""
    if root.tag != "robot":
        raise SpecError(source, "", f"malformed URDF: the root element is <{root.tag}>, not <robot>")
    links = []
    for el in root.findall("link"):
        links.append(Link(name=el.get("name", ""), inertial=_inertial(el.find("inertial"))))
    joints = []
    for el in root.findall("joint"):
        name = el.get("name", "")
        where = f"joint {name}"
        jtype = _required(source, el, where, "type")
        parent = _required(source, el.find("parent"), f"{where}.parent", "link")
        child = _required(source, el.find("child"), f"{where}.child", "link")
        ax = el.find("axis")
        lim = el.find("limit")
        dyn = el.find("dynamics")
        mim = el.find("mimic")
        joints.append(Joint(
            name=name, type=jtype, parent=parent, child=child, origin=_origin(el.find("origin")),
            axis=None if ax is None else _floats(ax, "xyz", np.array([1.0, 0.0, 0.0])),
            limit=None if lim is None else Limit(*(_floats(lim, k, None) for k in ("lower", "upper", "effort",
                                                                                   "velocity"))),
            dynamics=None if dyn is None else Dynamics(_floats(dyn, "damping", None), _floats(dyn, "friction", None)),
            mimic=None if mim is None else _required(source, mim, f"{where}.mimic", "joint")))
    return Model(name=root.get("name", ""), links=links, joints=joints)


__all__ = ["Dynamics", "Inertial", "Joint", "Limit", "Link", "Model", "read_urdf"]

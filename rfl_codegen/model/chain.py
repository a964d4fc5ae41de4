"""Lower every kinematics convention to one shape: fixed pre-transform,
motion about/along a unit axis, fixed post-transform.

Link frame i = frame(i-1) * pre_i * motion_i(q_i) * post_i.  Standard DH puts
the motion first (``pre = I``), modified DH last (``post = I``), a general
placement is ``pre = xyz/rpy``, ``post = I``.  Angles that are multiples of
pi/2 (to 1e-12) get exact sines and cosines, so that DH twists of +-90 deg
yield structural zeros and ones in the symbolic dynamics instead of 6e-17.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .spec import JointSpec, RobotSpec


def exact_cos_sin(angle: float) -> tuple[float, float]:
    """cos and sin, exact at multiples of pi/2."""
    k = angle / (math.pi / 2)
    kr = round(k)
    if abs(k - kr) < 1e-12:
        return [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)][kr % 4]
    return math.cos(angle), math.sin(angle)


def rot_x(a: float) -> np.ndarray:
    c, s = exact_cos_sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = exact_cos_sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = exact_cos_sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_matrix(rpy) -> np.ndarray:
    """URDF convention: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    return rot_z(y) @ rot_y(p) @ rot_x(r)


def transform(R: np.ndarray, p) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


@dataclass(frozen=True)
class ChainJoint:
    """A joint lowered to (pre, axis, post) with the link's mass properties."""

    name: str
    revolute: bool
    pre: np.ndarray  # 4x4
    axis: np.ndarray  # unit 3-vector in the frame after pre
    post: np.ndarray  # 4x4
    mass: float
    com: np.ndarray  # 3, link frame
    inertia: np.ndarray  # 3x3 about COM, link frame axes
    viscous: float
    coulomb: float


@dataclass(frozen=True)
class Chain:
    name: str
    gravity: np.ndarray
    joints: tuple[ChainJoint, ...]

    @property
    def n(self) -> int:
        return len(self.joints)


def _lower(j: JointSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    k = j.kinematics
    z = np.array([0.0, 0.0, 1.0])
    if k.kind == "dh":
        # Rz(theta) Tz(d) Tx(a) Rx(alpha); Rz/Tz commute with the motion along z
        pre = np.eye(4)
        post = transform(rot_z(k.theta), [0, 0, k.d]) @ transform(rot_x(k.alpha), [k.a, 0, 0])
        return pre, z, post
    if k.kind == "mdh":
        # Rx(alpha) Tx(a) Rz(theta) Tz(d), then the motion along z
        pre = transform(rot_x(k.alpha), [k.a, 0, 0]) @ transform(rot_z(k.theta), [0, 0, k.d])
        return pre, z, np.eye(4)
    pre = transform(rpy_matrix(k.rpy), k.xyz)
    return pre, np.asarray(k.axis, dtype=float), np.eye(4)


def build_chain(spec: RobotSpec) -> Chain:
    """Lower a validated spec to a :class:`Chain`."""
    joints = []
    for j in spec.joints:
        pre, axis, post = _lower(j)
        joints.append(
            ChainJoint(
                name=j.name,
                revolute=j.type == "revolute",
                pre=pre,
                axis=axis,
                post=post,
                mass=j.mass,
                com=np.asarray(j.com, dtype=float),
                inertia=np.asarray(j.inertia, dtype=float),
                viscous=j.viscous,
                coulomb=j.coulomb,
            )
        )
    return Chain(spec.name, np.asarray(spec.gravity, dtype=float), tuple(joints))


__all__ = ["Chain", "ChainJoint", "build_chain", "exact_cos_sin", "rot_x", "rot_y", "rot_z", "rpy_matrix", "transform"]

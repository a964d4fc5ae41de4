"""URDF robots: read the joints and inertials, select a serial chain, lower it to a :class:`RobotSpec`.

What is supported (``docs/urdf.md``): revolute, continuous and prismatic joints
along any axis, fixed joints (their links merged into the parent, inertia
included), inertial origins with rotation, limits, and joint damping and
friction as viscous and Coulomb friction.  A tree is reduced to the chain from
``base`` to ``tip``; branches off that chain are treated as rigidly attached
at zero joint position (their inertia merged into the chain link they hang
from).  Refused with a clear error: floating and planar joints on the chain,
closed chains (a link with two parents), missing or non-physical inertials,
mimic joints on the chain, an ambiguous tip (the candidates are listed).
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np

from ..errors import SpecError
from .chain import rpy_matrix
from .spec import JointSpec, Kinematics, Limits, RobotSpec
from .urdf_lowered import spec_from_lowered
from .urdf_read import read_urdf

MOVABLE = ("revolute", "continuous", "prismatic")


def _rpy_from_matrix(R: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw (R = Rz(y) Ry(p) Rx(r)), robust at pitch = +-pi/2."""
    sp = -R[2, 0]
    cp = math.hypot(R[0, 0], R[1, 0])
    pitch = math.atan2(sp, cp)
    if cp > 1e-9:
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
    else:  # gimbal lock: put everything in roll (the same formula for pitch = +pi/2 and -pi/2)
        yaw = 0.0
        roll = math.atan2(-R[1, 2], R[1, 1])
    return roll, pitch, yaw


def _snap(a: float) -> float:
    """Angles within 1e-10 of a multiple of pi/2 become exact multiples (exact zeros downstream)."""
    k = round(a / (math.pi / 2))
    return k * (math.pi / 2) if abs(a - k * math.pi / 2) < 1e-10 else a


def _placement(T: np.ndarray, source: str, where: str) -> tuple[list[float], list[float]]:
    roll, pitch, yaw = (_snap(x) for x in _rpy_from_matrix(T[:3, :3]))
    R = rpy_matrix((roll, pitch, yaw))
    if np.max(np.abs(R - T[:3, :3])) > 1e-9:
        raise SpecError(source, where, "cannot express the joint placement as roll-pitch-yaw (not a rotation?)")
    xyz = [0.0 if abs(x) < 1e-15 else float(x) for x in T[:3, 3]]
    return xyz, [roll, pitch, yaw]


def _check_names_and_numbers(source: str, links, joints) -> None:
    """Refuse what the format leaves open: empty or repeated names, non-finite origins and axes."""
    for kind, items in (("link", links), ("joint", joints)):
        seen = set()
        for it in items:
            if not (it.name or "").strip():
                raise SpecError(source, kind, "a name is empty")
            if it.name in seen:
                raise SpecError(source, f"{kind} {it.name}", f"two {kind}s have this name")
            seen.add(it.name)
    for j in joints:
        for what, v in (("origin", j.origin), ("axis", j.axis)):
            if v is not None and not np.all(np.isfinite(np.asarray(v, dtype=float))):
                raise SpecError(source, f"joint {j.name}.{what}", "must be finite numbers")
    for lk in links:
        ine = lk.inertial
        if ine is not None and ine.origin is not None and not np.all(np.isfinite(np.asarray(ine.origin, dtype=float))):
            raise SpecError(source, f"link {lk.name}.inertial.origin", "must be finite numbers")


# the numeric attributes the reader reads, by element: how many numbers each holds
_NUMERIC = {
    "origin": {"xyz": 3, "rpy": 3},
    "axis": {"xyz": 3},
    "mass": {"value": 1},
    "inertia": {k: 1 for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")},
    "limit": {"lower": 1, "upper": 1, "effort": 1, "velocity": 1},
    "dynamics": {"damping": 1, "friction": 1},
}


def _check_numeric_attributes(source: str, root) -> None:
    """Refuse a numeric attribute that is not the right count of numbers (``xyz="1 2"``, ``value="abc"``)
    by its joint or link, before the reader converts it."""
    def walk(el, owner):
        for child in el:
            spec = _NUMERIC.get(child.tag, {}) if owner else {}
            for attr, count in spec.items():
                text = child.get(attr)
                if text is None:
                    continue
                try:
                    ok = len([float(x) for x in text.split()]) == count
                except ValueError:
                    ok = False
                if not ok:
                    what = "a number" if count == 1 else f"{count} numbers"
                    raise SpecError(source, f"{owner} <{child.tag} {attr}>", f"expected {what}, got {text!r}")
            named = child.tag in ("link", "joint") and el is root
            walk(child, f"{child.tag} {child.get('name')}" if named else owner)

    walk(root, None)


def _origin(o) -> np.ndarray:
    return np.eye(4) if o is None else np.asarray(o, dtype=float)


class _Body:
    """Mass properties accumulated about a frame: mass, first moment, inertia about the frame origin."""

    def __init__(self):
        self.m = 0.0
        self.h = np.zeros(3)
        self.I = np.zeros((3, 3))

    def add(self, m: float, com: np.ndarray, Ic: np.ndarray, T: np.ndarray):
        """Add a body (mass m, COM and inertia about it in frame F) where T maps F to this frame."""
        if m == 0.0 and not np.any(Ic):
            return
        R, p = T[:3, :3], T[:3, 3]
        c = R @ com + p
        Ir = R @ Ic @ R.T
        self.m += m
        self.h += m * c
        self.I += Ir + m * (np.dot(c, c) * np.eye(3) - np.outer(c, c))

    def com_inertia(self) -> tuple[np.ndarray, np.ndarray]:
        c = self.h / self.m
        Ic = self.I - self.m * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
        return c, 0.5 * (Ic + Ic.T)


def _check_xml_limits(source: str, root) -> None:
    """Elements nested at most :data:`~rfl_codegen.validate.MAX_DEPTH` deep (a URDF needs 3), no attribute
    longer than :data:`~rfl_codegen.validate.MAX_STRING`: the shared file limits (docs/cli.md, input policy)."""
    from ..validate import MAX_DEPTH, MAX_STRING

    stack = [(root, 0)]
    while stack:
        el, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise SpecError(source, "", f"nested deeper than {MAX_DEPTH} levels (at <{el.tag}>)")
        for k, v in el.attrib.items():
            if len(v) > MAX_STRING:
                raise SpecError(source, f"<{el.tag} {k}>", f"a value of {len(v)} characters (at most {MAX_STRING})")
        stack.extend((c, depth + 1) for c in el)


def load_urdf_spec(path: str | Path, base: str | None = None, tip: str | None = None) -> RobotSpec:
    """Parse a URDF file and lower the chain from ``base`` to ``tip`` to a validated RobotSpec.

    Parameters
    ----------
    path : str or Path
    base, tip : str, optional
        The chain's first and last link (default: the root, and the tip of the only chain).

    Returns
    -------
    RobotSpec
        With ``origin = {"format": "urdf", "base", "tip"}`` (the links actually used).

    Raises
    ------
    SpecError
        Naming the file and the URDF joint or link.
    """
    return spec_from_lowered(lower_urdf(path, base, tip), str(path))


def lower_urdf(path: str | Path, base: str | None = None, tip: str | None = None) -> dict:
    """Parse a URDF and lower its chain to a spec document (the dict a TOML spec parses to).

    Returns ``{"doc", "sha256", "base", "tip", "where"}``: ``where[i]`` names joint i's URDF joint and link
    for error messages.  The document is plain JSON data (what the model cache stores).
    """
    source = str(path)
    p = Path(path)
    from ..validate import read_bytes

    data = read_bytes(p, source, err=lambda reason: SpecError(source, "", reason))  # a regular file of <= 16 MiB
    # the standard library's XML parser (broken XML refused with its line), then the joints and inertials
    # (rfl_codegen.model.urdf_read: no mesh is read)
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        raise SpecError(source, "", f"malformed URDF: {exc}") from None
    _check_xml_limits(source, root)
    _check_numeric_attributes(source, root)
    robot = read_urdf(source, root)
    links = {lk.name: lk for lk in robot.links}
    joints = list(robot.joints)
    _check_names_and_numbers(source, robot.links, joints)
    parent_of: dict[str, object] = {}
    children: dict[str, list] = {name: [] for name in links}
    for j in joints:
        for end in (j.parent, j.child):
            if end not in links:
                raise SpecError(source, f"joint {j.name}", f"names a link {end!r} that does not exist")
        if j.child in parent_of:
            raise SpecError(source, f"link {j.child}",
                            f"has two parent joints ({parent_of[j.child].name}, {j.name}): closed chains are not supported")
        parent_of[j.child] = j
        children[j.parent].append(j)
    roots = [n for n in links if n not in parent_of]
    if len(roots) != 1:
        raise SpecError(source, "", f"expected one root link, found {len(roots)} ({', '.join(roots)})")
    base = base or roots[0]
    if base not in links:
        raise SpecError(source, "--base", f"no link named {base!r} (links: {', '.join(sorted(links))})")

    def subtree(link):
        out = [link]
        for j in children[link]:
            out += subtree(j.child)
        return out

    below = subtree(base)
    leaves = [n for n in below if not children[n] and n != base]

    def movable_path(a, b):
        path, node = [], b
        while node != a:
            if node not in parent_of:
                return None
            j = parent_of[node]
            path.append(j)
            node = j.parent
        return path[::-1]

    if tip is None:
        # candidate tips: leaves whose path from the base has a movable joint; fold leaves that hang off a
        # chain link only by fixed joints onto their last movable ancestor's chain
        moving = MOVABLE + ("floating", "planar")  # found here, refused below with a clear reason
        cands = sorted({lf for lf in leaves if any(j.type in moving for j in movable_path(base, lf))})
        chains = {}
        for lf in cands:
            path = movable_path(base, lf)
            key = tuple(j.name for j in path if j.type in moving)
            chains.setdefault(key, []).append(lf)
        if len(chains) == 0:
            raise SpecError(source, "", f"no movable joint below the base link {base!r}")
        if len(chains) > 1:
            opts = sorted(min(v) for v in chains.values())
            raise SpecError(source, "--tip", f"the tree below {base!r} has several chains: choose --tip from "
                                             f"{', '.join(opts)}")
        tip = min(next(iter(chains.values())))
    if tip not in links:
        raise SpecError(source, "--tip", f"no link named {tip!r} (links: {', '.join(sorted(links))})")
    path = movable_path(base, tip)
    if path is None:
        raise SpecError(source, "--tip", f"link {tip!r} is not below the base link {base!r}")
    for j in path:
        if j.type in ("floating", "planar"):
            raise SpecError(source, f"joint {j.name}", f"{j.type} joints are not supported (serial chains of "
                                                       "revolute, continuous, prismatic and fixed joints only)")
        if j.type not in MOVABLE + ("fixed",):
            raise SpecError(source, f"joint {j.name}", f"unknown joint type {j.type!r}")
        if j.type in MOVABLE and j.mimic is not None:
            raise SpecError(source, f"joint {j.name}", "mimic joints on the chain are not supported")
    chain_links = [base] + [j.child for j in path]
    on_chain = set(chain_links)

    def inertial_of(name):
        lk = links[name]
        ine = lk.inertial
        if ine is None or ine.mass is None:
            return None
        m = float(ine.mass)
        Ic = np.asarray(ine.inertia, dtype=float) if ine.inertia is not None else np.zeros((3, 3))
        T = _origin(ine.origin)
        if not (math.isfinite(m) and m >= 0) or not np.all(np.isfinite(Ic)):
            raise SpecError(source, f"link {name}.inertial", f"non-physical mass {m} or inertia")
        return m, T, Ic

    def add_rigid(body: _Body, link: str, T_link: np.ndarray):
        """Add ``link`` and everything rigidly attached below it (off the chain) to ``body``."""
        ine = inertial_of(link)
        if ine is not None:
            m, T, Ic = ine
            body.add(m, T[:3, 3], T[:3, :3] @ Ic @ T[:3, :3].T, T_link)
        for j in children[link]:
            if j.child in on_chain:
                continue
            add_rigid(body, j.child, T_link @ _origin(j.origin))  # branch locked at zero joint position

    # walk the chain: fixed joints fold into the next movable joint's placement and into mass properties
    specs = []
    T_acc = np.eye(4)  # from the frame of the last movable joint's child (or base) to the current link
    bodies: list[_Body] = []
    current = None  # index of the current movable body
    for j in path:
        T_j = _origin(j.origin)
        if j.type == "fixed":
            T_acc = T_acc @ T_j
            if current is not None:
                body = bodies[current]
                add_rigid(body, j.child, T_acc)
            continue
        axis = np.asarray(j.axis if j.axis is not None else [1.0, 0.0, 0.0], dtype=float)
        if np.linalg.norm(axis) < 1e-12:
            raise SpecError(source, f"joint {j.name}.axis", "must be a non-zero vector")
        xyz, rpy = _placement(T_acc @ T_j, source, f"joint {j.name}.origin")
        lim = j.limit
        pos = None
        if j.type in ("revolute", "prismatic") and lim is not None and lim.lower is not None and lim.upper is not None:
            pos = (float(lim.lower), float(lim.upper))
            if pos[0] > pos[1]:
                raise SpecError(source, f"joint {j.name}.limit", f"lower {pos[0]} exceeds upper {pos[1]}")
        vel = (-float(lim.velocity), float(lim.velocity)) if lim is not None and lim.velocity else None
        eff = (-float(lim.effort), float(lim.effort)) if lim is not None and lim.effort else None
        dyn = j.dynamics
        damping = float(dyn.damping) if dyn is not None and dyn.damping else 0.0
        friction = float(dyn.friction) if dyn is not None and dyn.friction else 0.0
        specs.append(dict(name=j.name, type="prismatic" if j.type == "prismatic" else "revolute",
                          kin=Kinematics(kind="placement", xyz=tuple(xyz), rpy=tuple(rpy),
                                         axis=tuple(axis / np.linalg.norm(axis))),
                          limits=Limits(position=pos, velocity=vel, torque=eff), viscous=damping, coulomb=friction,
                          child=j.child))
        body = _Body()
        add_rigid(body, j.child, np.eye(4))
        bodies.append(body)
        current = len(bodies) - 1
        T_acc = np.eye(4)
    if not specs:
        raise SpecError(source, "", f"no movable joint between {base!r} and {tip!r}")
    joint_specs = []
    for s, body in zip(specs, bodies):
        if body.m <= 0:
            raise SpecError(source, f"link {s['child']}.inertial",
                            f"missing or zero mass (the link moved by joint {s['name']} needs a mass)")
        com, Ic = body.com_inertia()
        joint_specs.append(dict(name=s["name"], type=s["type"], kin=s["kin"], mass=body.m, com=com, inertia=Ic,
                                viscous=s["viscous"], coulomb=s["coulomb"], limits=s["limits"]))
    # validate through the TOML path's checks (inertia physical, limits, finiteness)
    doc = {"schema": 1, "name": robot.name or p.stem, "gravity": [0.0, 0.0, -9.81], "joints": [],
           "configurations": {"zero": [0.0] * len(joint_specs)}}
    for js in joint_specs:
        k = js["kin"]
        entry = {"name": js["name"], "type": js["type"],
                 "placement": {"xyz": list(k.xyz), "rpy": list(k.rpy), "axis": list(k.axis)},
                 "mass": js["mass"], "com": [float(x) for x in js["com"]],
                 "inertia": [[float(x) for x in row] for row in js["inertia"]],
                 "friction": {"viscous": js["viscous"], "coulomb": js["coulomb"]}}
        lim = {}
        L = js["limits"]
        if L.position is not None:
            lim["position"] = list(L.position)
        if L.velocity is not None:
            lim["velocity"] = list(L.velocity)
        if L.torque is not None:
            lim["torque"] = list(L.torque)
        if lim:
            entry["limits"] = lim
        doc["joints"].append(entry)
    sha = hashlib.sha256(data + f"\nbase={base}\ntip={tip}".encode()).hexdigest()
    where = [f"joint {js['name']} (link {sp['child']})" for js, sp in zip(joint_specs, specs)]
    return {"doc": doc, "sha256": sha, "base": base, "tip": tip, "where": where}


__all__ = ["JointSpec", "load_urdf_spec", "lower_urdf", "spec_from_lowered"]

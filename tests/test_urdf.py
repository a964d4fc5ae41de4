"""URDF robots: loading, chain selection, refusals, Pinocchio and Robotics Toolbox as oracles, the pipeline."""

import importlib.util
import os
import textwrap
from pathlib import Path

import numpy as np
import pytest

from rfl_codegen import SpecError, load_robot
from rfl_codegen.model.robot import Robot
from rfl_codegen.model.spec import spec_from_dict

REQUIRE = os.environ.get("RFL_REQUIRE_TOOLCHAINS") == "1"


def need_module(name):
    if importlib.util.find_spec(name) is None:
        if REQUIRE:
            pytest.fail(f"python module {name} missing (RFL_REQUIRE_TOOLCHAINS=1: install the test extra)")
        pytest.skip(f"python module {name} missing")


def erd_path(rel):
    need_module("pinocchio")
    import pinocchio

    root = Path(pinocchio.__file__).resolve()
    for parent in root.parents:
        cand = parent / "cmeel.prefix" / "share" / "example-robot-data" / "robots" / rel
        if cand.exists():
            return cand
    if REQUIRE:
        pytest.fail(f"example-robot-data URDF {rel} not found")
    pytest.skip(f"example-robot-data URDF {rel} not found")


ARMS = [("ur_description/urdf/ur5_robot.urdf", None, 6), ("panda_description/urdf/panda.urdf", "panda_hand", 7),
        ("kinova_description/robots/kinova.urdf", None, 6),
        ("double_pendulum_description/urdf/double_pendulum_continuous.urdf", None, 2)]


def rel_max(a, b):
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(a)), 1e-300))


@pytest.mark.parametrize("rel,tip,n", ARMS, ids=[a[0].split("/")[-1] for a in ARMS])
def test_urdf_arms_match_pinocchio(rel, tip, n):
    need_module("pinocchio")
    import pinocchio as pin

    path = erd_path(rel)
    r = load_robot(str(path), tip=tip)
    assert r.n == n
    model = pin.buildModelFromUrdf(str(path))
    names = [model.names[i] for i in range(1, model.njoints)]
    lock = [model.getJointId(nm) for nm in names if nm not in r.joint_names]
    if lock:  # branches off the chain are locked at zero, as our loader treats them
        model = pin.buildReducedModel(model, lock, pin.neutral(model))
    assert [model.names[i] for i in range(1, model.njoints)] == r.joint_names
    data = model.createData()
    rng = np.random.default_rng(7)
    for _ in range(25):
        q, dq, ddq = rng.uniform(-2.5, 2.5, (3, n))
        qp = np.concatenate([[q[i - 1]] if model.joints[i].nq == 1 else [np.cos(q[i - 1]), np.sin(q[i - 1])]
                             for i in range(1, model.njoints)])
        M = pin.crba(model, data, qp)
        M = np.triu(M) + np.triu(M, 1).T
        G = pin.computeGeneralizedGravity(model, data, qp)
        Cdq = pin.rnea(model, data, qp, dq, np.zeros(n)) - G
        tau = pin.rnea(model, data, qp, dq, ddq)
        assert rel_max(M, r.mass_matrix(q)) < 1e-9
        assert rel_max(G, r.gravity_torque(q)) < 1e-9
        assert rel_max(Cdq, r.coriolis_torque(q, dq)) < 1e-9
        assert rel_max(tau, r.inverse_dynamics(q, dq, ddq) - r.friction_torque(dq)) < 1e-9


def rtb_to_spec(rob):
    """A spec from a Robotics Toolbox DH model (motor inertia, gears, friction switched off).

    Where the toolbox's parameters are not a physical rigid body (a massless link, moments that
    break the triangle inequality) they are made physical *in both models* before comparing.
    """
    joints = []
    for lk in rob.links:
        lk.Jm, lk.G, lk.B, lk.Tc = 0.0, 1.0, 0.0, np.zeros(2)
        I = np.array(lk.I, dtype=float)
        if lk.m <= 0:  # its centre of mass is on the axes in these models: the mass does not act
            assert np.allclose(lk.r, 0)
            lk.m = 1.0
        ev, V = np.linalg.eigh(I)
        for k in range(3):
            others = ev.sum() - ev[k]
            if ev[k] > others:
                ev[(k + 1) % 3] += ev[k] - others
        lk.I = V @ np.diag(ev) @ V.T
        kind = "mdh" if lk.mdh else "dh"
        joints.append({"type": "prismatic" if lk.isprismatic else "revolute",
                       kind: {"d": float(lk.d), "a": float(lk.a), "alpha": float(lk.alpha), "theta": float(lk.theta)
                              if lk.isprismatic else float(lk.offset)},
                       "mass": float(lk.m), "com": [float(x) for x in lk.r],
                       "inertia": [[float(x) for x in row] for row in lk.I]})
        if lk.isprismatic:
            joints[-1][kind]["d"] = float(lk.offset)
    doc = {"schema": 1, "name": rob.name, "gravity": [0.0, 0.0, -9.81], "joints": joints}
    return spec_from_dict(doc, f"<rtb {rob.name}>", "0" * 64)


@pytest.mark.parametrize("name", ["UR5", "Stanford", "Panda", "Puma560"])
def test_dh_arms_match_robotics_toolbox(name):
    need_module("roboticstoolbox")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import roboticstoolbox as rtb

        rob = getattr(rtb.models.DH, name)()
    ours = Robot(rtb_to_spec(rob))
    rob.gravity = [0.0, 0.0, -9.81]
    rng = np.random.default_rng(3)
    for _ in range(15):
        q, dq, ddq = rng.uniform(-1.5, 1.5, (3, rob.n))
        assert rel_max(np.asarray(rob.inertia(q)), ours.mass_matrix(q)) < 1e-9
        assert rel_max(np.asarray(rob.gravload(q)), ours.gravity_torque(q)) < 1e-9
        assert rel_max(np.asarray(rob.coriolis(q, dq)) @ dq, ours.coriolis_torque(q, dq)) < 1e-9
        assert rel_max(np.asarray(rob.rne(q, dq, ddq)), ours.inverse_dynamics(q, dq, ddq)) < 1e-9


URDF_TREE = """\
<robot name="tree">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0 0 0.1" rpy="0.3 0 0"/><mass value="1.0"/>
    <inertia ixx="0.01" iyy="0.02" izz="0.02" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="l2"><inertial><mass value="0.5"/><inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/>
    </inertial></link>
  <link name="tool"><inertial><mass value="0.2"/><inertia ixx="0.0001" iyy="0.0001" izz="0.0001" ixy="0" ixz="0" iyz="0"/>
    </inertial></link>
  <link name="side"><inertial><mass value="0.3"/><inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/>
    </inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 1 1"/>
    <limit lower="-2" upper="2" effort="10" velocity="3"/><dynamics damping="0.2" friction="0.1"/></joint>
  <joint name="j2" type="continuous"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.3" rpy="0 1.5707963267949 0"/>
    <axis xyz="1 0 0"/></joint>
  <joint name="fix" type="fixed"><parent link="l2"/><child link="tool"/><origin xyz="0.1 0 0"/></joint>
  <joint name="j3" type="prismatic"><parent link="l1"/><child link="side"/><axis xyz="0 0 1"/>
    <limit lower="0" upper="0.1" effort="5" velocity="1"/></joint>
</robot>
"""


def write(tmp_path, text, name="r.urdf"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def test_tree_needs_a_tip_and_lists_candidates(tmp_path):
    p = write(tmp_path, URDF_TREE)
    with pytest.raises(SpecError, match="choose --tip from side, tool"):
        load_robot(str(p))
    r = load_robot(str(p), tip="tool")
    assert r.joint_names == ["j1", "j2"]
    j1 = r.spec.joints[0]
    assert j1.viscous == 0.2 and j1.coulomb == 0.1 and j1.limits.torque == (-10.0, 10.0)
    assert r.spec.joints[1].limits.position is None  # continuous
    assert np.allclose(j1.kinematics.axis, np.array([0, 1, 1]) / np.sqrt(2))
    # link l1 carries the locked prismatic branch "side"; link l2 carries the fixed "tool"
    assert j1.mass == pytest.approx(1.3) and r.spec.joints[1].mass == pytest.approx(0.7)
    r3 = load_robot(str(p), tip="side")
    assert r3.joint_names == ["j1", "j3"] and r3.spec.joints[1].type == "prismatic"


def test_urdf_tree_dynamics_against_pinocchio(tmp_path):
    """Fixed-joint merging, inertial rotation, any axis, and a locked branch, checked by Pinocchio."""
    need_module("pinocchio")
    import pinocchio as pin

    p = write(tmp_path, URDF_TREE)
    r = load_robot(str(p), tip="tool")
    model = pin.buildModelFromUrdf(str(p))
    model = pin.buildReducedModel(model, [model.getJointId("j3")], pin.neutral(model))
    data = model.createData()
    rng = np.random.default_rng(1)
    for _ in range(10):
        q, dq, ddq = rng.uniform(-2, 2, (3, 2))
        qp = np.array([q[0], np.cos(q[1]), np.sin(q[1])])
        tau = pin.rnea(model, data, qp, dq, ddq)
        assert rel_max(tau, r.inverse_dynamics(q, dq, ddq) - r.friction_torque(dq)) < 1e-10


@pytest.mark.parametrize("text,needle", [
    ('<robot name="x"><link name="a"/><link name="b"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" '
     'ixy="0" ixz="0" iyz="0"/></inertial></link><joint name="f" type="floating"><parent link="a"/><child link="b"/>'
     '</joint></robot>', "floating joints are not supported"),
    ('<robot name="x"><link name="a"/><link name="b"/><joint name="j" type="revolute"><parent link="a"/>'
     '<child link="b"/><axis xyz="0 0 1"/><limit lower="0" upper="1" effort="1" velocity="1"/></joint></robot>',
     "missing or zero mass"),
    ('<robot name="x"><link name="a"/><link name="b"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="5" '
     'ixy="0" ixz="0" iyz="0"/></inertial></link><joint name="j" type="revolute"><parent link="a"/><child link="b"/>'
     '<axis xyz="0 0 1"/><limit lower="0" upper="1" effort="1" velocity="1"/></joint></robot>', "triangle inequality"),
    ('<robot name="x"><link name="a"/><link name="b"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" '
     'ixy="0" ixz="0" iyz="0"/></inertial></link><link name="c"/><joint name="j" type="revolute"><parent link="a"/>'
     '<child link="b"/><axis xyz="0 0 1"/><limit lower="0" upper="1" effort="1" velocity="1"/></joint>'
     '<joint name="k" type="revolute"><parent link="c"/><child link="b"/><axis xyz="0 0 1"/>'
     '<limit lower="0" upper="1" effort="1" velocity="1"/></joint></robot>', "closed chains"),
    ("<robot name='x'><link name='a'", "malformed URDF"),
])
def test_urdf_refusals(tmp_path, text, needle):
    p = write(tmp_path, text)
    with pytest.raises(SpecError, match=needle) as info:
        load_robot(str(p))
    assert str(p) in str(info.value)


def test_base_and_tip_errors(tmp_path):
    p = write(tmp_path, URDF_TREE)
    with pytest.raises(SpecError, match="no link named 'nope'"):
        load_robot(str(p), tip="nope")
    with pytest.raises(SpecError, match="is not below the base"):
        load_robot(str(p), base="l2", tip="side")
    with pytest.raises(SpecError, match="URDF file; this is a TOML spec"):
        load_robot("exo4", tip="x")


@pytest.mark.parametrize("rel,tip", [("ur_description/urdf/ur5_robot.urdf", None),
                                     ("panda_description/urdf/panda.urdf", "panda_hand")])
def test_urdf_robots_through_the_whole_pipeline(tmp_path, rel, tip):
    from rfl_codegen.codegen.build import CLibrary, compile_shared, load_manifest
    from rfl_codegen.codegen.check import check_package
    from rfl_codegen.codegen.crosscheck import crosscheck_library
    from rfl_codegen.codegen.emit import GenOptions, generate
    from rfl_codegen.control.design import make_design
    from rfl_codegen.control.gains import design_gains
    from rfl_codegen.control.linearize import linearize
    from rfl_codegen.control.stability import certify

    from .conftest import need_tool

    need_tool("gcc")
    path = erd_path(rel)
    robot = load_robot(str(path), tip=tip)
    q_l = np.full(robot.n, 0.4)
    lin = linearize(robot, q_l)
    g = design_gains(lin, omega=[8.0] * robot.n)
    cert = certify(g, xi_bar=0.1)
    assert cert.ctrb_rank == 2 * robot.n and cert.riccati.exists
    for prec in ("double", "float"):
        _, pkg = generate(make_design(robot, q_l, omega=[8.0] * robot.n), tmp_path / prec, GenOptions(precision=prec))
        lib = CLibrary(compile_shared(pkg, tmp_path / f"b{prec}"), load_manifest(pkg))
        rows = crosscheck_library(lib, robot, samples=300)
        assert all(r.ok for r in rows), rows
        assert check_package(pkg, spec_path=str(path))[0] == []

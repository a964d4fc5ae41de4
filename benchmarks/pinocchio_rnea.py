"""The peer table: where the generated inverse dynamics' speed comes from (one process, one run).

Four implementations of tau = RNEA(q, dq, ddq), double, on the UR5 and Panda URDFs of
example-robot-data and the bundled PUMA 560 (written out as a URDF from its DH chain):

* Pinocchio's own C++ ``rnea`` (the pin wheel's library, g++ -O2);
* Pinocchio's RNEA traced with ``ModelTpl<casadi::SX>`` in C++ and emitted by the same CasADi
  code generator, options and post-processing as our controllers (``pin SX``), as parsed, and
  with the parsed model's placements and inertias snapped to exact 0 and +-1 within 1e-12
  (``pin SX snapped``: the URDF's rounded pi/2 leaves 6e-17 where a 0 belongs, which our
  loader snaps too);
* our generated ``inverse_dynamics`` (through its public entry point, finite checks included,
  friction subtracted for the comparison).

Pinocchio C++ against ``pin SX`` is the edge of straight-line generated code (no loops, no
spatial-algebra temporaries, constants folded); ``pin SX`` against ours is the edge of the
algorithm (exact zeros of the twists, the joint-frame recursion, shared products).

Needs the ``[bench]`` extra (``pip install -e '.[bench]'``: cmeel-eigen, cmeel-urdfdom-headers
beside the pin wheel) and CasADi's C++ headers and libcasadi, which the casadi wheel ships.
The pin wheel has no Python CasADi bindings (``pinocchio.casadi``), so the trace is a C++
program, built once (about two minutes); each timing harness takes about a minute.
Run: .venv/bin/python benchmarks/pinocchio_rnea.py [--robots ur5,panda,puma560]
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from rfl_codegen.codegen.build import load_manifest, sources
from rfl_codegen.codegen.emit import GenOptions, generate
from rfl_codegen.codegen.opcount import count_ops
from rfl_codegen.codegen.templates import template_env
from rfl_codegen.control.design import make_design
from rfl_codegen.model.robot import load_robot
from rfl_codegen.report.format import table

ARMS = {"ur5": ("ur_description/urdf/ur5_robot.urdf", None), "panda": ("panda_description/urdf/panda.urdf",
                                                                       "panda_hand"), "puma560": (None, None)}
DEFINES = ["-DBOOST_MPL_LIMIT_LIST_SIZE=30", "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30", "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS",
           "-DBOOST_FUSION_INVOKE_MAX_ARITY=12", "-DPINOCCHIO_WITH_URDFDOM"]


def cmeel_prefix() -> Path:
    import pinocchio

    for parent in Path(pinocchio.__file__).resolve().parents:
        if (parent / "cmeel.prefix").is_dir():
            return parent / "cmeel.prefix"
    raise SystemExit("pin's cmeel.prefix not found")


def _rpy(R: np.ndarray) -> list[float]:
    """URDF roll-pitch-yaw of R = Rz(y) Ry(p) Rx(r)."""
    p = float(np.arcsin(np.clip(-R[2, 0], -1.0, 1.0)))
    if abs(abs(R[2, 0]) - 1.0) < 1e-12:
        return [float(np.arctan2(-R[1, 2], R[1, 1])), p, 0.0]
    return [float(np.arctan2(R[2, 1], R[2, 2])), p, float(np.arctan2(R[1, 0], R[0, 0]))]


def chain_urdf(robot) -> str:
    """A URDF of a bundled robot's chain: link i's frame is the joint frame after the motion (before
    the DH 'post' transform, which goes into the next joint's origin and this link's inertial)."""
    fmt = lambda v: " ".join(repr(float(x)) for x in v)  # noqa: E731
    out = [f'<robot name="{robot.name}">', '<link name="base"/>']
    prev_post, parent = np.eye(4), "base"
    for k, j in enumerate(robot.chain.joints):
        T = prev_post @ j.pre
        R, c = j.post[:3, :3], j.post[:3, :3] @ j.com + j.post[:3, 3]
        Ic = R @ j.inertia @ R.T
        link = f"link{k + 1}"
        ii = {k: repr(float(Ic[a, b])) for k, (a, b) in {"ixx": (0, 0), "ixy": (0, 1), "ixz": (0, 2), "iyy": (1, 1),
                                                          "iyz": (1, 2), "izz": (2, 2)}.items()}
        out.append(f'<link name="{link}"><inertial><origin xyz="{fmt(c)}" rpy="0 0 0"/>'
                   f'<mass value="{float(j.mass)!r}"/><inertia ' + " ".join(f'{k}="{v}"' for k, v in ii.items())
                   + '/></inertial></link>')
        out.append(f'<joint name="{j.name}" type="{"revolute" if j.revolute else "prismatic"}"><parent link="{parent}"/>'
                   f'<child link="{link}"/><origin xyz="{fmt(T[:3, 3])}" rpy="{fmt(_rpy(T[:3, :3]))}"/>'
                   f'<axis xyz="{fmt(j.axis)}"/><limit lower="-10" upper="10" effort="1000" velocity="100"/></joint>')
        prev_post, parent = j.post, link
    out.append("</robot>")
    return "\n".join(out)


def emit_peer(functions: list[ca.Function], path: Path) -> None:
    """The traced functions as C, by CasADi's code generator with our options and post-processing
    (rfl_codegen.codegen.emit.render_package)."""
    cg = ca.CodeGenerator("peer", {"with_export": False, "casadi_int": "int", "casadi_real": "double",
                                   "with_header": False, "avoid_stack": False})
    for f in functions:
        cg.add(f)
    code = cg.dump()
    code = re.sub(r"arg\[(\d+)\]\? arg\[\1\]\[(\d+)\] : 0", r"arg[\1][\2]", code)
    code = re.sub(r"if \(res\[(\d+)\]!=0\) (res\[\1\]\[\d+\]=)", r"\2", code)
    path.write_text(code)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--robots", default="ur5,panda,puma560", help="comma-separated: ur5, panda, puma560")
    args = ap.parse_args()
    pre = cmeel_prefix()
    cas = Path(ca.__file__).resolve().parent
    if not (pre / "include" / "eigen3").is_dir():
        raise SystemExit("Eigen headers missing: pip install -e .[bench] (cmeel-eigen, cmeel-urdfdom-headers)")
    if not (cas / "include" / "casadi" / "casadi.hpp").is_file():
        raise SystemExit(f"CasADi's C++ headers missing under {cas}/include")
    inc = ["-I", str(pre / "include"), "-I", str(pre / "include" / "eigen3"), "-I", str(pre / "include" / "urdfdom_headers")]
    libs = ["-L", str(pre / "lib"), "-Wl,-rpath," + str(pre / "lib"), "-lpinocchio_parsers", "-lpinocchio_default",
            "-lboost_filesystem", "-lm"]
    rows, ops_rows = [], []
    with tempfile.TemporaryDirectory(prefix="rfl-pin-") as tmp:
        tmp = Path(tmp)
        tracer = tmp / "trace"
        (tmp / "trace.cpp").write_text(template_env().get_template("cpp/pinocchio_trace.cpp.jinja2").render(
            banner="rfl_codegen benchmark harness"))
        print("building the Pinocchio SX tracer (about two minutes)...", file=sys.stderr)
        subprocess.run(["g++", "-O1", "-std=c++17", "-DNDEBUG", *DEFINES, "-DPINOCCHIO_WITH_CASADI",
                        "-I", str(cas / "include"), *inc, str(tmp / "trace.cpp"), "-L", str(cas),
                        "-Wl,-rpath," + str(cas), *libs, "-l:libcasadi.so", "-o", str(tracer)], check=True)
        for label in args.robots.split(","):
            rel, tip = ARMS[label]
            if rel is None:
                robot = load_robot(label)
                urdf = tmp / f"{label}.urdf"
                urdf.write_text(chain_urdf(robot))
            else:
                urdf = pre / "share" / "example-robot-data" / "robots" / rel
                robot = load_robot(str(urdf), tip=tip)
            raw, snapped = tmp / f"{label}_raw.casadi", tmp / f"{label}_snapped.casadi"
            subprocess.run([str(tracer), str(urdf), str(raw), str(snapped), *robot.joint_names], check=True)
            peers = [ca.Function.load(str(raw)), ca.Function.load(str(snapped))]
            _, pkg = generate(make_design(robot, [0.0] * robot.n, omega=[10.0] * robot.n), tmp / label / "gen",
                              GenOptions(functions=("computed_torque", "inverse_dynamics")))
            man = load_manifest(pkg)
            prefix = man["robot"]["prefix"]
            emit_peer(peers, tmp / label / "peer.c")
            src = tmp / label / f"{prefix}_bench.cpp"
            src.write_text(template_env().get_template("cpp/pinocchio_bench.cpp.jinja2").render(
                banner="rfl_codegen benchmark harness", api_header=f"{prefix}.h", prefix=prefix, n=robot.n,
                joints=robot.joint_names, viscous=[repr(j.viscous) for j in robot.spec.joints],
                peers=[{"name": f.name(), "sz_w": max(1, f.sz_w()), "sz_iw": max(1, f.sz_iw())} for f in peers]))
            objs = []
            for c in [*sources(pkg, man), tmp / label / "peer.c"]:
                o = tmp / label / (c.stem + ".o")
                subprocess.run(["gcc", "-O2", "-std=c99", "-c", str(c), "-I", str(pkg), "-o", str(o)], check=True)
                objs.append(str(o))
            exe = tmp / label / f"{prefix}_bench"
            print(f"building the timing harness for {robot.name} (about a minute)...", file=sys.stderr)
            subprocess.run(["g++", "-O2", "-std=c++17", "-DNDEBUG", *DEFINES, "-DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION",
                            *inc, "-I", str(pkg), str(src), *objs, *libs, "-o", str(exe)], check=True)
            out = subprocess.run([str(exe), str(urdf)], capture_output=True, text=True, check=True).stdout.split()
            worst, pin_ns, id_ns, _ct_ns, w_raw, ns_raw, w_snap, ns_snap = (float(x) for x in out)
            ours = man["functions"]["inverse_dynamics"]["ops"]
            o_raw, o_snap = count_ops(peers[0]), count_ops(peers[1])
            for name, ops, ns, w in (("Pinocchio rnea (C++)", None, pin_ns, 0.0),
                                     ("pin SX -> CasADi C", o_raw, ns_raw, w_raw),
                                     ("pin SX snapped -> CasADi C", o_snap, ns_snap, w_snap),
                                     ("ours: inverse_dynamics", ours, id_ns, worst)):
                rows.append([robot.name, robot.n, name, "" if ops is None else f"{ops['mul']}/{ops['add']}",
                             "" if ops is None else str(ops["trig"]), f"{ns:.1f}", f"{pin_ns / ns:.2f}",
                             "" if name.startswith("Pinocchio") else f"{w:.1e}"])
            ops_rows.append((robot.name, o_snap["mul"] / ours["mul"], ns_snap / id_ns, pin_ns / ns_snap))
    print("tau = RNEA(q, dq, ddq), double, gcc/g++ -O2, one process; ns per call: median of 31 repeats of "
          "20,000 calls on 64 states:")
    print(table(["robot", "n", "implementation", "mul/add", "sin/cos", "ns/call", "x Pinocchio", "max |tau - rnea|"],
                rows))
    print("\nthe two edges: straight-line code (Pinocchio C++ / pin SX snapped, ns) and the algorithm "
          "(pin SX snapped / ours, mul and ns):")
    for name, mul_ratio, ns_ratio, code_edge in ops_rows:
        print(f"  {name}: straight-line {code_edge:.2f}x; algorithm {mul_ratio:.2f}x mul, {ns_ratio:.2f}x ns")


if __name__ == "__main__":
    main()

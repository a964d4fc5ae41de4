"""Generated computed-torque / inverse-dynamics C against Pinocchio's own C++ rnea, one process, one run.

Builds a C++ program against the pin wheel's headers and libraries (cmeel.prefix) with Eigen
from cmeel-eigen (pip install cmeel-eigen), for the UR5 (6 joints) and the Panda (7 joints)
URDFs of example-robot-data. A linked build takes about a minute per robot, so this stays out
of the test suite. Run: .venv/bin/python benchmarks/pinocchio_rnea.py
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

from rfl_codegen.codegen.build import load_manifest, sources
from rfl_codegen.codegen.emit import GenOptions, generate
from rfl_codegen.codegen.templates import template_env
from rfl_codegen.control.design import make_design
from rfl_codegen.model.robot import load_robot
from rfl_codegen.report.format import table

ARMS = [("ur_description/urdf/ur5_robot.urdf", None), ("panda_description/urdf/panda.urdf", "panda_hand")]


def cmeel_prefix() -> Path:
    import pinocchio

    for parent in Path(pinocchio.__file__).resolve().parents:
        if (parent / "cmeel.prefix").is_dir():
            return parent / "cmeel.prefix"
    raise SystemExit("pin's cmeel.prefix not found")


def main():
    pre = cmeel_prefix()
    if not (pre / "include" / "eigen3").is_dir():
        raise SystemExit("Eigen headers missing: pip install -e .[bench] (cmeel-eigen, cmeel-urdfdom-headers)")
    rows = []
    with tempfile.TemporaryDirectory(prefix="rfl-pin-") as tmp:
        for rel, tip in ARMS:
            urdf = pre / "share" / "example-robot-data" / "robots" / rel
            robot = load_robot(str(urdf), tip=tip)
            _, pkg = generate(make_design(robot, [0.0] * robot.n, omega=[10.0] * robot.n), Path(tmp) / "gen",
                              GenOptions(controllers=("computed_torque",)))
            man = load_manifest(pkg)
            prefix = man["robot"]["prefix"]
            src = Path(tmp) / f"{prefix}_bench.cpp"
            src.write_text(template_env().get_template("cpp/pinocchio_bench.cpp.jinja2").render(
                banner="rfl_codegen benchmark harness", api_header=f"{prefix}.h", prefix=prefix, n=robot.n,
                joints=robot.joint_names, viscous=[repr(j.viscous) for j in robot.spec.joints]))
            objs = []
            for c in sources(pkg, man):
                o = Path(tmp) / (c.stem + ".o")
                subprocess.run(["gcc", "-O2", "-std=c99", "-c", str(c), "-I", str(pkg), "-o", str(o)], check=True)
                objs.append(str(o))
            exe = Path(tmp) / f"{prefix}_bench"
            print(f"building the Pinocchio harness for {robot.name} (about a minute)...", file=sys.stderr)
            subprocess.run(["g++", "-O2", "-std=c++17", "-DNDEBUG", "-DBOOST_MPL_LIMIT_LIST_SIZE=30",
                            "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30", "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS",
                            "-DBOOST_FUSION_INVOKE_MAX_ARITY=12", "-DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION",
                            "-DPINOCCHIO_WITH_URDFDOM",
                            "-I", str(pre / "include"), "-I", str(pre / "include" / "eigen3"),
                            "-I", str(pre / "include" / "urdfdom_headers"), "-I", str(pkg),
                            str(src), *objs, "-L", str(pre / "lib"), "-Wl,-rpath," + str(pre / "lib"),
                            "-lpinocchio_parsers", "-lpinocchio_default", "-lboost_filesystem", "-lm", "-o", str(exe)],
                           check=True)
            out = subprocess.run([str(exe), str(urdf)], capture_output=True, text=True, check=True).stdout.split()
            worst, pin_ns, id_ns, ct_ns = (float(x) for x in out)
            rows.append([robot.name, robot.n, f"{worst:.1e}", f"{pin_ns:.1f}", f"{id_ns:.1f}", f"{ct_ns:.1f}",
                         f"{pin_ns / id_ns:.2f}", f"{pin_ns / ct_ns:.2f}"])
    print("ns per call, median of 31 repeats of 20,000 calls, double, g++/gcc -O2, this machine:")
    print(table(["robot", "n", "max |tau| diff", "Pinocchio rnea", "generated inverse_dynamics",
                 "generated computed_torque", "speed-up ID", "speed-up CT"], rows))


if __name__ == "__main__":
    main()

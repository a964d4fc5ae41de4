"""The C under the compiler: worst-path stack sizes from the call graph, refusal under -ffast-math,
no symbol beyond <math.h> on the Cortex-M4F."""

import re

import pytest

from rfl_codegen import load_robot
from rfl_codegen.codegen.build import CORTEX_M4_FLAGS, STRICT_FLAGS, BuildError, nm_undefined, run
from rfl_codegen.codegen.emit import GenOptions, generate
from rfl_codegen.control.design import make_design

from .conftest import need_tool

MATH = {"sinf", "cosf", "sqrtf", "tanf", "atan2f", "expf", "logf", "powf", "fabsf", "sin", "cos", "sqrt"}


@pytest.fixture(scope="module")
def float_exo4(tmp_path_factory):
    need_tool("arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-nm")
    _, path = generate(make_design(load_robot("exo4")), tmp_path_factory.mktemp("gen"),
                       GenOptions(precision="float", footprint=True))
    return path


def _su_frames(pkg, tmp_path) -> dict[str, int]:
    frames = {}
    for src in sorted(pkg.glob("*.c")):
        obj = tmp_path / (src.stem + ".o")
        run(["arm-none-eabi-gcc", *CORTEX_M4_FLAGS, "-O2", "-std=c99", "-ffunction-sections", "-fdata-sections",
             "-fstack-usage", "-I", str(pkg), "-c", str(src), "-o", str(obj)])
        for line in (tmp_path / (src.stem + ".su")).read_text().splitlines():
            m = re.match(r".*:\d+:\d+:(\S+)\s+(\d+)\s+static", line)
            frames[m.group(1)] = int(m.group(2))
    return frames


def test_stack_is_the_worst_call_path(float_exo4, tmp_path):
    """Every frame on the way counts: the plain entry, its _r twin, the CasADi entry and the clones
    GCC made of CasADi's helpers (rfl_exo4_cg_f1.constprop.isra under u2 and u3)."""
    import json

    fp = json.loads((float_exo4 / "manifest.json").read_text())["footprint"]["functions"]
    frames = _su_frames(float_exo4, tmp_path)
    for name, f in fp.items():
        path = f["stack_path"]
        assert path[:3] == [f"rfl_exo4_{name}", f"rfl_exo4_{name}_r", f"rfl_exo4_cg_{name}"], (name, path)
        own = [max(v for k, v in frames.items() if k == p or k.startswith(p.split(".")[0] + "."))
               if p not in frames else frames[p] for p in path]
        assert f["stack_bytes"] == sum(own), (name, path, own)
        assert f["stack_bytes"] >= frames[f"rfl_exo4_{name}"] + frames[f"rfl_exo4_{name}_r"] > 0
    for name in ("u2", "u3"):
        assert any(".constprop" in p or ".isra" in p for p in fp[name]["stack_path"]), fp[name]
    assert "sinf" in fp["computed_torque"]["stack_library_calls"]


def test_call_graph_parser_takes_the_deepest_branch():
    from rfl_codegen.codegen.stack import CallGraph, stack_of

    g = CallGraph()
    g.add_file('node: { title: "a" label: "a\\nx.c:1:1\\n8 bytes (static)" }\n'
               'node: { title: "b" label: "b\\nx.c:2:1\\n16 bytes (static)" }\n'
               'node: { title: "c" label: "c\\nx.c:3:1\\n40 bytes (static)" }\n'
               'node: { title: "sinf" label: "sinf\\nmath.h:1:1" shape : ellipse }\n'
               'edge: { sourcename: "a" targetname: "b" }\nedge: { sourcename: "a" targetname: "c" }\n'
               'edge: { sourcename: "b" targetname: "sinf" }\n')
    assert stack_of(g, "a") == {"bytes": 48, "path": ["a", "c"], "library": ["sinf"], "bounded": True}
    g.add_file('edge: { sourcename: "c" targetname: "a" }\n')
    assert stack_of(g, "a")["bounded"] is False


@pytest.mark.parametrize("flag", ["-ffast-math", "-ffinite-math-only", "-Ofast"])
@pytest.mark.parametrize("cc", ["gcc", "arm-none-eabi-gcc"])
def test_fast_math_is_refused(float_exo4, tmp_path, cc, flag):
    need_tool(cc)
    extra = CORTEX_M4_FLAGS if cc.startswith("arm") else []
    with pytest.raises(BuildError, match="do not compile with -ffast-math"):
        run([cc, *extra, *STRICT_FLAGS, "-O2", flag, "-I", str(float_exo4), "-c", str(float_exo4 / "rfl_exo4.c"),
             "-o", str(tmp_path / "x.o")])


def test_cortex_m4_objects_need_only_maths(float_exo4, tmp_path):
    """No compiler-made memset (the failure path zeroes through a volatile pointer): beyond the
    package's own symbols, only <math.h>."""
    for src in sorted(float_exo4.glob("*.c")):
        obj = tmp_path / (src.stem + ".o")
        run(["arm-none-eabi-gcc", *CORTEX_M4_FLAGS, *STRICT_FLAGS, "-O2", "-I", str(float_exo4), "-c", str(src),
             "-o", str(obj)])
        extern = {s for s in nm_undefined(obj, "arm-none-eabi-nm") if not s.startswith("rfl_exo4_")}
        assert extern <= MATH, (src.name, extern - MATH)

"""MISRA C:2012 (#24 item 1): cppcheck's MISRA addon on generated packages finds nothing outside the
deviation record of docs/misra.md (the template code: nothing at all), and the post-pass over
CasADi's body changes no floating-point operation: the package built with the unmodified C gives
bit-identical outputs on the cross-check states, host and emulated Cortex-M, double and float."""

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rfl_codegen import load_robot
from rfl_codegen.codegen.build import CLibrary, contract_flags, load_manifest, run, sources
from rfl_codegen.codegen.casadi_c import casadi_code
from rfl_codegen.codegen.crosscheck import check_states, reference_outputs
from rfl_codegen.codegen.emit import GenOptions, generate
from rfl_codegen.codegen.misra import run_misra
from rfl_codegen.control.design import make_design

from .conftest import need_tool
from .test_combinations import ALL
from .test_combinations import options as combination

DOC = Path(__file__).resolve().parents[1] / "docs" / "misra.md"
# option sets (robot, GenOptions): both precisions, every function kind, saturation, run-time parameters
# in both forms, no CSE, a user prefix; the certified region is covered by test_region_package below
CASES = {
    "exo4-float-default": ("exo4", GenOptions(precision="float")),
    "exo4-double-all-saturate-runtime": ("exo4", GenOptions(precision="double", functions=("all",), saturate=True,
                                                            runtime_params=True)),
    "puma560-float-subset-nocse-factored": ("puma560", GenOptions(
        precision="float", functions=("u3", "computed_torque", "mass_matrix", "gravity_torque"), cse=False,
        runtime_params=True, param_form="factored", prefix="arm")),
    "pendulum1-double-one-function": ("pendulum1", GenOptions(precision="double", functions=("taylor_pd",),
                                                              saturate=True)),
}


def deviations() -> dict[str, dict]:
    """The deviation record: docs/misra.md's table rows ``| rule | category | files | where | why |``."""
    text = DOC.read_text()
    table = text.split("## Deviation record", 1)[1].split("\n## ", 1)[0]
    out = {}
    for line in table.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 5 and re.fullmatch(r"\d+\.\d+", cells[0]):
            out[cells[0]] = {"category": cells[1], "files": cells[2], "where": cells[3], "why": cells[4]}
    return out


def _unrecorded(findings, prefix):
    """Findings the record does not cover: any in the template files, any rule not recorded for the file."""
    rec = deviations()
    bad = []
    for f in findings:
        d = rec.get(f.rule)
        template = f.file in (f"{prefix}.c", f"{prefix}.h", f"{prefix}_casadi.h", "misra_client.c")
        if template or d is None or f"{{prefix}}{f.file[len(prefix):]}" not in d["files"]:
            bad.append(str(f))
    return bad


@pytest.fixture(scope="module")
def packages(tmp_path_factory):
    root = tmp_path_factory.mktemp("misra")
    return {k: generate(make_design(load_robot(r)), root / k, o)[1] for k, (r, o) in CASES.items()}


def test_the_record_has_no_mandatory_rule_and_reasons():
    for rule, d in deviations().items():
        assert d["category"] in ("Required", "Advisory"), (rule, d)  # mandatory rules admit no deviation
        assert d["where"] and len(d["why"]) > 20, rule


@pytest.mark.parametrize("case", list(CASES))
def test_no_finding_outside_the_record(packages, case):
    need_tool("cppcheck")
    pkg = packages[case]
    findings = run_misra(pkg)
    assert _unrecorded(findings, load_manifest(pkg)["robot"]["prefix"]) == []


# every combination with RFL_MISRA_ALL=1 (96 packages, about 10 minutes); by default two spread over them, so
# that nothing is skipped (CI turns a skip into a failure) and the suite stays short
@pytest.mark.parametrize("bits", ALL if os.environ.get("RFL_MISRA_ALL") == "1" else ALL[::48])
def test_every_option_combination(tmp_path, bits):
    """The 96 combinations of tests/test_combinations.py (precision, saturate, run-time parameters, CSE,
    function list, fp-contract): no finding outside the record."""
    need_tool("cppcheck")
    pkg = generate(make_design(load_robot("exo4")), tmp_path, combination(bits))[1]
    assert _unrecorded(run_misra(pkg), "rfl_exo4") == []


def test_region_package(tmp_path):
    """The certified region's status test (its own helper and header macros), through the CLI."""
    need_tool("cppcheck")
    doc = tmp_path / "pendulum1.json"
    cli = [sys.executable, "-m", "rfl_codegen"]
    r = subprocess.run([*cli, "analyze", "pendulum1", "--reference", "setpoint", "--json"], capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    doc.write_text(r.stdout)
    r = subprocess.run([*cli, "generate", "pendulum1", "--out", str(tmp_path / "g"), "--precision", "float",
                        "--functions", "taylor_pd,u1", "--certified-region", str(doc)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    pkg = tmp_path / "g" / "pendulum1"
    assert "OUT_OF_REGION" in (pkg / "rfl_pendulum1.c").read_text()
    assert _unrecorded(run_misra(pkg), "rfl_pendulum1") == []


def test_the_addon_sees_what_the_post_pass_removes(packages, tmp_path):
    """The check can fail: CasADi's C without the post-pass has findings (token pasting 20.10, functions
    without a prior declaration 8.4, several returns 15.5) that the record does not cover."""
    need_tool("cppcheck")
    pkg = _unmodified(packages["exo4-float-default"], tmp_path / "raw")
    findings = run_misra(pkg)
    rules = {f.rule for f in findings if f.file.endswith("_casadi.c")}
    assert {"20.10", "8.4", "15.5"} <= rules, rules
    assert _unrecorded(findings, "rfl_exo4")


# ------------------------------------------------------------ bit identity


def _unmodified(pkg: Path, out: Path) -> Path:
    """A copy of the package whose CasADi source holds CasADi's C without the MISRA post-pass (the same
    functions, regenerated from the manifest's design: the algorithm is deterministic)."""
    from rfl_codegen.codegen.emit import render_package
    from rfl_codegen.codegen.manifest import design_from_manifest, options_of

    man = load_manifest(pkg)
    robot = load_robot(man["robot"]["name"])
    rendered = render_package(design_from_manifest(robot, man), options_of(man))
    prefix = man["robot"]["prefix"]
    name = f"{prefix}_casadi.c"
    shipped = (pkg / name).read_text()
    assert rendered.files[name].decode() == shipped  # the same package, re-rendered
    raw = casadi_code(rendered.functions, f"{prefix}_cg", man["options"]["precision"], post_pass=False)
    head = shipped[: shipped.index("\n\n", shipped.index(f"#define casadi_int {prefix.upper()}_CG_INT")) + 2]
    out.mkdir(parents=True)
    for f in pkg.iterdir():
        (out / f.name).write_bytes(f.read_bytes())
    (out / name).write_text(head + raw)
    assert (out / name).read_text() != shipped
    return out


def _shared(pkg: Path, tmp: Path) -> Path:
    man = load_manifest(pkg)
    so = tmp / f"lib{man['robot']['prefix']}.so"
    run(["gcc", "-std=c99", "-O2", *contract_flags(man), "-fPIC", "-shared", "-I", str(pkg),
         *map(str, sources(pkg, man)), "-o", str(so), "-lm"])
    return so


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a).view(np.uint32 if a.dtype == np.float32 else np.uint64)


@pytest.mark.parametrize("case", ["exo4-float-default", "exo4-double-all-saturate-runtime",
                                  "puma560-float-subset-nocse-factored"])
def test_post_pass_outputs_are_bit_identical_on_the_host(packages, tmp_path, case):
    need_tool("gcc")
    pkg = packages[case]
    raw = _unmodified(pkg, tmp_path / "raw" / "p")
    man = load_manifest(pkg)
    robot = load_robot(man["robot"]["name"])
    a = CLibrary(_shared(pkg, tmp_path), man)
    b = CLibrary(_shared(raw, tmp_path / "raw"), man)
    X = check_states(robot, man, 200, seed=5)
    for name, (cols, _) in reference_outputs(robot, man, X, a.dtype).items():
        for k in range(len(X["q"])):
            sa, (ya,) = a.call(name, *[c[k] for c in cols])
            sb, (yb,) = b.call(name, *[c[k] for c in cols])
            assert sa == sb and np.array_equal(_bits(ya), _bits(yb)), (name, k, ya, yb)


@pytest.mark.parametrize("tname,case", [("cortex-m4", "exo4-float-default"),
                                        ("cortex-m0", "puma560-float-subset-nocse-factored"),
                                        ("cortex-m7", "exo4-double-all-saturate-runtime")])
def test_post_pass_outputs_are_bit_identical_on_the_target(packages, tmp_path, tname, case):
    """The vector program prints every output with round-trip precision (%.9e float, %.17e double):
    equal text is equal bits."""
    need_tool("arm-none-eabi-gcc", "qemu-system-arm")
    from rfl_codegen.codegen.firmware import _quantize, build_firmware, render_vectors_main, run_qemu

    pkg = packages[case]
    raw = _unmodified(pkg, tmp_path / "raw" / "p")
    man = load_manifest(pkg)
    X = _quantize(check_states(load_robot(man["robot"]["name"]), man, 40, seed=5), man["options"]["precision"])
    main = render_vectors_main(pkg, man, X)
    outs = [run_qemu(build_firmware(p, tmp_path / tag, main, target_name=tname), target_name=tname)
            for tag, p in (("a", pkg), ("b", raw))]
    assert "done" in outs[0] and len(outs[0].splitlines()) > 40
    assert outs[0] == outs[1]

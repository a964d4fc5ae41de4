"""Every combination of the generation options, cross-checked: all 96 of precision x saturate x
runtime-params x no-cse x function list (the default, what firmware needs; ``all``; a --functions subset
mixing controllers and plant functions) x fp-contract on the host (each compiled once, few samples), and a
pairwise-covering subset of them on the emulated Cortex-M4F (where fp-contract fuses multiply-adds; the
host's x86-64 baseline has no FMA instruction, so there it builds the same code)."""

import itertools
from concurrent.futures import ThreadPoolExecutor

import pytest

from rfl_codegen import load_robot
from rfl_codegen.codegen.build import CLibrary, compile_shared, load_manifest
from rfl_codegen.codegen.crosscheck import crosscheck_library
from rfl_codegen.codegen.emit import GenOptions, generate
from rfl_codegen.codegen.options import PLANT_FUNCTIONS
from rfl_codegen.control.design import make_design
from rfl_codegen.control.registry import CONTROLLERS

from .conftest import need_tool

FACTORS = ("precision", "saturate", "runtime_params", "no_cse", "functions", "fp_contract")
LEVELS = ("01", "01", "01", "01", "012", "01")
# --functions: None (the default: every controller, no plant), everything, a subset of both kinds
FUNCTIONS = (None, ("all",), ("u3", "computed_torque", "mass_matrix", "gravity_torque"))
EXPECTED = (set(CONTROLLERS), set(CONTROLLERS) | set(PLANT_FUNCTIONS), set(FUNCTIONS[2]))
# a strength-2 covering array of five two-level factors and one three-level factor: every pair of
# levels of every two factors (found by search: no 6-row array exists for this extension of the earlier one)
PAIRWISE = ("000001", "001111", "010120", "101021", "110011", "111100", "000010")


def options(bits) -> GenOptions:
    prec, sat, rt, nocse, fns, fma = (int(b) for b in bits)
    return GenOptions(precision=("double", "float")[prec], saturate=bool(sat), runtime_params=bool(rt),
                      cse=not nocse, functions=FUNCTIONS[fns], fp_contract=bool(fma))


ALL = ["".join(b) for b in itertools.product(*LEVELS)]


def _check(rows, bits):
    assert {r.function for r in rows} == EXPECTED[int(bits[4])], bits
    bad = [r for r in rows if not r.ok]
    assert not bad, (bits, bad)


def test_pairwise_array_covers_every_pair():
    for i, j in itertools.combinations(range(len(FACTORS)), 2):
        assert {(r[i], r[j]) for r in PAIRWISE} == set(itertools.product(LEVELS[i], LEVELS[j])), (i, j)


def test_every_combination_on_the_host(tmp_path):
    """Saturating packages included: the reference clamps like the C (and enough samples saturate)."""
    need_tool("gcc")
    robot = load_robot("exo4")
    design = make_design(robot)
    pkgs = {bits: generate(design, tmp_path / bits, options(bits))[1] for bits in ALL}

    def build(bits):
        return bits, compile_shared(pkgs[bits], tmp_path / f"b{bits}")

    with ThreadPoolExecutor(max_workers=4) as pool:
        libs = dict(pool.map(build, ALL))
    saturated = 0
    for bits in ALL:
        lib = CLibrary(libs[bits], load_manifest(pkgs[bits]))
        rows = crosscheck_library(lib, robot, samples=40, seed=7)
        _check(rows, bits)
        if options(bits).saturate:
            st, (tau,) = lib.call("u3", *([robot.configuration("operating_point")] * 2),
                                  *([robot.configuration("operating_point") + 1.0] + [[0.0] * 4] * 2),
                                  *([lib_params(lib, "u3")] if options(bits).runtime_params else []))
            saturated += st == 1
    assert saturated == len(ALL) // 2


def lib_params(lib, name):
    from rfl_codegen.codegen.crosscheck import reference_functions

    return reference_functions(load_robot("exo4"), lib.manifest)["params"][name]


@pytest.mark.parametrize("bits", PAIRWISE)
def test_pairwise_combinations_on_cortex_m4(tmp_path, bits):
    need_tool("arm-none-eabi-gcc", "qemu-system-arm")
    from rfl_codegen.codegen.firmware import crosscheck_firmware

    robot = load_robot("exo4")
    _, pkg = generate(make_design(robot), tmp_path / "gen", options(bits))
    _check(crosscheck_firmware(pkg, robot, tmp_path / "fw", samples=16, seed=3), bits)


def test_fp_contract_reaches_every_build_and_fuses_on_the_cortex_m4(tmp_path):
    """--fp-contract: the build files carry the flag, and the target object has fused multiply-adds exactly then."""
    import subprocess

    from rfl_codegen.codegen.build import CORTEX_M4_FLAGS, contract_flags

    robot = load_robot("exo4")
    design = make_design(robot)
    fused = {}
    for fma in (False, True):
        _, pkg = generate(design, tmp_path / f"g{int(fma)}", GenOptions(precision="float", fp_contract=fma))
        man = load_manifest(pkg)
        mk = next(pkg.glob("*.mk")).read_text()
        cm = (pkg / "CMakeLists.txt").read_text()
        assert ("-ffp-contract=fast" in mk) == fma and ("-ffp-contract=fast" in cm) == fma
        assert "C_EXTENSIONS OFF" in cm  # gnu99 would contract by default
        assert contract_flags(man) == (["-ffp-contract=fast"] if fma else ["-ffp-contract=off"])
        assert GenOptions.from_dict(man["options"]).fp_contract == fma
        need_tool("arm-none-eabi-gcc")
        obj = tmp_path / f"o{int(fma)}.o"
        src = next(p for p in pkg.glob("*_casadi.c"))
        subprocess.run(["arm-none-eabi-gcc", *CORTEX_M4_FLAGS, "-O2", "-std=c99", *contract_flags(man), "-I", str(pkg),
                        "-c", str(src), "-o", str(obj)], check=True)
        dis = subprocess.run(["arm-none-eabi-objdump", "-d", str(obj)], check=True, capture_output=True, text=True).stdout
        fused[fma] = sum(dis.count(op) for op in ("vfma.f32", "vfms.f32", "vfnma.f32", "vfnms.f32"))
    assert fused[False] == 0 and fused[True] > 0, fused

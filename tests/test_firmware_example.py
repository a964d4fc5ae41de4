"""docs/c-api.md opens with an integration example (a control ISR calling the controller, checking its
status bits, the safe state): it compiles without a warning against the committed exo4 float package
for every Cortex-M target and the host (#24 item 3)."""

import re
from pathlib import Path

import pytest

from rfl_codegen.codegen.build import STRICT_FLAGS, run
from rfl_codegen.codegen.targets import TARGETS

from .conftest import need_tool

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "generated" / "float" / "exo4"


def example() -> str:
    text = (ROOT / "docs" / "c-api.md").read_text()
    head = text.split("\n## ", 1)[0]  # the opening, before the first section
    blocks = re.findall(r"```c\n(.*?)```", head, re.S)
    assert len(blocks) == 1, "docs/c-api.md should open with one C example"
    return blocks[0]


def test_example_is_about_twenty_lines_and_checks_the_status():
    src = example()
    assert 15 <= len(src.strip().splitlines()) <= 35
    assert "rfl_exo4_taylor_pd(" in src and "status < 0" in src and "RFL_EXO4_SATURATED" in src


@pytest.mark.parametrize("tname", ["host", *TARGETS])
def test_example_compiles(tmp_path, tname):
    cc = "gcc" if tname == "host" else "arm-none-eabi-gcc"
    need_tool(cc)
    src = tmp_path / "isr.c"
    src.write_text(example())
    flags = [] if tname == "host" else list(TARGETS[tname].flags)
    for f in (src, PKG / "rfl_exo4.c", PKG / "rfl_exo4_casadi.c"):
        run([cc, *flags, *STRICT_FLAGS, "-O2", "-I", str(PKG), "-c", str(f), "-o", str(tmp_path / (f.stem + ".o"))])
    syms = run(["nm" if tname == "host" else "arm-none-eabi-nm", "-u", str(tmp_path / "isr.o")]).stdout.split()
    assert "rfl_exo4_taylor_pd" in syms and "engage_brake" in syms

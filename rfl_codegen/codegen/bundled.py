"""Regenerate the committed output in ``generated/``: pendulum1 and exo4 at the paper's
operating points and Lambdas, in double and float, with every function (``--functions all``:
the controllers and the plant functions, for software-in-the-loop users of the committed C).
Usage: python -m rfl_codegen.codegen.bundled DIR"""

from __future__ import annotations

import sys

from ..control.design import make_design
from ..model.robot import load_robot
from .build import which
from .emit import GenOptions, generate

BUNDLED = ("pendulum1", "exo4")


def regenerate(out: str = "generated") -> list:
    paths = []
    footprint = which("arm-none-eabi-gcc") is not None
    if not footprint:
        print("note: arm-none-eabi-gcc not found; manifests get no footprint", file=sys.stderr)
    for precision in ("double", "float"):
        for name in BUNDLED:
            design = make_design(load_robot(name))
            _, path = generate(design, f"{out}/{precision}", GenOptions(precision=precision, functions=("all",),
                                                                                footprint=footprint))
            paths.append(path)
            print(f"wrote {path}/")
    return paths


if __name__ == "__main__":
    regenerate(sys.argv[1] if len(sys.argv) > 1 else "generated")


__all__ = ["BUNDLED", "regenerate"]

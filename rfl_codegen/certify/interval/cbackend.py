"""The interval evaluator's arithmetic compiled to C (``_kernels.c``), loaded with ctypes.

:class:`~.function.IntervalFunction` runs its program in segments: the instructions ``_kernels.c`` implements
(+, -, *, /, constants, squares, square roots: over 90% of a robot's programs) in one C call per segment,
the rest (sin, cos, pow, ...) with the numpy kernels of :mod:`.ops`.  The C kernels compute exactly what the
numpy ones do, bit for bit (``tests/test_interval_c.py``), so the enclosures are the same; only the time
changes (the numpy evaluator pays about 15 us of call overhead per instruction and box batch).

The library is compiled once per process, on first use, with the C compiler of the machine (``$CC``, else
``cc``, ``gcc`` or ``clang``; about 0.3 s) in a temporary folder that is removed once it is loaded: nothing is
left on disk.  Without a compiler, or with ``RFL_INTERVAL_BACKEND=python``, everything runs in numpy: slower,
the same results.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

import numpy as np

__all__ = ["OPCODES", "library", "reset"]

SOURCE = Path(__file__).with_name("_kernels.c")
FLAGS = ["-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math", "-std=c99"]

# the opcodes of _kernels.c
OPCODES = {"INPUT": 0, "OUTPUT": 1, "CONST": 2, "add": 3, "sub": 4, "mul": 5, "div": 6, "neg": 7, "sq": 8,
           "twice": 9, "mul_const": 10, "add_const": 11, "sub_const": 12, "rsub_const": 13, "div_const": 14,
           "inv": 15, "assign": 16, "sqrt": 17}

_lock = threading.Lock()
_lib = None
_tried = False
#: why the C backend is not in use (None while it is, or before the first try)
why_not: str | None = None


def _compiler() -> str | None:
    cc = os.environ.get("CC")
    if cc and shutil.which(cc.split()[0]):
        return cc
    for c in ("cc", "gcc", "clang"):
        if shutil.which(c):
            return c
    return None


def _load(cc: str):
    """Compile into a temporary folder, load, and remove the folder (the loaded library stays mapped)."""
    with tempfile.TemporaryDirectory(prefix="rfl-interval-") as d:
        lib = Path(d) / "interval_kernels.so"
        r = subprocess.run(cc.split() + FLAGS + [str(SOURCE), "-o", str(lib), "-lm"], capture_output=True,
                           text=True, timeout=120)
        if r.returncode != 0:
            raise OSError(f"{cc} failed: {r.stderr.strip()[:300]}")
        return ctypes.CDLL(str(lib))


def library():
    """The loaded kernels (ctypes), or None (then :data:`why_not` says why)."""
    global _lib, _tried, why_not
    if _tried:
        return _lib
    with _lock:
        if _tried:
            return _lib
        try:
            if os.environ.get("RFL_INTERVAL_BACKEND", "c").lower() == "python":
                raise OSError("RFL_INTERVAL_BACKEND=python")
            cc = _compiler()
            if cc is None:
                raise OSError("no C compiler found ($CC, cc, gcc, clang)")
            lib = _load(cc)
            f = lib.rfl_interval_run
            i32, dp = np.ctypeslib.ndpointer(np.int32, flags="C"), np.ctypeslib.ndpointer(np.float64, flags="C")
            f.argtypes = [ctypes.c_int, i32, i32, i32, i32, dp, dp, dp, ctypes.c_long, dp, dp, dp, dp]
            f.restype = None
            _lib = f
            why_not = None
        except (OSError, subprocess.SubprocessError, AttributeError) as exc:
            _lib, why_not = None, str(exc)
        _tried = True
    return _lib


def reset() -> None:
    """Forget the loaded library (the next use tries again, reading ``RFL_INTERVAL_BACKEND`` afresh)."""
    global _lib, _tried, why_not
    with _lock:
        _lib, _tried, why_not = None, False, None

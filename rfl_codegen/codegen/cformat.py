"""C formatting: identifiers, comments and literals from spec data (imports nothing else of codegen).

Nothing from a spec reaches C except through these functions.
"""

from __future__ import annotations

import re
import unicodedata

import numpy as np

from ..errors import GenerationError

_MATH = ("sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "exp", "log", "sqrt",
         "pow", "fabs", "floor", "ceil", "fmod", "fmin", "fmax", "copysign", "erf", "expm1", "log1p", "hypot")
_MATH_RE = re.compile(r"(?<![\w.])(" + "|".join(_MATH) + r")\(")
_LITERAL_RE = re.compile(r"(?<![\w.])(\d+\.\d*(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+|\.\d+(?:[eE][+-]?\d+)?)(?![\w.])")


def c_identifier(name: str) -> str:
    """A safe lower-case identifier part from any spec name: ASCII letters, digits and single
    underscores, starting with a letter.  It is only ever used after the ``rfl_`` prefix, so C
    keywords ("int", "main") are harmless and kept as they are."""
    s = unicodedata.normalize("NFKD", name).encode("ascii", "ignore").decode("ascii").lower()
    s = re.sub(r"[^a-z0-9]+", "_", s).strip("_")
    s = re.sub(r"_+", "_", s)
    if not s:
        s = "robot"
    if s[0].isdigit():
        s = "r" + s
    return s


def c_comment(text: str) -> str:
    """Text safe inside a C block comment: printable ASCII, no comment terminators."""
    s = unicodedata.normalize("NFKD", text).encode("ascii", "replace").decode("ascii")
    s = "".join(ch if 32 <= ord(ch) < 127 else "?" for ch in s)
    return s.replace("*/", "* /").replace("/*", "/ *").replace("??", "? ?")


def c_string(text: str) -> str:
    """``text`` as a C string literal: its UTF-8 bytes, printable ASCII as is except ``"``, ``\\`` and
    ``?`` (no trigraphs), escaped, and ``*`` (no ``*/`` or ``/*`` in the file, even in a string), every
    other byte as a three-digit octal escape (which cannot run on into the next character, unlike ``\\x``)."""
    out = []
    for b in text.encode("utf-8"):
        ch = chr(b)
        if ch in '"\\?':
            out.append("\\" + ch)
        elif 32 <= b < 127 and ch != "*":
            out.append(ch)
        else:
            out.append(f"\\{b:03o}")
    return '"' + "".join(out) + '"'


def c_literal(x: float, precision: str) -> str:
    """``x`` as a C literal of ``precision`` ("double" or "float"), exactly round-tripping."""
    x = float(x)
    if not np.isfinite(x):
        raise GenerationError(f"cannot emit a non-finite constant ({x}): check the spec and the design options")
    if precision == "float":
        with np.errstate(over="ignore"):
            f = np.float32(x)
        if not np.isfinite(f):
            raise GenerationError(f"the constant {x!r} does not fit a C float (largest "
                                  f"{float(np.finfo(np.float32).max):.8g}): check the spec and the design options "
                                  "(gains, Lambdas), or use --precision double")
        s = np.format_float_scientific(f, unique=True, trim="0")
        return s + "f"
    s = repr(x)
    return s if any(c in s for c in ".en") else s + ".0"


_NONFINITE_RE = re.compile(r"(?<![\w.])(inf|nan|INFINITY|NAN|HUGE_VAL)(?!\w)")


def require_finite_code(code: str) -> str:
    """``code`` unchanged if it has no non-finite constant (CasADi writes ``inf``/``nan`` for a constant
    that overflowed while it simplified); else GenerationError naming the first."""
    m = _NONFINITE_RE.search(re.sub(r"/\*.*?\*/", "", code, flags=re.S))
    if m:
        raise GenerationError(f"a constant of the generated code is {m.group(1)} (it overflowed the C double): check "
                              "the spec and the design options (gains, Lambdas)")
    return code


def float_c(code: str) -> str:
    """Make CasADi's C single precision for real: sinf/cosf/... and float literals."""
    code = _MATH_RE.sub(lambda m: m.group(1) + "f(", code)
    return _LITERAL_RE.sub(lambda m: c_literal(float(m.group(1)), "float"), code)


__all__ = ["c_comment", "c_identifier", "c_literal", "c_string", "float_c", "require_finite_code"]

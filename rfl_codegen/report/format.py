"""Plain-text formatting of matrices and tables for the CLI."""

from __future__ import annotations

import json
import math

import numpy as np


def fmt_num(x: float, digits: int = 6) -> str:
    if x == 0:
        return "0"
    if not math.isfinite(x):
        return str(x)
    return f"{x:.{digits}g}"


NOISE = 1e-12  # relative to the largest entry: rounding residue, printed as 0 in text (JSON keeps the value)


def _clean(a: np.ndarray) -> np.ndarray:
    """``a`` with the entries below :data:`NOISE` times its largest finite magnitude set to 0 (for text)."""
    fin = np.abs(a[np.isfinite(a)])
    top = float(fin.max()) if fin.size else 0.0
    return np.where(np.isfinite(a) & (np.abs(a) <= NOISE * top), 0.0, a)


def matrix(name: str, a, unit: str = "", digits: int = 6, labels: list[str] | None = None) -> str:
    """An aligned matrix (or vector) block with a title line; row labels as wide as the longest, and the
    rounding residue of the computation (below 1e-12 of the largest entry) printed as 0."""
    a = _clean(np.atleast_2d(np.asarray(a, dtype=float)))
    cells = [[fmt_num(float(x), digits) for x in row] for row in a]
    width = max(len(c) for row in cells for c in row)
    head = f"{name}" + (f"  [{unit}]" if unit else "")
    lines = [head]
    lw = max((len(str(x)) for x in labels), default=0) if labels else 0
    for i, row in enumerate(cells):
        lab = f"{labels[i]:>{lw}s} " if labels else "  "
        lines.append(lab + "[ " + "  ".join(c.rjust(width) for c in row) + " ]")
    return "\n".join(lines)


def vector(name: str, v, unit: str = "", digits: int = 6, labels: list[str] | None = None) -> str:
    v = np.asarray(v, dtype=float).reshape(-1, 1)
    return matrix(name, v, unit, digits, labels)


def eigenvalues(ev, digits: int = 4) -> str:
    """Eigenvalues for text: a pair of complex conjugates as ``a +- bj``, and an imaginary part below 1e-6 of
    the eigenvalue's magnitude (the solver's rounding: a double root splits by about sqrt(eps)) dropped."""
    ev = [complex(z) for z in np.asarray(ev).reshape(-1)]
    out, used = [], [False] * len(ev)
    for i, z in enumerate(ev):
        if used[i]:
            continue
        used[i] = True
        if abs(z.imag) <= 1e-6 * max(1.0, abs(z)):  # a double root splits by ~sqrt(eps) |z|
            out.append(fmt_num(z.real, digits))
            continue
        j = next((k for k in range(i + 1, len(ev)) if not used[k] and abs(ev[k] - z.conjugate()) <= 1e-9 * max(1.0, abs(z))),
                 None)
        if j is not None:
            used[j] = True
            out.append(f"{fmt_num(z.real, digits)} +- {fmt_num(abs(z.imag), digits)}j")
        else:
            out.append(f"{fmt_num(z.real, digits)}{z.imag:+.{digits}g}j")
    return ", ".join(out)


def describe_reference(spec: str) -> str:
    """``spec`` for titles and text: a set-point's values at 4 digits (bare ``setpoint``: pi/4 on every joint)."""
    if spec == "setpoint":
        return "setpoint (pi/4 on every joint)"
    if spec.startswith("setpoint:"):
        try:
            return "setpoint:" + ",".join(f"{float(x):.4g}" for x in spec.split(":", 1)[1].split(","))
        except ValueError:
            return spec
    return spec


def table(headers: list[str], rows: list[list], align: str | None = None) -> str:
    """A Markdown-compatible pipe table."""
    cols = list(zip(*([headers] + [[str(c) for c in r] for r in rows]))) if rows else [[h] for h in headers]
    widths = [max(len(str(c)) for c in col) for col in cols]
    align = align or ("l" + "r" * (len(headers) - 1))

    def line(cells):
        out = []
        for c, w, a in zip(cells, widths, align):
            out.append(str(c).ljust(w) if a == "l" else str(c).rjust(w))
        return "| " + " | ".join(out) + " |"

    sep = "|" + "|".join(("-" * (w + 1) + ":" if a == "r" else ":" + "-" * (w + 1)) for w, a in zip(widths, align)) + "|"
    return "\n".join([line(headers), sep] + [line(r) for r in rows])


def to_jsonable(obj):
    """numpy arrays and scalars to plain lists/floats, recursively."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, float) and not math.isfinite(obj):
        return None if math.isnan(obj) else ("inf" if obj > 0 else "-inf")
    return obj


def dumps(obj) -> str:
    return json.dumps(to_jsonable(obj), indent=2, sort_keys=True)


__all__ = ["NOISE", "describe_reference", "dumps", "eigenvalues", "fmt_num", "matrix", "table", "to_jsonable", "vector"]

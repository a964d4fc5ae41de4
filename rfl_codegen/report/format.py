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


def matrix(name: str, a, unit: str = "", digits: int = 6, labels: list[str] | None = None) -> str:
    """An aligned matrix (or vector) block with a title line."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    cells = [[fmt_num(float(x), digits) for x in row] for row in a]
    width = max(len(c) for row in cells for c in row)
    head = f"{name}" + (f"  [{unit}]" if unit else "")
    lines = [head]
    for i, row in enumerate(cells):
        lab = f"{labels[i]:>12s} " if labels else "  "
        lines.append(lab + "[ " + "  ".join(c.rjust(width) for c in row) + " ]")
    return "\n".join(lines)


def vector(name: str, v, unit: str = "", digits: int = 6, labels: list[str] | None = None) -> str:
    v = np.asarray(v, dtype=float).reshape(-1, 1)
    return matrix(name, v, unit, digits, labels)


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


__all__ = ["dumps", "fmt_num", "matrix", "table", "to_jsonable", "vector"]

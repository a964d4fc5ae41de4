"""CasADi's generated C for a package, and the MISRA C:2012 post-pass over it (docs/misra.md).

:func:`casadi_code` is what ``{prefix}_casadi.c`` holds: CasADi's code generator, our earlier
substitutions (no null checks, one ``casadi_real``/``casadi_int``, float maths), then
:func:`misra_pass`.  The pass rearranges declarations and boilerplate and never touches an
expression: every line of an algorithm function that computes something is copied as it is
(``tests/test_misra.py`` proves the outputs bit-identical to the C without the pass).
"""

from __future__ import annotations

import re

import casadi as ca

from .cformat import float_c, require_finite_code

PARAMS = ("arg", "res", "iw", "w", "mem")
_ALGO = re.compile(r"^static int (casadi_f\d+)\(")
_HELPER = re.compile(r"^casadi_real (casadi_\w+)\(")
_PREFIXED = re.compile(r"^#define (casadi_\w+) CASADI_PREFIX\((\w+)\)$")
_DECL = re.compile(r"^(\s*)casadi_real ((?:a\d+, )*a\d+);$")


def casadi_code(funcs: dict[str, ca.Function], cg_prefix: str, real: str, post_pass: bool = True) -> str:
    """The C of ``funcs`` (CasADi names ``{cg_prefix}_<name>``) in ``real`` precision; with
    ``post_pass`` False the same C without :func:`misra_pass` (what the bit-identity test compares)."""
    cg = ca.CodeGenerator(cg_prefix, {"with_export": False, "casadi_int": "int", "casadi_real": real,
                                      "with_header": False, "avoid_stack": False})
    for f in funcs.values():
        cg.add(f)
    code = cg.dump()
    # our API wrappers always pass every argument and result pointer: drop CasADi's null
    # checks, which cost a branch per access and make GCC duplicate the whole algorithm
    code = re.sub(r"arg\[(\d+)\]\? arg\[\1\]\[(\d+)\] : 0", r"arg[\1][\2]", code)
    code = re.sub(r"if \(res\[(\d+)\]!=0\) (res\[\1\]\[\d+\]=)", r"\2", code)
    # casadi_real/casadi_int are defined once, by our template
    code = re.sub(r"^#ifndef casadi_(real|int)\n#define casadi_\1 \w+\n#endif\n\n?", "", code, flags=re.M)
    code = require_finite_code(code)
    if real == "float":
        code = float_c(code)
    return misra_pass(code, cg_prefix, list(funcs)) if post_pass else code


def _chunks(code: str) -> list[tuple[bool, list[str]]]:
    """Top-level pieces of CasADi's C: (True, a function definition: lines up to its closing brace
    at depth 0), or (False, a single other line: preprocessor, comment, declaration, blank)."""
    lines = code.split("\n")
    out, i = [], 0
    while i < len(lines):
        ln = lines[i]
        if re.match(r"^[A-Za-z].*\)\s*\{", ln):
            depth, j = 0, i
            while True:
                depth += lines[j].count("{") - lines[j].count("}")
                if depth <= 0:
                    break
                j += 1
            out.append((True, lines[i:j + 1]))
            i = j + 1
        else:
            out.append((False, [ln]))
            i += 1
    return out


def _algorithm(fn: list[str]) -> list[str]:
    """An algorithm function with one declaration per declarator (rule 12.3) and a ``(void)`` use of
    each parameter the body does not read (rule 2.7); every other line as CasADi wrote it."""
    out, decl_end = [fn[0]], 1
    for k, ln in enumerate(fn[1:], 1):
        m = _DECL.match(ln)
        if not m:
            break
        out.append(m.group(1) + " ".join(f"casadi_real {v};" for v in m.group(2).split(", ")))
        decl_end = k + 1
    body = "\n".join(fn[1:])
    unused = [p for p in PARAMS if not re.search(rf"\b{p}\b", body)]
    out += [f"  (void){p};" for p in unused]
    return out + fn[decl_end:]


def misra_pass(code: str, cg_prefix: str, names: list[str]) -> str:
    """CasADi's C rearranged for MISRA C:2012 without changing a floating-point operation.

    - ``CASADI_PREFIX(ID)`` and its ``##`` (rule 20.10): each internal name defined as its
      prefixed name directly (``#define casadi_f0 {cg_prefix}_f0``);
    - the helpers (``casadi_sq``) ``static`` (rule 8.4);
    - the algorithm functions ``casadi_fN``: one declaration per declarator (12.3), ``(void)`` on
      unused parameters (2.7);
    - CasADi's loader interface (``*_n_in``, ``*_sparsity_in``, ``*_work``, ``*_checkout``, ...,
      the sparsity patterns, ``casadi_version``), which no firmware calls, left out: their
      switch-returns, pointer tests and unused parameters (15.5, 16.6, 14.4, 2.7, 8.4, 10.4, 2.2)
      with them.  The simulator's ``casadi.external`` build writes its own from the manifest
      (:func:`~rfl_codegen.codegen.build.compile_casadi_external`).

    The entry points ``{cg_prefix}_<name>`` stay external (declared in ``{prefix}_casadi.h``)."""
    entries = {f"{cg_prefix}_{n}" for n in names}
    body = []
    for is_function, chunk in _chunks(code):
        first = chunk[0]
        if not is_function:
            m = _PREFIXED.match(first)
            if m:
                if not re.fullmatch(r"casadi_s\d+", m.group(1)):
                    body.append(f"#define {m.group(1)} {cg_prefix}_{m.group(2)}")
            elif first.startswith("static const casadi_int casadi_s") or first.strip() in _DROPPED_COMMENTS:
                continue
            else:
                body.append(first)
            continue
        entry = re.match(r"^int (\w+)\(const casadi_real\*\* arg", first)
        if _ALGO.match(first):
            body += _algorithm(chunk)
        elif _HELPER.match(first) and not any(first.startswith(f"casadi_real {e}_") for e in entries):
            body += ["static " + first] + chunk[1:]
        elif entry and entry.group(1) in entries:
            body += chunk
        # else: CasADi's loader interface, left out
    text = "\n".join(body)
    # drop CasADi's prefix machinery (the #ifdef CASADI_CODEGEN_PREFIX block)
    text = re.sub(r"#ifdef CASADI_CODEGEN_PREFIX\n.*?#endif\n", "", text, flags=re.S)
    return re.sub(r"\n{3,}", "\n\n", text).strip("\n")


_DROPPED_COMMENTS = ("/* How to prefix internal symbols */", "/* Add prefix to internal symbols */",
                     "/* Configuration this file was compiled with */")

__all__ = ["casadi_code", "misra_pass"]

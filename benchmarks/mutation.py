"""Mutation testing of the certificate: would the tests catch a broken guarantee?

Two parts (``make mutation``; not run in CI, it takes long):

* ``edits``: hand-written edits, each of which destroys a guarantee of the certificate: the six of issue 25
  (an LMI left unverified, the tube's rigorous part dropped, a term of a remainder dropped, d enclosed at
  the orbit only, a term of eta dropped, a centred form with the Jacobian at the centre only) and four in the
  pieces added since (the second-order Taylor form's Hessian at the centre only or dropped, the start's energy
  at every phase without its cross term, the orbit family declared settled when the nominal orbit is) two for the
  C kernels and the scaled SDP (the kernels' sum rounded to nearest, the gammas mapped back unscaled), and three
  since (the LMI verification's vertex bound without its remainder, the LMI data's second-order form without its
  Hessian, a cover (the parameter box's split, the phase boxes) keeping the smallest bound over its parts), one
  in the family of orbits over the start's phase (boxes over half the period) and two in the equilibrium argument
  (its bound the first-order push alone; its windowed form's bound the known signals alone, or its drive without
  R).  Each is
  applied to a copy of the source tree and the test files named with it are run there: the edit must be
  *killed* (at least one test fails).  Prints one row per edit with the first failing test.
* ``mutmut``: mutmut (``pip install -e '.[mutation]'``) over the certificate package and the interval
  engine, the tests of ``TESTS`` run against every mutant; prints the kill rate per module and the
  surviving mutants (``mutmut show NAME`` prints one).

Run: ``python benchmarks/mutation.py edits`` (about 4 minutes), ``python benchmarks/mutation.py mutmut
[--paths rfl_codegen/certify/interval/ops.py]`` (hours for the whole package on 2 cores).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable

# (name, file, the text replaced, its replacement, the test files that must kill it)
EDITS = [
    ("lmi-unverified", "rfl_codegen/certify/orbit.py",
     "worst = verify_negative(fun, enc, witnesses=wit)", "worst = verify_negative(fun, enc, witnesses=wit) * 0.0 - 1.0",
     ["tests/test_soundness.py", "tests/test_orbit.py"]),
    ("xi-dropped", "rfl_codegen/certify/orbit.py",
     "tube = iv.up(es_max + new)", "tube = es_max",
     ["tests/test_containment.py", "tests/test_orbit.py", "tests/test_soundness.py"]),
    ("sampled-offsets-dropped", "rfl_codegen/certify/sampled.py",
     "extra = iv.up(self.Bu @ dqb + self.Du @ ddqb)[:, None]", "extra = np.zeros((n, 1))",
     ["tests/test_containment.py", "tests/test_sampled.py"]),
    ("d-at-the-orbit", "rfl_codegen/certify/orbit.py",
     "dl, dh = loop.f_d.enclose(lo, hi)[:2]",
     "dl, dh = loop.f_d.enclose(*loop.boxes(orbit, tl[cols], th[cols], piece[cols], alpha, 0.0 * T))[:2]",
     ["tests/test_containment.py", "tests/test_orbit.py"]),
    ("eta-rho-minus-h-dropped", "rfl_codegen/certify/closed_loop.py",
     "el, eh = iv.add(tl[:, :, 0], th[:, :, 0], xl[:, :, n], xh[:, :, n])\n        zl",
     "el, eh = tl[:, :, 0], th[:, :, 0]\n        zl",
     ["tests/test_certificate.py"]),
    ("centred-jacobian-at-centre", "rfl_codegen/certify/interval/function.py",
     "J_lo = bl[p:, :N].reshape(nw, p, N).transpose(1, 0, 2)\n        J_hi = bh[p:, :N]",
     "J_lo = bl[p:, N:].reshape(nw, p, N).transpose(1, 0, 2)\n        J_hi = bh[p:, N:]",
     ["tests/test_interval.py"]),
    # the second-order Taylor form (d of the orbit argument): its Lagrange remainder's Hessian at the centre only,
    # or the remainder dropped (a first-order Taylor form with the Jacobian at the centre: no enclosure at all)
    ("taylor-hessian-at-centre", "rfl_codegen/certify/interval/function.py",
     "hl, hh = self.hess_fn.eval_raw(xl, xh)", "hl, hh = self.hess_fn.eval_raw(c, c)",
     ["tests/test_mutation_taylor.py", "tests/test_interval.py"]),
    ("taylor-hessian-dropped", "rfl_codegen/certify/interval/function.py",
     "for k in range(npair):", "for k in range(0):",
     ["tests/test_interval.py"]),
    # the start's energy at every phase without its cross term 2 g e_s^T M e_s'
    ("phase-start-no-g", "rfl_codegen/certify/orbit.py",
     "[float(g), 0.5 * float(sc)]", "[0.0, 0.5 * float(sc)]",
     ["tests/test_orbit.py", "tests/test_soundness.py"]),
    # the family of orbits (a parameter box) declared settled when the nominal orbit is, its sensitivities not
    ("family-settle-x-only", "rfl_codegen/certify/orbit.py",
     "return [slice(0, 2 * n)] + ([slice(2 * n, 2 * n * (1 + P))] if P else []) \\\n"
     "        + ([slice(2 * n * (1 + P), None)] if P and order == 2 else [])",
     "return [slice(0, 2 * n)]",
     ["tests/test_mutation_orbit.py", "tests/test_orbit_taylor.py", "tests/test_orbit.py"]),
    # the C kernels' sum without its outward steps (rounded to nearest: no enclosure)
    ("c-add-not-outward", "rfl_codegen/certify/interval/_kernels.c",
     "double l = down(La[j] + Lb[j]), h = up(Ha[j] + Hb[j]);", "double l = La[j] + Lb[j], h = Ha[j] + Hb[j];",
     ["tests/test_interval_c.py"]),
    # the scaled SDP's gammas mapped back without the scaling (gamma_j >= (X^-1)_jj then fails)
    ("sdp-gamma-unscaled", "rfl_codegen/certify/orbit.py",
     "return S / DD, g, mu * Dv ** 2, gam * Dx ** 2, s_", "return S / DD, g, mu * Dv ** 2, gam, s_",
     ["tests/test_orbit.py"]),
    # the LMI verification's vertex bound without the directions it does not enumerate and the remainder
    ("vertex-rest-dropped", "rfl_codegen/certify/orbit.py",
     "refined = best + norm2(rest) + ", "refined = best + 0.0 * norm2(rest) + ",
     ["tests/test_orbit.py"]),
    # the LMI data's second-order form in the parameters without its Hessian remainder
    ("data-second-remainder-dropped", "rfl_codegen/certify/orbit.py",
     "rc = iv.up(rc + r2)", "rc = iv.up(rc + 0.0 * r2)",
     ["tests/test_orbit.py"]),
    # a cover (the parameter box's split into sub-boxes, the period's phase boxes) reporting the smallest bound over
    # its parts instead of the largest
    ("cover-keeps-the-smallest", "rfl_codegen/certify/orbit.py",
     "return np.max([getattr(x, k) for x in parts], axis=0)", "return np.min([getattr(x, k) for x in parts], axis=0)",
     ["tests/test_certificate.py", "tests/test_soundness.py"]),
    # the family of orbits over the start's phase: phase boxes over half the period only
    ("phases-half-period", "rfl_codegen/certify/orbit.py",
     "edges = np.linspace(0.0, float(Pd), boxes + 1)", "edges = np.linspace(0.0, 0.5 * float(Pd), boxes + 1)",
     ["tests/test_soundness.py"]),
    # the equilibrium argument (a set-point) with its bound the parameters' first-order push alone
    ("equilibrium-first-order-only", "rfl_codegen/certify/equilibrium.py",
     "rest_part = iv.up(first + second + H @ rest * _UP)", "rest_part = iv.up(first + 0.0 * (second + H @ rest))",
     ["tests/test_equilibrium.py"]),
    # the equilibrium argument per time window with its bound the known signals alone (the rest's tube dropped)
    ("equilibrium-windowed-known-parts-only", "rfl_codegen/certify/equilibrium_windows.py",
     "tot = iv.up(lin_part + N)", "tot = iv.up(lin_part + 0.0 * N)",
     ["tests/test_equilibrium_windows.py"]),
    # ... and with the rest's drive without R (the remainder of the plant's expansion about the push's trajectory)
    ("equilibrium-windowed-R-dropped", "rfl_codegen/certify/equilibrium_windows.py",
     'terms = {"R": psi_b,', 'terms = {"R": 0.0 * psi_b,',
     ["tests/test_equilibrium_windows.py"]),
]

COPY = ["rfl_codegen", "tests", "templates", "generated", "examples", "docs", "pyproject.toml", "README.md",
        "Makefile", "benchmarks"]


def copy_tree(dst: Path) -> None:
    for name in COPY:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, dst / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        elif src.exists():
            shutil.copy2(src, dst / name)


def run_edit(name, path, old, new, tests, keep=False):
    """Apply one edit to a copy and run its tests there: (killed, seconds, first failure line)."""
    tmp = Path(tempfile.mkdtemp(prefix=f"rfl-mut-{name}-"))
    try:
        copy_tree(tmp)
        f = tmp / path
        text = f.read_text()
        if text.count(old) != 1:
            raise SystemExit(f"edit {name}: {path} holds the text to replace {text.count(old)} times (want 1)")
        f.write_text(text.replace(old, new))
        t0 = time.perf_counter()
        env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
        env.pop("PYTHONPATH", None)
        p = subprocess.run([PY, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", *tests], cwd=tmp, env=env,
                           capture_output=True, text=True)
        secs = time.perf_counter() - t0
        failed = [ln for ln in p.stdout.splitlines() if ln.startswith("FAILED") or ln.startswith("ERROR")]
        msg = [ln.strip() for ln in p.stdout.splitlines() if ln.lstrip().startswith("E ")][:1]
        return p.returncode != 0, secs, (failed[:1] + msg) or [p.stdout.strip().splitlines()[-1]]
    finally:
        if not keep:
            shutil.rmtree(tmp, ignore_errors=True)


def edits(args) -> int:
    rows = [e for e in EDITS if not args.only or e[0] in args.only.split(",")]
    survived = 0
    print(f"{'edit':28s} {'result':8s} {'seconds':>8s}  first failure")
    for name, path, old, new, tests in rows:
        killed, secs, why = run_edit(name, path, old, new, tests, args.keep)
        survived += not killed
        print(f"{name:28s} {'killed' if killed else 'SURVIVED':8s} {secs:8.1f}  {' | '.join(why)[:300]}", flush=True)
    print(f"{len(rows) - survived} of {len(rows)} edits killed")
    return 1 if survived else 0


# ------------------------------------------------------------------ mutmut

PATHS = ["rfl_codegen/certify/"]
TESTS = ["tests/test_interval.py", "tests/test_certificate.py", "tests/test_orbit.py", "tests/test_sampled.py",
         "tests/test_containment.py", "tests/test_soundness.py", "tests/test_region.py", "tests/test_tube.py",
         "tests/test_limits.py", "tests/test_orbit_taylor.py", "tests/test_mutation_taylor.py",
         "tests/test_mutation_orbit.py", "tests/test_mutation_tube.py", "tests/test_mutation_result.py",
         "tests/test_mutation_interval.py", "tests/test_interval_linalg.py", "tests/test_interval_hyperbolic.py",
         "tests/test_mutation_ops.py", "tests/test_mutation_linalg.py", "tests/test_mutation_bb.py",
         "tests/test_interval_c.py"]


def mutmut(args) -> int:
    try:
        import mutmut as _mm  # noqa: F401
    except ImportError:
        print("mutmut is not installed: pip install -e '.[mutation]'", file=sys.stderr)
        return 2
    work = Path(args.workdir or tempfile.mkdtemp(prefix="rfl-mutmut-"))
    work.mkdir(parents=True, exist_ok=True)
    if not (work / "rfl_codegen").exists():
        copy_tree(work)
    paths = args.paths.split(",") if args.paths else PATHS
    tests = args.tests.split(",") if args.tests else TESTS
    # mutmut copies source_paths into mutants/ and mutates the files only_mutate selects (the rest of the package
    # is copied unchanged); its configuration is read from pyproject's [tool.mutmut] when there is one, so the
    # copy's pyproject has none and setup.cfg holds it
    cfg = work / "setup.cfg"
    cfg.write_text("[mutmut]\nsource_paths=\n    rfl_codegen/\n"
                   + "only_mutate=\n" + "".join(f"    {p.rstrip('/') + ('/*' if not p.endswith('.py') else '')}\n"
                                                for p in paths)
                   + "do_not_mutate=\n    *__init__.py\n"
                   + "pytest_add_cli_args_test_selection=\n" + "".join(f"    {t}\n" for t in tests)
                   + "pytest_add_cli_args=\n    -p\n    no:cacheprovider\n"
                   + "also_copy=\n" + "".join(f"    {c}\n" for c in COPY if c not in ("rfl_codegen", "tests")))
    pp = work / "pyproject.toml"
    pp.write_text(re.sub(r"(?ms)^\[tool\.mutmut\].*?(?=^\[|\Z)", "", pp.read_text()))
    env = {**os.environ}
    env.pop("PYTHONPATH", None)
    mm = [str(Path(PY).parent / "mutmut")]
    t0 = time.perf_counter()
    if not args.report_only:
        cmd = mm + ["run", "--max-children", str(args.jobs)]
        print("running", " ".join(cmd), "in", work, flush=True)
        subprocess.run(cmd, cwd=work, env=env)
    res = subprocess.run(mm + ["results", "--all", "true"], cwd=work, env=env, capture_output=True, text=True)
    per = defaultdict(lambda: defaultdict(int))
    surviving = defaultdict(list)
    for ln in res.stdout.splitlines():
        m = re.match(r"\s*(\S+)__mutmut_\d+:\s*(.+)$", ln)
        if not m:
            continue
        name, status = m.group(1), m.group(2).strip()
        module = re.sub(r"\.x[_ǁ].*$", "", name)
        per[module][status] += 1
        if status == "survived":
            surviving[module].append(ln.split(":")[0].strip())
    print(f"\nmutmut over {', '.join(paths)} with {len(tests)} test files, {time.perf_counter() - t0:.0f} s")
    print(f"{'module':48s} {'mutants':>8s} {'killed':>7s} {'survived':>9s} {'other':>6s} {'kill rate':>9s}")
    for module in sorted(per):
        c = per[module]
        killed = c.get("killed", 0) + c.get("timeout", 0)
        surv = c.get("survived", 0)
        total = sum(c.values())
        rate = killed / max(killed + surv, 1)
        print(f"{module:48s} {total:8d} {killed:7d} {surv:9d} {total - killed - surv:6d} {100 * rate:8.1f}%")
    for module in sorted(surviving):
        print(f"\nsurviving in {module} ({len(surviving[module])}):")
        for s in surviving[module]:
            print("  ", s)
    print(f"\nthe mutants are in {work}/mutants; `cd {work} && mutmut show NAME` prints a mutant's diff")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    e = sub.add_parser("edits", help="the hand-written edits (issue 25's six and four since), each must fail a test")
    e.add_argument("--only", help="comma-separated edit names")
    e.add_argument("--keep", action="store_true", help="keep the mutated copies")
    m = sub.add_parser("mutmut", help="mutmut over the certificate package, kill rate per module")
    m.add_argument("--paths", help="comma-separated paths to mutate (default: rfl_codegen/certify/)")
    m.add_argument("--tests", help="comma-separated test files (default: the certificate's)")
    m.add_argument("--jobs", type=int, default=2)
    m.add_argument("--workdir", help="where the copy and mutmut's state live (reused: mutmut resumes)")
    m.add_argument("--report-only", action="store_true", help="print the rates of a --workdir's results, run nothing")
    args = ap.parse_args(argv)
    return edits(args) if args.what == "edits" else mutmut(args)


if __name__ == "__main__":
    sys.exit(main())

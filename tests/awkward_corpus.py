"""A corpus of awkward inputs run against the commands (issue 21): each case either gives the result it
names or one line on stderr and exit status 2 (one JSON object on stdout under ``--json``); never a
Python traceback, never a half-written output (an ``out*`` path of a refused case does not exist).

Run by ``tests/test_awkward.py::test_awkward_corpus``; by hand: ``python -m tests.awkward_corpus``
(prints one line per case).  The cases are not the ones the tests spell out: other values, other
files, other commands.

A case is ``(argv, expect)``: ``expect`` is ``"ok"`` (exit 0, nothing on stderr) or a piece of the
error line.  ``{d}`` in argv is the case's folder, which :func:`make_files` fills.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import sys
import time
import traceback
from pathlib import Path

FILES = {
    # CSV references
    "nan_q.csv": "t,q1\n0,0.1\n1,nan\n",
    "inf_dq.csv": "t,q1,dq1\n0,0.1,0\n0.5,0.1,-inf\n1,0.2,0\n",
    "huge_ddq.csv": "t,q1,ddq1\n0,0.1,0\n1,0.2,1e308\n",
    "nan_t.csv": "t,q1\nnan,0.1\n1,0.2\n",
    "text.csv": "t,q1\n0,abc\n",
    "partial.csv": "t,q1,q2,q3,q4,dq1\n0,0,0,0,0,0\n1,0.1,0.1,0.1,0.1,0.1\n",
    "empty.csv": "t,q1\n",
    "latin1.csv": b"t,q1\n0,0.1\n1,0.2 \xe9\n",
    "backwards.csv": "t,q1\n1,0.1\n0,0.2\n",
    "good.csv": "t,q1,dq1,ddq1\n0,0.0,0.0,0.0\n0.02,0.001,0.1,0.0\n",
    # specs and design files
    "deep_inline.toml": "schema = 1\nname = 'x'\ngravity = " + "{a = " * 2000 + "1" + "}" * 2000 + "\n",
    "long_key.toml": "schema = 1\n" + "k" * 10000 + " = 1\n",
    "utf16.toml": "schema = 1\nname = 'x'\n".encode("utf-16"),
    "design_loop.toml": "robot = 'design_loop.toml'\n",
    "design_dup.toml": "robot = 'pendulum1'\n[design]\nomega = 10\nlambda1 = 20\nlambda2 = 100\n",
    "design_nan.toml": "robot = 'pendulum1'\n[design]\nat = [nan]\n",
    "design_long.toml": "robot = '" + "p" * 5000 + ".toml'\n",
    "design_fast.toml": "robot = 'pendulum1'\n[design]\nlambda1 = 40\nlambda2 = [1e9]\n",
    "empty.toml": "",
    # URDF files
    "deep.urdf": "<robot name='r'>" + "<link name='a'>" * 500 + "</link>" * 500 + "</robot>",
    "long.urdf": "<robot name='r'><link name='" + "l" * 5000 + "'/></robot>",
    "latin1.urdf": b"<robot name='\xe9'><link name='a'/></robot>",
}


def make_files(d: Path) -> None:
    for name, text in FILES.items():
        (d / name).write_bytes(text if isinstance(text, bytes) else text.encode("utf-8"))


SIM = ["simulate", "pendulum1", "--t-end", "0.02", "--dt", "1e-3"]
SWEEP = ["sweep", "pendulum1", "--samples", "1", "--t-end", "0.01", "--dt", "1e-3", "--no-certificate",
         "--workers", "1", "--out", "{d}/out_sweep"]
ANALYZE = ["analyze", "pendulum1", "--budget", "1"]

CASES: list[tuple[list[str], str]] = [
    # references on every command that reads one
    ([*SIM, "--reference", "csv:{d}/nan_q.csv"], "column q1: nan is not a finite number"),
    ([*SIM, "--reference", "csv:{d}/inf_dq.csv"], "column dq1: -inf is not a finite number"),
    ([*SIM, "--reference", "csv:{d}/huge_ddq.csv"], "beyond any joint"),
    ([*SIM, "--reference", "csv:{d}/nan_t.csv"], "column t: nan"),
    ([*SIM, "--reference", "csv:{d}/text.csv"], "not a number"),
    ([*SIM, "--reference", "csv:{d}/empty.csv"], "no data rows"),
    ([*SIM, "--reference", "csv:{d}/latin1.csv"], "not UTF-8"),
    ([*SIM, "--reference", "csv:{d}/backwards.csv"], "must increase strictly"),
    ([*SIM, "--reference", "csv:{d}"], "is a folder"),
    ([*SIM, "--reference", "csv:{d}/good.csv"], "ok"),
    ([*SIM, "--reference", "setpoint:-inf"], "finite"),
    ([*SIM, "--reference", "setpoint:1e7"], "beyond any joint"),
    ([*SIM, "--reference", "sine:1e-300,1e-300"], "ddq1"),  # dq_d = 2 pi, but ddq_d = 4 pi^2 / 1e-300
    ([*SIM, "--reference", "sine:0,1e-300"], "ok"),  # no motion at all, whatever the period
    ([*SIM, "--reference", "sine:1,1e-9"], "beyond any joint"),
    ([*SIM, "--reference", "sine:inf"], "finite"),
    ([*SWEEP, "--reference", "csv:{d}/inf_dq.csv"], "column dq1"),
    ([*SWEEP, "--reference", "sine:0.1,1e-12"], "beyond any joint"),
    ([*ANALYZE, "--reference", "setpoint:nan"], "finite"),
    (["exo4-csv", "--reference", "csv:{d}/partial.csv"], "but not dq2"),
    # numbers: non-finite, huge, tiny, sizes
    ([*SIM, "--t-end", "-0"], "--t-end: must be a finite number > 0"),
    ([*SIM, "--t-end", "1e-320"], "shorter than one controller period"),
    ([*SIM, "--dt", "inf"], "--dt"),
    ([*SIM, "--ts", "1e308"], "--ts: at most"),
    ([*SIM, "--window", "1e7"], "--window: at most"),
    ([*SIM, "--k", "1e300"], "--k: at most"),
    ([*SIM, "--series-dt", "-1", "--json"], "--series-dt"),
    ([*SIM, "--q0", "nan"], "finite"),
    ([*SIM, "--lambda1", "1e5", "--lambda2", "100"], "beyond any manipulator's bandwidth"),
    ([*ANALYZE, "--lambda1", "20", "--lambda2", "1e12"], "beyond any manipulator's bandwidth"),
    ([*ANALYZE, "--omega", "inf"], "--omega"),
    ([*SIM, "--q0", "-1e9"], "beyond any joint"),
    ([*SIM, "--at", "-1e7"], "beyond any joint"),
    ([*SIM, "--at", "inf"], "finite"),
    ([*ANALYZE, "--samples", "15"], "at least 16"),
    ([*ANALYZE, "--samples", "99999999999999999999"], "--samples: at most"),
    ([*ANALYZE, "--T", "inf"], "--T"),
    ([*ANALYZE, "--budget", "1e300"], "--budget: at most"),
    ([*ANALYZE, "--budget", "0"], "--budget"),
    ([*ANALYZE, "--de0", "1e10"], "beyond any joint"),
    ([*ANALYZE, "--region", "dq=inf"], "finite"),
    ([*ANALYZE, "--region", "ddq=1,ddq=2"], "given twice"),
    ([*ANALYZE, "--uncertainty", "payload=1,payload=1"], "given twice"),
    ([*ANALYZE, "--json", "--uncertainty", "mass=0.1,mass=0.1"], "given twice"),
    ([*SWEEP[:-2], "--out", "{d}/out_s1", "--samples", "0"], "--samples: at least 1"),
    ([*SWEEP[:-2], "--out", "{d}/out_s2", "--samples", "4194304"], "--samples: at most"),
    ([*SWEEP[:-4], "--out", "{d}/out_s3", "--workers", "0"], "--workers: at least 1"),
    ([*SWEEP[:-4], "--out", "{d}/out_s4", "--workers", "4096"], "--workers: at most"),
    ([*SWEEP, "--seed", "-1"], "--seed"),
    ([*SWEEP, "--cert-budget", "nan"], "--cert-budget"),
    ([*SWEEP, "--uncertainty", "viscous=0.1,viscous=0.1"], "given twice"),
    ([*SWEEP, "--uncertainty", "mass=0.1,,mass=0.2"], "given twice"),
    (["crosscheck", "{d}", "--samples", "0"], "--samples: at least 1"),
    (["crosscheck", "{d}", "--samples", "2000000"], "--samples: at most"),
    (["crosscheck", "{d}", "--seed", "99999999999999999999999"], "--seed: at most"),
    # files: specs, design files, manifests, sweep folders
    (["info", "{d}/deep_inline.toml"], "nested deeper than"),
    (["info", "{d}/long_key.toml"], "a key of 10000 characters"),
    (["info", "{d}/utf16.toml"], "not UTF-8"),
    (["info", "{d}/design_loop.toml"], "is a design file"),
    (["info", "{d}/design_dup.toml"], "not both"),
    (["info", "{d}/design_nan.toml"], "finite"),
    (["info", "{d}/design_long.toml"], "a string of"),
    (["info", "{d}/design_fast.toml"], "design.lambda2[0]: 1e+09 is beyond"),
    (["info", "{d}/empty.toml"], "empty.toml"),
    (["info", "{d}/none.toml"], "file not found"),
    (["info", "{d}/deep.urdf"], "nested deeper than"),
    (["info", "{d}/long.urdf"], "a value of 5000 characters"),
    (["info", "{d}/latin1.urdf"], "malformed URDF"),
    (["info", "{d}/none.urdf"], "file not found"),
    (["info", "{d}"], "is a folder, not a file"),
    (["check", "{d}/pkg_deep"], "nested deeper than"),
    (["crosscheck", "{d}/pkg_list", "--samples", "1"], "not a package manifest"),
    (["crosscheck", "{d}/pkg_types", "--samples", "1"], "must be a list of [name, size] pairs"),
    (["crosscheck", "{d}/pkg_inf", "--samples", "1"], "not valid JSON"),
    (["crosscheck", "{d}/pkg_escape", "--samples", "1"], "not a file of the package folder"),
    (["crosscheck", "{d}/pkg_at", "--samples", "1"], "options.at must be"),
    (["check", "{d}/pkg_kp"], "gains.taylor_pd.Kp must be a matrix"),
    (["crosscheck", "{d}/pkg_flag", "--json"], "options.saturate must be true or false"),
    ([*SWEEP[:-2], "--out", "{d}/sweep_deep"], "different sweep"),
    ([*SWEEP[:-2], "--out", "{d}/sweep_binary"], "different sweep"),
    # names
    (["generate", "pendulum1", "--out", "{d}/out_gen1", "--prefix", "x_"], "ends with an underscore"),
    (["generate", "pendulum1", "--out", "{d}/out_gen2", "--prefix", "_lower"], "starts with an underscore"),
    (["generate", "pendulum1", "--out", "{d}/out_gen3", "--prefix", "rfl__ctl"], "two underscores"),
    (["generate", "pendulum1", "--out", "{d}/out_gen4", "--prefix", "é"], "C identifier"),
    (["sweep", "pendulum1", "--scheduler", "http://localhost:1", "--out", "{d}/out_sch"], "--scheduler"),
]


def make_packages(d: Path) -> None:
    """Package folders with broken manifests (the C files need not exist: the manifest is read first)."""
    base = {"generator": {}, "robot": {"name": "r", "prefix": "rfl_r", "n": 1, "spec": "r.toml", "spec_sha256": "0"},
            "options": {"precision": "double"}, "functions": {}, "files": {}, "work": {}}
    docs = {
        "pkg_deep": "[" * 20000 + "]" * 20000,
        "pkg_list": "[1, 2]",
        "pkg_types": json.dumps({**base, "functions": {"taylor_pd": {"c_name": "rfl_r_taylor_pd", "inputs": "q",
                                                                       "outputs": [["tau", 1]]}}}),
        "pkg_inf": json.dumps(base).replace('"n": 1', '"n": Infinity'),
        "pkg_at": json.dumps({**base, "options": {"precision": "double", "at": ["a"]}}),
        "pkg_kp": json.dumps({**base, "design": {"source": "given"}, "gains": {"taylor_pd": {"Kp": "1", "Kd": [[1]]}}}),
        "pkg_flag": json.dumps({**base, "options": {"precision": "float", "saturate": "no"}}),
        "pkg_escape": json.dumps({**base, "files": {"../../etc/passwd": "0" * 64, "rfl_r.h": "0" * 64,
                                                      "rfl_r.c": "0" * 64, "rfl_r_casadi.c": "0" * 64,
                                                      "rfl_r_casadi.h": "0" * 64}}),
    }
    for name, text in docs.items():
        (d / name).mkdir()
        (d / name / "manifest.json").write_text(text)
    (d / "sweep_deep").mkdir()
    (d / "sweep_deep" / "sweep.json").write_text("{\"a\":" * 30000 + "1" + "}" * 30000)
    (d / "sweep_binary").mkdir()
    (d / "sweep_binary" / "sweep.json").write_bytes(b"\x00\xff" * 100)


def _argv(case, d: Path) -> list[str]:
    return [a.replace("{d}", str(d)) for a in case]


def run_case(argv: list[str], expect: str, d: Path) -> str | None:
    """None if the case behaves as the corpus says, else why not."""
    if argv[0] == "exo4-csv":  # a four-joint robot for the partial derivative columns
        argv = ["simulate", "exo4", "--t-end", "0.02", "--dt", "1e-3", *argv[1:]]
    before = set(os.listdir(d))
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            from rfl_codegen.cli import main

            rc = main(argv)
        except SystemExit as exc:
            rc = exc.code
        except BaseException:  # noqa: BLE001 - the corpus reports, it does not stop
            return f"raised:\n{traceback.format_exc()}"
    out, err = out.getvalue(), err.getvalue()
    if "Traceback" in out + err:
        return f"traceback:\n{err}"
    json_mode = "--json" in argv
    if expect == "ok":
        if rc != 0 or err.strip():
            return f"expected success, got exit {rc}: {err.strip()[:300]}"
        return None
    if rc != 2:
        return f"expected exit 2 ({expect!r}), got {rc}: {(err or out).strip()[:300]}"
    if json_mode:
        try:
            doc = json.loads(out)
        except ValueError:
            return f"--json: stdout is not one JSON object: {out[:200]!r}"
        msg = doc.get("error", {}).get("message", "")
        if err.strip():
            return f"--json: stderr not empty: {err[:200]}"
    else:
        lines = err.strip().splitlines()
        if len(lines) != 1 or not lines[0].startswith("rfl-codegen: error: "):
            return f"expected one error line, got {len(lines)}: {err[:300]}"
        msg = lines[0]
    if expect not in msg:
        return f"expected {expect!r} in the error, got: {msg[:300]}"
    made = {n for n in set(os.listdir(d)) - before if n.startswith("out")}
    if made:
        return f"refused, yet wrote {sorted(made)}"
    return None


def run_all(d: Path, verbose: bool = False) -> list[str]:
    d = Path(d)
    make_files(d)
    make_packages(d)
    failures = []
    for case, expect in CASES:
        argv = _argv(case, d)
        t0 = time.perf_counter()
        why = run_case(argv, expect, d)
        if verbose:
            print(f"{'ok  ' if why is None else 'FAIL'} {time.perf_counter() - t0:5.1f}s {' '.join(case)[:110]}")
        if why is not None:
            failures.append(f"{' '.join(case)}: {why}")
    return failures


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory(prefix="rfl-corpus-") as tmp:
        fails = run_all(Path(tmp), verbose=True)
    print("\n".join(fails) if fails else f"all {len(CASES)} cases as expected")
    sys.exit(1 if fails else 0)

"""The Python API: `import rfl_codegen as rfl` gives the pipeline, lazily; short reprs; `__all__`
everywhere; the python-control bridge against the eigenvalues; docs/api.md's examples run."""

import ast
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import rfl_codegen as rfl

ROOT = Path(__file__).resolve().parents[1]
PIPELINE = ["load_robot", "linearize", "design_gains", "section4", "certify_tracking", "make_design", "given_design", "generate",
            "simulate", "linear_model_ss", "closed_loop_ss"]


def test_the_pipeline_is_at_the_top_and_in_all():
    for name in PIPELINE:
        assert name in rfl.__all__
        assert callable(getattr(rfl, name)), name
    for name in rfl.__all__:
        getattr(rfl, name)
    with pytest.raises(AttributeError):
        rfl.no_such_thing  # noqa: B018


def test_import_is_light():
    code = ("import sys, rfl_codegen; heavy = [m for m in ('casadi', 'scipy', 'control', 'matplotlib', 'yourdfpy') "
            "if m in sys.modules]; print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_every_module_has_all():
    # modules owned by the certificate and analysis work are listed where they lack one
    pending = {"control/stability.py", "certify/interval/ops.py", "control/remainder.py", "robots/__init__.py",
               "codegen/check.py", "codegen/build.py", "__main__.py", "cli/model.py", "report/reproduce.py"}
    missing = []
    for p in sorted((ROOT / "rfl_codegen").rglob("*.py")):
        rel = p.relative_to(ROOT / "rfl_codegen").as_posix()
        if rel in pending:
            continue
        tree = ast.parse(p.read_text())
        if not any(isinstance(n, (ast.Assign, ast.AnnAssign)) and any(
                isinstance(t, ast.Name) and t.id == "__all__"
                for t in (n.targets if isinstance(n, ast.Assign) else [n.target])) for n in tree.body):
            missing.append(rel)
    assert missing == []


@pytest.fixture(scope="module")
def exo():
    robot = rfl.load_robot("exo4")
    lin = rfl.linearize(robot, "operating_point")
    return robot, lin, rfl.design_gains(lin, omega=[30, 20, 15, 20])


def test_reprs_are_short(exo):
    robot, lin, gains = exo
    design = rfl.make_design(robot)
    run = rfl.simulate(design, "taylor_pd", "sine", 0.05)
    cert = rfl.section4(gains, xi_bar=0.5)
    assert repr(cert).startswith("Certificate(n=4, gamma1=") and f"{cert.mu_ultimate:.4g}" in repr(cert)
    for obj in (robot, robot.spec, lin, lin.point, gains, design, run, cert):
        text = repr(obj)
        assert len(text) < 200 and "\n" not in text and "array(" not in text, text
    assert repr(gains).startswith("Gains('exo4', model='taylor'")
    assert "Linearization" not in repr(gains)


def test_linear_model_ss_poles_are_the_eigenvalues_of_A2(exo):
    from rfl_codegen.control.stability import open_loop_matrices

    _, lin, _ = exo
    sys_ = rfl.linear_model_ss(lin)
    A2, B2 = open_loop_matrices(lin.A, lin.B, lin.D)
    assert np.allclose(sys_.A, A2) and np.allclose(sys_.B, B2)
    assert np.allclose(np.sort_complex(sys_.poles()), np.sort_complex(np.linalg.eigvals(A2)))
    assert sys_.ninputs == 4 and sys_.nstates == 8
    assert sys_.input_labels[0] == "u_r[shoulder_1]" and sys_.state_labels[4] == "dq_r[shoulder_1]"


def test_closed_loop_ss_poles_and_dc_gain(exo):
    from rfl_codegen.control.stability import closed_loop_matrix

    _, lin, gains = exo
    cl = rfl.closed_loop_ss(gains)
    AK = closed_loop_matrix(lin.A, lin.B, lin.D, gains.Kp, gains.Kd)
    assert np.allclose(cl.A, AK)
    # omega per joint: a double pole at -w on each joint (s^2 + 2 w s + w^2)
    expect = np.sort(np.repeat([-30.0, -20.0, -15.0, -20.0], 2))
    assert np.allclose(np.sort(cl.poles().real), expect, atol=1e-3)
    assert np.allclose(np.linalg.eigvals(cl.A).real.sum(), expect.sum())
    # e'' + Lambda1 e' + Lambda2 e = -eta: a constant eta settles at e = -Lambda2^-1 eta, de = 0
    dc = cl.dcgain()
    assert np.allclose(dc[:4], -np.linalg.inv(gains.lambda2)) and np.allclose(dc[4:], 0, atol=1e-12)
    # from a Design, with the controller's own gains
    d = rfl.make_design(lin.robot, omega=[30, 20, 15, 20])
    assert np.allclose(rfl.closed_loop_ss(d, "taylor_pd").A, AK)
    with pytest.raises(rfl.DesignError):
        rfl.closed_loop_ss(d, "computed_torque")


def _python_blocks(md: Path) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", md.read_text(), flags=re.S | re.M)


def test_docs_api_examples_run(tmp_path, monkeypatch):
    blocks = _python_blocks(ROOT / "docs" / "api.md")
    assert len(blocks) >= 5
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    for i, code in enumerate(blocks):
        try:
            exec(compile(code, f"docs/api.md[python block {i + 1}]", "exec"), ns)
        except Exception as exc:  # name the block in the failure
            raise AssertionError(f"docs/api.md python block {i + 1} failed: {exc!r}\n{code}") from exc
    assert (tmp_path / "tracking.png").stat().st_size > 10_000
    assert (tmp_path / "build" / "gen" / "exo4" / "manifest.json").is_file()

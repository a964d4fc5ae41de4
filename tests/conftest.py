import os
import shutil

import numpy as np
import pytest

REQUIRE = os.environ.get("RFL_REQUIRE_TOOLCHAINS") == "1"

# Under RFL_REQUIRE_TOOLCHAINS=1 (CI) a skip is a failure, unless its reason names something CI cannot
# provide; each entry says why.  Everything else CI installs (.ci/run, the test extra), so it must run.
ALLOWED_SKIPS = {
    "ptrace not permitted": "a container without CAP_SYS_PTRACE cannot run strace; no package provides it",
    "hunt seed": "RFL_SOUNDNESS_SCALE hunts: extra random seeds that do not certify (never in CI's default set)",
}


def need_tool(*names):
    """Skip (or, under RFL_REQUIRE_TOOLCHAINS=1 as in CI, fail) when a tool is missing."""
    missing = [n for n in names if shutil.which(n) is None]
    if missing:
        msg = f"missing tool(s): {', '.join(missing)}"
        if REQUIRE:
            pytest.fail(msg + " (RFL_REQUIRE_TOOLCHAINS=1)")
        pytest.skip(msg)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def rel_err(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


def pytest_configure(config):
    """A fresh URDF model cache per test session (rfl_codegen.model.cache), not the user's."""
    import tempfile

    if "RFL_CACHE_DIR" not in os.environ:
        os.environ["RFL_CACHE_DIR"] = tempfile.mkdtemp(prefix="rfl-test-cache-")
    # certificate budgets count this process's CPU time, not wall time (rfl_codegen.certify.tube.Budget): a
    # verdict must not depend on what else the machine runs (CLI subprocesses inherit it)
    os.environ.setdefault("RFL_BUDGET_CLOCK", "cpu")


def _allowed(reason: str) -> bool:
    return any(k in reason for k in ALLOWED_SKIPS)


def _skip_reason(longrepr) -> str:
    if isinstance(longrepr, tuple) and len(longrepr) == 3:
        return str(longrepr[2])
    return str(longrepr)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """No silent skips in CI: under RFL_REQUIRE_TOOLCHAINS=1 a skipped test (pytest.skip, skipif,
    importorskip inside a test) fails, unless its reason is in ALLOWED_SKIPS."""
    outcome = yield
    rep = outcome.get_result()
    if REQUIRE and rep.skipped and not hasattr(rep, "wasxfail"):
        reason = _skip_reason(rep.longrepr)
        if not _allowed(reason):
            rep.outcome = "failed"
            rep.longrepr = f"skipped under RFL_REQUIRE_TOOLCHAINS=1 (CI provides this; install it): {reason}"


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector):
    """The same for a whole module skipped at import (``pytest.importorskip`` at module level)."""
    outcome = yield
    rep = outcome.get_result()
    if REQUIRE and rep.skipped:
        reason = _skip_reason(rep.longrepr)
        if not _allowed(reason):
            rep.outcome = "failed"
            rep.longrepr = f"module skipped under RFL_REQUIRE_TOOLCHAINS=1 (CI provides this; install it): {reason}"


@pytest.fixture(scope="session")
def exo4_paper_certificate():
    """The orbit certificate of the paper's run (Taylor-PD on exo4's bundled design, reference (36), exact plant,
    started at t = 0): 85 CPU s, computed once per test process for the tests that check it (tests/test_orbit.py)
    and use it (tests/test_sim.py's reproduce report).  Those tests are in the xdist group ``exo4_certificate``,
    which ``make test`` (``--dist loadgroup``) keeps on one worker."""
    from rfl_codegen import load_robot
    from rfl_codegen.certify.tracking import certify_tracking
    from rfl_codegen.control.design import make_design

    d = make_design(load_robot("exo4"))
    # the budget is a safety cap (CPU seconds under RFL_BUDGET_CLOCK=cpu): about 45-85 s here
    return d, certify_tracking(d, "taylor_pd", "exo4", budget=400, starts="reference_t0", find_amplitude=False)

import os
import shutil

import numpy as np
import pytest

REQUIRE = os.environ.get("RFL_REQUIRE_TOOLCHAINS") == "1"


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

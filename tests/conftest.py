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

"""The hand-written mutation edits of benchmarks/mutation.py still apply: each text to replace occurs exactly once
in its file (an edit whose text the source no longer holds would stop ``make mutation`` rather than test
anything), and each names test files that exist."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _edits():
    spec = importlib.util.spec_from_file_location("rfl_mutation_bench", ROOT / "benchmarks" / "mutation.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.EDITS


@pytest.mark.parametrize("edit", _edits(), ids=lambda e: e[0])
def test_each_edit_applies_once_and_names_existing_tests(edit):
    name, path, old, new, tests = edit
    text = (ROOT / path).read_text()
    assert text.count(old) == 1, f"edit {name}: {path} holds its text {text.count(old)} times"
    assert old != new
    assert tests and all((ROOT / t).is_file() for t in tests), tests

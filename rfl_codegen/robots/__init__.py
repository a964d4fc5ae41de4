"""Bundled robot specs and the numbers the paper publishes for them."""

from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources


@lru_cache(maxsize=1)
def paper_data() -> dict:
    """The paper's published data (Tables 1-3, 6, 7 and the exo4 linear model and gains)."""
    return json.loads((resources.files(__name__) / "paper.json").read_text())

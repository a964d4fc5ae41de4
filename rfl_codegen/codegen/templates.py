"""The one place that finds the Jinja2 templates and builds their Environment."""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from pathlib import Path

import jinja2


def templates_dir() -> Path:
    """The templates folder: packaged as ``rfl_codegen.templates`` (wheel and editable install),
    else the source tree's top-level ``templates/``."""
    try:
        root = resources.files("rfl_codegen.templates")
        p = Path(str(root))
        if (p / "c").is_dir():
            return p
    except (ModuleNotFoundError, TypeError):
        pass
    p = Path(__file__).resolve().parents[2] / "templates"
    if (p / "c").is_dir():
        return p
    raise FileNotFoundError("rfl_codegen templates not found (broken installation)")


@lru_cache(maxsize=1)
def template_env() -> jinja2.Environment:
    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(templates_dir())),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=True,
        autoescape=False,
    )


__all__ = ["template_env", "templates_dir"]

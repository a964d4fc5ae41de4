"""Progress bars on stderr for long work: shown on a terminal, silent otherwise.

``enabled=None`` (the default everywhere) means "only when stderr is a
terminal", so pipes, logs, CI and ``--json`` consumers see nothing; True and
False force it (the CLI's ``--progress`` / ``--no-progress``).  The bars are
tqdm's.

Work that does not know it is part of something longer (one simulation of
the many ``reproduce`` runs) reports to the *ambient* bar, if one is open:
:func:`ambient` opens it, :func:`advance` moves it (a no-op without one).
"""

from __future__ import annotations

import contextlib
import contextvars
import sys

_AMBIENT: contextvars.ContextVar = contextvars.ContextVar("rfl_progress_ambient", default=None)


def enabled(flag: bool | None = None) -> bool:
    """Whether to draw: ``flag`` if given, else whether stderr is a terminal."""
    if flag is not None:
        return bool(flag)
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):  # replaced or closed stderr
        return False


class _Off:
    """The bar when progress is off: every call is a no-op."""

    n = 0.0

    def update(self, k=1):
        self.n += k

    def set_description_str(self, *_a, **_k):
        pass

    def close(self):
        pass


def bar(total: float | None, desc: str, unit: str = "it", flag: bool | None = None):
    """A progress bar on stderr (tqdm), or a silent stand-in when :func:`enabled` says no.

    Parameters
    ----------
    total : float or None
        The amount of work (None: unknown, the bar counts up).
    desc : str
        Label in front of the bar.
    unit : str
        Unit of ``total`` (``"run"``, ``"period"``, ``"sample"``).
    flag : bool or None
        Force on/off; None = only on a terminal.

    Returns
    -------
    object
        With ``update(k)``, ``set_description_str(text)`` and ``close()``.
    """
    if not enabled(flag):
        return _Off()
    from tqdm import tqdm

    count = "{n:.1f}" if unit == "run" else "{n_fmt}"  # runs advance in fractions (ambient bars)
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=True, dynamic_ncols=True,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| " + count + "/{total_fmt} {unit} [{elapsed}<{remaining}]"
                if total else None)


@contextlib.contextmanager
def ambient(total: float, desc: str, unit: str = "run", flag: bool | None = None):
    """Open a bar that :func:`advance` moves, for the duration of the ``with`` block.

    Yields the bar (its ``n`` counts what was reported, also when drawing is off).
    """
    b = bar(total, desc, unit, flag)
    token = _AMBIENT.set(b)
    try:
        yield b
    finally:
        _AMBIENT.reset(token)
        b.close()


def advance(k: float) -> None:
    """Move the ambient bar by ``k`` (a fraction of one unit is fine); nothing without one."""
    b = _AMBIENT.get()
    if b is not None:
        if getattr(b, "total", None) and b.n + k > b.total + 1e-9:
            b.total = b.n + k  # more work than announced: never print more than 100%
        b.update(k)


def has_ambient() -> bool:
    """True inside :func:`ambient` (inner work then reports there instead of drawing its own bar)."""
    return _AMBIENT.get() is not None


__all__ = ["advance", "ambient", "bar", "enabled", "has_ambient"]

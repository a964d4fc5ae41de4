"""Progress on stderr for long work: a bar on a terminal, a line every 10 s or so otherwise.

``flag=None`` (the default everywhere) draws tqdm's bar when stderr is a
terminal; when it is not (CI logs, ``--json > file`` under nohup, a pipe) work
that lasts longer than :data:`LINE_EVERY` seconds prints one plain line that
often, ``sweep exo4: 412/1000 run (41%), 20 s elapsed, about 29 s left``, and a
last one when it ends; short work prints nothing.  True forces the bar, False
silences both (the CLI's ``--progress`` / ``--no-progress``).
``RFL_PROGRESS_EVERY`` sets the interval in seconds.

Work that does not know it is part of something longer (one simulation of
the many ``reproduce`` runs) reports to the *ambient* bar, if one is open:
:func:`ambient` opens it, :func:`advance` moves it (a no-op without one).
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import sys
import time

_AMBIENT: contextvars.ContextVar = contextvars.ContextVar("rfl_progress_ambient", default=None)


LINE_EVERY = 10.0  # seconds between the plain lines when stderr is not a terminal


def _line_every() -> float:
    try:
        v = float(os.environ.get("RFL_PROGRESS_EVERY", LINE_EVERY))
        return v if v > 0 else LINE_EVERY
    except ValueError:
        return LINE_EVERY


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


class _Lines:
    """Progress as a plain line on stderr every :data:`LINE_EVERY` seconds (stderr not a terminal)."""

    def __init__(self, total, desc: str, unit: str):
        self.total, self.desc, self.unit = total, desc, unit
        self.n = 0.0
        self.t0 = self.last = time.monotonic()
        self.every = _line_every()
        self.printed = False

    def _line(self, final: bool = False) -> None:
        el = time.monotonic() - self.t0
        count = f"{self.n:.1f}" if self.unit == "run" and self.n != int(self.n) else f"{int(self.n)}"
        if self.total:
            pct = 100.0 * self.n / self.total
            text = f"{self.desc}: {count}/{self.total:g} {self.unit} ({pct:.0f}%), {el:.0f} s elapsed"
            if not final and 0 < self.n < self.total:
                text += f", about {el * (self.total - self.n) / self.n:.0f} s left"
        else:
            text = f"{self.desc}: {count} {self.unit}, {el:.0f} s elapsed"
        if final:
            text += ", done"
        try:
            print(text, file=sys.stderr, flush=True)
        except (OSError, ValueError):
            pass
        self.printed = True

    def update(self, k=1):
        self.n += k
        now = time.monotonic()
        if now - self.last >= self.every:
            self.last = now
            self._line()

    def set_description_str(self, text, *_a, **_k):
        self.desc = text

    def close(self):
        if self.printed:
            self._line(final=True)
            self.printed = False


def bar(total: float | None, desc: str, unit: str = "it", flag: bool | None = None):
    """A progress bar on stderr (tqdm) on a terminal, plain lines every 10 s off one, or a silent stand-in.

    Parameters
    ----------
    total : float or None
        The amount of work (None: unknown, the bar counts up).
    desc : str
        Label in front of the bar.
    unit : str
        Unit of ``total`` (``"run"``, ``"period"``, ``"sample"``).
    flag : bool or None
        True: the bar; False: nothing; None: the bar on a terminal, else a line every 10 s.

    Returns
    -------
    object
        With ``update(k)``, ``set_description_str(text)`` and ``close()``.
    """
    if flag is False:
        return _Off()
    if not enabled(flag):
        return _Lines(total, desc, unit)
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

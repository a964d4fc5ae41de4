"""A sweep folder's files: ``runs.csv`` (its rows, written exactly and resumed in the same format),
``sweep.json`` (the campaign's identity: a restart must match it), the folder's lock, and the probe of
a ``--scheduler`` address (issue 21).  Used by :mod:`rfl_codegen.sim.sweep`."""

from __future__ import annotations

import csv
import json
import os
import time
from pathlib import Path

import numpy as np

from ..errors import DesignError


def fmt(x) -> str:
    if isinstance(x, str):
        return x
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    return repr(float(x))


INT_COLUMNS = ("sample", "periods", "diverged")
"""Columns written as integers, fresh or resumed (issue 21: a resumed file had ``12.0`` where a fresh one has ``12``)."""


def read_rows(path: Path, cols: list[str]) -> list[list]:
    """The complete rows of a results file (a torn or malformed line is dropped), each value of the
    type a fresh run gives it: the :data:`INT_COLUMNS` int, the controller str, the rest float."""
    rows = []
    if not path.exists():
        return rows
    with open(path, newline="") as fh:
        text = fh.read()
    lines = text.splitlines(keepends=True)
    for k, line in enumerate(csv.reader(lines)):
        if k == 0:
            if line != cols:
                raise DesignError(f"{path}: not this sweep's results file (other columns)")
            continue
        if len(line) != len(cols) or not lines[k].endswith("\n"):
            continue
        try:
            row = [v if c == "controller" else int(v) if c in INT_COLUMNS else float(v) for c, v in zip(cols, line)]
        except ValueError:
            continue
        rows.append(row)
    return rows


def write_rows(path: Path, cols: list[str], rows: list[list]) -> None:
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as fh:
        fh.write(",".join(cols) + "\n")
        for r in rows:
            fh.write(",".join(fmt(v) for v in r) + "\n")
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def same_sweep(json_path: Path, definition: dict, out: Path) -> None:
    """Refuse a folder whose sweep.json is another campaign's (or not a sweep.json at all)."""
    from ..errors import RflError
    from ..validate import load_json

    if not json_path.exists():
        return
    try:
        old = load_json(json_path)
    except RflError:
        old = None
    if old != json.loads(json.dumps(definition)):
        raise DesignError(f"{out}: holds a different sweep (its sweep.json differs); use another --out")


def lock(out: Path):
    """An exclusive lock on ``out/.sweep.lock`` for this process, or one line if another sweep holds it
    (two sweeps into one folder would both run every row)."""
    fh = open(out / ".sweep.lock", "a+")
    try:
        import fcntl
    except ImportError:  # no POSIX locks (Windows): no protection, as before
        return fh
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.close()
        raise DesignError(f"{out}: another sweep is running into this folder; wait for it to finish (it "
                          "resumes from its rows) or use another --out") from None
    return fh


def probe_scheduler(scheduler: str, host: str, port: int, timeout: float) -> None:
    """A Dask scheduler sends its handshake as soon as a connection opens: an 8-byte little-endian
    length, then that many bytes (some tens).  Something else (an HTTP server, a silent port) is one
    line within ``timeout`` seconds, not a hang or a multi-exabyte allocation in Dask's reader."""
    import socket
    import struct

    head = None
    try:
        with socket.create_connection((host, port), timeout=timeout) as sock:
            sock.settimeout(timeout)
            head = b""
            deadline = time.monotonic() + timeout
            while len(head) < 8 and time.monotonic() < deadline:
                chunk = sock.recv(8 - len(head))
                if not chunk:
                    break
                head += chunk
    except TimeoutError:
        if head is None:
            raise DesignError(f"--scheduler: cannot reach {scheduler} (no connection within {timeout:g} s)") from None
    except OSError as exc:
        raise DesignError(f"--scheduler: cannot reach {scheduler} ({exc.strerror or exc})") from None
    if len(head) < 8:
        raise DesignError(f"--scheduler: {scheduler} sent no Dask handshake within {timeout:g} s: not a Dask "
                          "scheduler")
    if not 0 < struct.unpack("<Q", head)[0] < 2**20:
        raise DesignError(f"--scheduler: {scheduler} does not speak Dask's protocol (it sent {head!r}): not a Dask "
                          "scheduler")


__all__ = ["INT_COLUMNS", "fmt", "lock", "probe_scheduler", "read_rows", "same_sweep", "write_rows"]

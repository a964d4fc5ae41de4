"""The sweep's certificates: computed while the runs run, and cached by (design, reference, uncertainty).

:func:`start` looks each controller's certificate up in the user cache (``$RFL_CACHE_DIR`` or
``~/.cache/rfl_codegen/certificates/``, off with ``RFL_NO_CACHE=1``, as the URDF cache of
:mod:`rfl_codegen.model.cache`) and forks one process per missing one, so the certificates (tens of CPU
seconds each) share the machine with the runs instead of waiting for them; :meth:`Pending.result`
collects them and stores each in the cache.  The key covers everything the certificate depends on: the
robot's whole spec, the operating point and Lambdas (the gains), the controller, the reference, the
uncertainty box (mass, payload, viscous), the time budget and the package version.  A resumed or repeated campaign, or
the same box under other sensors or another seed, reuses the entry; an edited spec is a new one.

The forked processes count their budget in CPU seconds (``RFL_BUDGET_CLOCK=cpu``, see
:class:`~rfl_codegen.certify.tube.Budget`): beside the runs they get a share of the cores, and a wall-clock
budget would end them sooner the busier the campaign keeps the machine.  So their "budget spent" depends
on this machine's speed, not on its load, and is stored too, under a key that adds the host; definite
verdicts ("certified", "not certified") hold anywhere and are stored under the key alone.  A certificate
computed in this process (no ``fork``, a Dask campaign, a process that failed) keeps the wall clock, and
its "budget spent" is not stored.

Where ``fork`` is not available (or under a Dask scheduler, whose runs are elsewhere) the certificates
run in this process after the runs, as before.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import multiprocessing
import os
import platform
import tempfile
from dataclasses import asdict
from pathlib import Path

import numpy as np

from .._version import __version__

CACHE_FORMAT = 1
DEFINITE = ("certified", "not certified")  # cached anywhere; "budget spent" only on the CPU clock, per host


def cache_key(design, spec, controller: str, budget: float) -> str:
    """sha256 of what the certificate of ``controller`` for the sweep ``spec`` depends on."""
    from .sweep import SweepUncertainty

    unc = SweepUncertainty(**spec.uncertainty).certified_part
    robot = json.dumps(asdict(design.robot.spec), sort_keys=True, default=repr)
    ident = {"format": CACHE_FORMAT, "version": __version__, "robot": robot, "controller": controller,
             "q_l": [repr(float(x)) for x in np.asarray(design.q_l).reshape(-1)],
             "lambda1": None if design.lambda1 is None else np.asarray(design.lambda1, dtype=float).tolist(),
             "lambda2": None if design.lambda2 is None else np.asarray(design.lambda2, dtype=float).tolist(),
             "reference": spec.reference, **unc.as_dict(), "budget": float(budget)}
    return hashlib.sha256(json.dumps(ident, sort_keys=True, default=repr).encode()).hexdigest()


def budget_key(key: str) -> str:
    """The key of a "budget spent" computed on the CPU clock: ``key`` and this host (its speed decides it)."""
    ident = {"key": key, "clock": "cpu", "host": platform.node(), "machine": platform.machine(),
             "processor": platform.processor()}
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()


def _path(key: str) -> Path | None:
    from ..model.cache import cache_dir

    d = cache_dir()
    return None if d is None else d / "certificates" / f"{key}.json"


def load(key: str) -> dict | None:
    """The cached certificate entry for ``key`` (``{"verdict", "bound", "reasons", "notes"}``), or None."""
    p = _path(key)
    if p is None:
        return None
    try:
        entry = json.loads(p.read_text(encoding="utf-8"))
        if entry.get("key") != key or not {"verdict", "bound", "reasons", "notes"} <= set(entry["cert"]):
            return None
        return entry["cert"]
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def store(key: str, cert: dict) -> None:
    """Write atomically; a cache that cannot be written is skipped."""
    p = _path(key)
    if p is None:
        return
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".json", dir=p.parent)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                json.dump({"key": key, "cert": cert}, fh)
            os.replace(tmp, p)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
    except OSError:
        pass


def _one(design, spec, controller: str, budget: float) -> dict:
    """``certificate_bounds`` of one controller, without the sweep-specific notes (added on collection)."""
    from dataclasses import replace

    from .sweep import certificate_bounds

    # the note on sensors depends on the sweep, not on the certificate: leave it out
    bare = replace(spec, controllers=[controller], sensors="ideal")
    return certificate_bounds(design, bare, budget=budget)[controller]


def _child(conn, design, spec, controller, budget):
    os.environ["RFL_BUDGET_CLOCK"] = "cpu"  # this process's CPU time: the same work however busy the runs keep the cores
    try:
        conn.send(("ok", _one(design, spec, controller, budget)))
    except BaseException as exc:  # reported in the parent, which falls back to computing it there
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        conn.close()


def _sweep_notes(spec) -> list[str]:
    notes = []
    if spec.sensors != "ideal":
        notes.append(f"the {spec.sensors} sensor chain and sampling at Ts are outside the certificate")
    return notes


class Pending:
    """The certificates of a sweep: cached ones at once, the others from their processes."""

    def __init__(self, design, spec, budget: float, concurrent: bool = True):
        self.design, self.spec, self.budget = design, spec, budget
        self.keys = {c: cache_key(design, spec, c, budget) for c in spec.controllers}
        self.done: dict[str, dict] = {}
        self.cached: list[str] = []
        self.procs: dict[str, tuple] = {}
        concurrent = concurrent and "fork" in multiprocessing.get_all_start_methods()
        for c, k in self.keys.items():
            hit = load(k)
            if hit is None and concurrent:  # a "budget spent" of this host's CPU clock answers a concurrent run too
                hit = load(budget_key(k))
            if hit is not None:
                self.done[c] = hit
                self.cached.append(c)
        todo = [c for c in spec.controllers if c not in self.done]
        if concurrent and todo:
            mp = multiprocessing.get_context("fork")
            for c in todo:
                recv, send = mp.Pipe(duplex=False)
                p = mp.Process(target=_child, args=(send, design, spec, c, budget), daemon=True)
                p.start()
                send.close()
                self.procs[c] = (p, recv)

    def result(self) -> dict[str, dict]:
        """Per controller, in the sweep's order, as ``certificate_bounds`` returns it (each stored in the cache)."""
        out = {}
        for c in self.spec.controllers:
            cert = self.done.get(c)
            cpu_clock = False
            if cert is None and c in self.procs:
                p, recv = self.procs.pop(c)
                try:
                    status, val = recv.recv()
                except EOFError:
                    status, val = "error", "the certificate's process ended without a result"
                p.join()
                cert = val if status == "ok" else None
                cpu_clock = cert is not None
            if cert is None:
                cert = _one(self.design, self.spec, c, self.budget)
            if c not in self.cached and cert["verdict"] in DEFINITE:
                store(self.keys[c], cert)
            elif c not in self.cached and cpu_clock and cert["verdict"] == "budget spent":
                store(budget_key(self.keys[c]), cert)
            cert = dict(cert, notes=list(cert["notes"]) + _sweep_notes(self.spec))
            out[c] = cert
        return out

    def close(self) -> None:
        """Stop the processes still running (an interrupted sweep)."""
        for p, recv in self.procs.values():
            if p.is_alive():
                p.terminate()
            p.join()
            recv.close()
        self.procs.clear()


def start(design, spec, budget: float, concurrent: bool = True) -> Pending:
    """Begin the certificates of ``spec``'s controllers for its uncertainty box (mass, payload, viscous) and reference."""
    return Pending(design, spec, budget, concurrent)


__all__ = ["Pending", "budget_key", "cache_key", "load", "start", "store"]

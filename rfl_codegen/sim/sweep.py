"""Robustness campaigns: many closed-loop runs of the compiled loop over sampled plant-parameter errors.

``--uncertainty mass=0.2,payload=0.5,viscous=0.05`` means (mass and payload as in
:mod:`rfl_codegen.model.uncertain`, i.e. as ``analyze --uncertainty``): link i's mass, first and second
moments scaled by its own factor s_i in [1 - 0.2, 1 + 0.2]; a point mass m_p in [0, 0.5] kg at the tip;
and an extra viscous friction c_j in [0, 0.05] N m s/rad added to each joint j's, each independently.
The 2n + 1 parameters are sampled by a scrambled Sobol sequence (or a Latin hypercube) from the seed,
in the unit cube mapped onto the box; every sample is run under every controller (paired runs).

Each run is one call of the compiled closed loop (:mod:`rfl_codegen.sim.compiled`) and records per
joint max |e_j|, the MSE (k = 100, over the last ``window`` seconds or the whole run), the peak applied
torque, and the time saturated (periods with any joint clamped, times Ts).  A run depends only on its
parameters, so the results are the same whatever the worker count or batching (tested).

Rows go to ``DIR/runs.csv`` as they complete (floats written exactly, ``repr``); ``DIR/sweep.json``
holds the campaign's definition, and a restarted sweep with the same definition skips the rows it
finds (a torn last line is dropped).  Work runs on local processes (``concurrent.futures``) or, with a
scheduler address, on a Dask distributed cluster.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import json
import math
import multiprocessing
import os
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .. import progress
from ..errors import DesignError
from ..model.uncertain import Uncertainty, parse_uncertainty
from .compiled import CompiledLoop, LoopSource, loop_source
from .references import make_reference
from .sensors import initial_sensor_state, preset
from .simulate import SimConfig, _reference_on_grid, reference_grid
from .sweep_io import fmt, lock, probe_scheduler, read_rows, same_sweep, write_rows

SCHEMA = 1
KEYS = ("mass", "payload", "viscous")
METHODS = ("sobol", "lhs")
MAX_SAMPLES = 2**20  # the CLI's bound too (cli.common.NUMBER_LIMITS)


@dataclass(frozen=True)
class SweepUncertainty(Uncertainty):
    """The sampled box: :class:`Uncertainty`'s ``mass`` (relative, per link), ``payload`` (kg at the tip) and
    ``viscous`` (N m s/rad added to each joint, in [0, viscous]), with its checks."""

    @property
    def certified_part(self) -> Uncertainty:
        """The box the certificates judge: all of it (friction is a parameter of the certificates too)."""
        return Uncertainty(self.mass, self.payload, self.viscous)


def parse_sweep_uncertainty(text: str | None) -> SweepUncertainty:
    """``mass=0.2,payload=0.5,viscous=0.05`` (any key may be left out), by
    :func:`~rfl_codegen.model.uncertain.parse_uncertainty`; a negative mass or payload is named as such."""
    from ..validate import keyvals

    if not text:
        return SweepUncertainty()
    # a key named twice is refused (docs/cli.md, input policy), not the last one silently taken
    given = keyvals(text, "--uncertainty", KEYS, "mass=0.2,payload=0.5,viscous=0.05", err=DesignError)
    for k in ("mass", "payload"):
        if k in given:
            try:
                if not float(given[k]) >= 0:
                    raise DesignError(f"--uncertainty: {k} must be a finite number >= 0, got {given[k]}")
            except ValueError:
                pass  # parse_uncertainty names it
    u = parse_uncertainty(text)
    return SweepUncertainty(u.mass, u.payload, u.viscous)


def sample_params(n: int, unc: SweepUncertainty, samples: int, seed: int, method: str = "sobol") -> np.ndarray:
    """(samples, 2n + 1) plant parameters p = (s, m_p, c), from the unit cube of dimension 2n + 1."""
    from scipy.stats import qmc

    if samples < 1:
        raise DesignError("--samples: at least 1")
    if samples > MAX_SAMPLES:  # before the (samples, 2n + 1) array is allocated
        raise DesignError(f"--samples: at most {MAX_SAMPLES}, got {samples}")
    d = 2 * n + 1
    if method == "sobol":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            U = qmc.Sobol(d, scramble=True, seed=seed).random_base2(max(0, math.ceil(math.log2(samples))))[:samples]
    elif method == "lhs":
        U = qmc.LatinHypercube(d, seed=seed).random(samples)
    else:
        raise DesignError(f"--design: unknown sampling {method!r} (use {', '.join(METHODS)})")
    s = 1.0 - unc.mass + 2.0 * unc.mass * U[:, :n]
    m_p = unc.payload * U[:, n : n + 1]
    c = unc.viscous * U[:, n + 1 :]
    return np.hstack([s, m_p, c])


@dataclass
class SweepSpec:
    """The campaign's definition (``DIR/sweep.json``): a restart must match it."""

    robot: str
    joints: list[str]
    controllers: list[str]
    uncertainty: dict
    samples: int
    seed: int
    method: str
    reference: str
    sensors: str
    t_end: float
    dt: float
    Ts: float
    window: float | None
    saturate: bool
    design: dict = field(default_factory=dict)
    inputs: dict = field(default_factory=dict)  # sha256 of every file the sweep reads beyond the spec (a CSV reference)

    def as_dict(self) -> dict:
        return {"schema": SCHEMA, **asdict(self)}


def columns(joints: list[str]) -> list[str]:
    n = len(joints)
    par = [f"s_{j}" for j in joints] + ["m_p"] + [f"c_{j}" for j in joints]
    met = ([f"max_e_{j}" for j in joints] + [f"mse_{j}" for j in joints] + [f"peak_tau_{j}" for j in joints]
           + ["t_saturated", "periods", "diverged"])
    assert len(par) == 2 * n + 1
    return ["sample", "controller", *par, *met]


# ------------------------------------------------------------------ the work (runs in workers)


@dataclass
class Context:
    """What every worker needs: the loops' C sources, the reference on the grid, the start."""

    sources: dict[str, LoopSource]
    R: np.ndarray
    x0: np.ndarray
    s0: np.ndarray
    k_window: int
    Ts: float
    k_mse: float = 100.0


def _run_one(ctx: Context, ctrl: str, p: np.ndarray) -> list[float]:
    loop = CompiledLoop.cached(ctx.sources[ctrl])
    r = loop.run(ctx.R, p, ctx.x0, ctx.s0, record=False, k_window=ctx.k_window)
    N = ctx.R.shape[1]
    diverged = r.steps < N or not r.finite
    count = N - ctx.k_window
    if diverged:
        inf = [math.inf] * (3 * len(r.max_abs_e))
        return [*inf, math.inf, r.steps, 1]
    mse = ctx.k_mse * r.sum_e2 / count
    return [*r.max_abs_e, *mse, *r.peak_tau, r.saturated * ctx.Ts, r.steps, 0]


def run_batch(ctx: Context, batch: list[tuple[int, str, list[float]]]) -> tuple[list[list], float]:
    """Rows ``[sample, controller, *p, *metrics]`` of a batch of (sample, controller, p), and the CPU
    seconds they took (this thread's)."""
    t0 = time.thread_time()
    rows = [[i, ctrl, *p, *_run_one(ctx, ctrl, np.asarray(p))] for i, ctrl, p in batch]
    return rows, time.thread_time() - t0


_CTX: Context | None = None


def _init_worker(ctx: Context) -> None:
    global _CTX
    _CTX = ctx
    for src in ctx.sources.values():
        CompiledLoop.cached(src)


def _pool_batch(batch):
    return run_batch(_CTX, batch)


# ------------------------------------------------------------------ the campaign


@dataclass
class SweepResult:
    spec: SweepSpec
    rows: list[list]  # sorted by (controller, sample)
    columns: list[str]
    wall_time: float
    ran: int  # runs done in this call (the rest were resumed)
    where: str
    cpu_time: float = 0.0  # CPU seconds of the runs done in this call (all workers)

    def metric(self, ctrl: str, name: str) -> np.ndarray:
        """(runs, n) of max_e / mse / peak_tau for one controller, in sample order."""
        joints = self.spec.joints
        idx = [self.columns.index(f"{name}_{j}") for j in joints]
        return np.array([[r[i] for i in idx] for r in self.rows if r[1] == ctrl]).reshape(-1, len(joints))

    def column(self, ctrl: str, name: str) -> np.ndarray:
        i = self.columns.index(name)
        return np.array([r[i] for r in self.rows if r[1] == ctrl])


def connect(scheduler: str, timeout: float = 5.0):
    """A Dask distributed Client for ``tcp://HOST:PORT`` (one-line error if it cannot be reached)."""
    try:
        from distributed import Client
    except ImportError:
        raise DesignError("--scheduler needs Dask distributed: pip install 'rfl_codegen[cluster]'") from None
    from urllib.parse import urlsplit

    try:
        u = urlsplit(scheduler)
        ok = u.scheme in ("tcp", "tls") and bool(u.hostname) and u.port is not None and not u.path.strip("/")
    except ValueError:
        ok = False
    if not ok:
        raise DesignError(f"--scheduler: expected tcp://HOST:PORT, got {scheduler!r}")
    if u.scheme == "tcp":
        probe_scheduler(scheduler, u.hostname, u.port, timeout)
    try:
        return Client(scheduler, timeout=f"{timeout}s")
    except Exception as exc:  # whatever answers there is not trusted: one line, never a traceback
        raise DesignError(f"--scheduler: cannot reach {scheduler} ({type(exc).__name__}: "
                          f"{str(exc).splitlines()[0] if str(exc) else 'timed out'})") from None


def _spec_digest(robot) -> str:
    """The robot's whole spec (masses, friction, limits ...): a restart on an edited spec is another sweep."""
    from dataclasses import asdict as _asdict

    text = json.dumps(_asdict(robot.spec), sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def prepare(design, controllers, unc: SweepUncertainty, samples: int, seed: int, reference: str = "exo4",
            sensors: str = "exo4", t_end: float = 10.0, dt: float = 1e-4, Ts: float | None = None,
            window: float | None = None, saturate: bool = True, method: str = "sobol"):
    """The campaign's definition, its parameter samples and the workers' context (loops compiled here)."""
    robot = design.robot
    if samples < 1:
        raise DesignError("--samples: at least 1")
    if method not in METHODS:
        raise DesignError(f"--design: unknown sampling {method!r} (use {', '.join(METHODS)})")
    for c in controllers:
        design.require(c)
    cfg = SimConfig(t_end=t_end, dt=dt, Ts=Ts, sensors=preset(sensors), saturate=saturate)
    _, N = cfg.steps()
    Ts_ = cfg.Ts or cfg.dt
    ref = make_reference(reference, reference_grid(cfg), robot.n, robot.name, q_l=design.q_l)
    R = _reference_on_grid(ref, cfg, N)
    x0 = np.concatenate([ref.q_d[0], ref.dq_d[0]])
    s0 = np.asarray(initial_sensor_state(cfg.sensors, ref.q_d[0], ref.dq_d[0]), dtype=float)
    k_window = 0 if window is None else int(np.argmax(ref.t >= ref.t[-1] - window + 1e-12))
    inputs = {}
    if reference.startswith("csv:"):  # its content, not its name: an edit in place or another folder's file
        from ..validate import MAX_CSV_BYTES, sha256_file

        inputs["reference_sha256"] = sha256_file(reference[4:], f"--reference: {reference[4:]}", MAX_CSV_BYTES)
    from ..control.laws import controller_function

    sources = {}
    for c in controllers:
        src = loop_source(robot, controller_function(design, c), cfg)
        CompiledLoop.cached(src)  # compile once here (a missing gcc fails before any work)
        sources[c] = src
    P = sample_params(robot.n, unc, samples, seed, method)
    spec = SweepSpec(robot=robot.name, joints=list(robot.joint_names), controllers=list(controllers),
                     uncertainty=asdict(unc), samples=samples, seed=seed, method=method, reference=reference,
                     sensors=sensors, t_end=t_end, dt=dt, Ts=Ts_, window=window, saturate=saturate,
                     design={"model": _spec_digest(robot),
                             "point": [float(v) for v in design.q_l],
                             "lambda1": None if design.lambda1 is None else np.asarray(design.lambda1).tolist(),
                             "lambda2": None if design.lambda2 is None else np.asarray(design.lambda2).tolist()},
                     inputs=inputs)
    ctx = Context(sources=sources, R=np.asfortranarray(R), x0=x0, s0=s0, k_window=k_window, Ts=Ts_)
    return spec, P, ctx


def run_sweep(spec: SweepSpec, P: np.ndarray, ctx: Context, out_dir: str | Path, workers: int | None = None,
              client=None, progress_bar: bool | None = False, batch_size: int | None = None) -> SweepResult:
    """Run (or resume) the campaign into ``out_dir``: local processes, or the Dask ``client``'s cluster."""
    out = Path(out_dir)
    cols = columns(spec.joints)
    definition = spec.as_dict()
    same_sweep(out / "sweep.json", definition, out)
    out.mkdir(parents=True, exist_ok=True)
    held = lock(out)
    try:
        return _run_locked(spec, P, ctx, out, cols, definition, workers, client, progress_bar, batch_size)
    finally:
        held.close()


def _run_locked(spec, P, ctx, out, cols, definition, workers, client, progress_bar, batch_size) -> SweepResult:
    csv_path, json_path = out / "runs.csv", out / "sweep.json"
    same_sweep(json_path, definition, out)  # again, now that no other sweep can write it
    done = [r for r in read_rows(csv_path, cols) if 0 <= r[0] < spec.samples and r[1] in spec.controllers
            and r[2 : 2 + P.shape[1]] == P[r[0]].tolist()]  # a row of other parameters is run again
    done = list({(r[0], r[1]): r for r in reversed(done)}.values())[::-1]  # a row written twice counts once
    seen = {(r[0], r[1]) for r in done}
    json_path.write_text(json.dumps(definition, indent=1) + "\n")
    write_rows(csv_path, cols, done)
    todo = [(i, c, P[i].tolist()) for c in spec.controllers for i in range(spec.samples) if (i, c) not in seen]
    t0 = time.perf_counter()
    nworkers = workers or os.cpu_count() or 1
    bs = batch_size or max(1, min(50, math.ceil(len(todo) / (4 * nworkers)))) if todo else 1
    batches = [todo[k : k + bs] for k in range(0, len(todo), bs)]
    rows = list(done)
    bar = progress.bar(len(todo), f"sweep {spec.robot}", "run", progress_bar)
    where = "in-process"
    cpu = 0.0
    with open(csv_path, "a", newline="") as fh:
        def take(res_cpu):
            nonlocal cpu
            res, c = res_cpu
            cpu += c
            for r in res:
                fh.write(",".join(fmt(v) for v in r) + "\n")
            fh.flush()
            rows.extend(res)
            bar.update(len(res))

        if not batches:
            pass
        elif client is not None:
            from distributed import as_completed

            where = f"dask {client.scheduler.address}"
            ctx_f = client.scatter(ctx, broadcast=True)
            futs = [client.submit(run_batch, ctx_f, b, pure=False) for b in batches]
            for f in as_completed(futs):
                take(f.result())
        elif nworkers == 1:
            for b in batches:
                take(run_batch(ctx, b))
        else:
            where = f"{nworkers} local processes"
            # fork where there is one (no re-import of the caller's __main__); spawn elsewhere
            mp = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
            with cf.ProcessPoolExecutor(nworkers, mp_context=mp, initializer=_init_worker, initargs=(ctx,)) as ex:
                for f in cf.as_completed([ex.submit(_pool_batch, b) for b in batches]):
                    take(f.result())
        os.fsync(fh.fileno())
    bar.close()
    rows.sort(key=lambda r: (spec.controllers.index(r[1]), r[0]))
    return SweepResult(spec=spec, rows=rows, columns=cols, wall_time=time.perf_counter() - t0, ran=len(todo),
                       where=where, cpu_time=cpu)


# ------------------------------------------------------------------ summary, certificate, figure


def certificate_bounds(design, spec: SweepSpec, budget: float = 30.0) -> dict[str, dict]:
    """Per controller: the tracking certificate for the sweep's box (mass, payload, viscous) and reference
    (``certify_tracking``), as ``{"verdict", "bound" (per joint or None), "reasons", "notes"}``."""
    from ..certify import certify_tracking
    from ..errors import RflError

    unc = SweepUncertainty(**spec.uncertainty)
    out = {}
    for c in spec.controllers:
        try:
            tc = certify_tracking(design, c, spec.reference, uncertainty=unc.certified_part, budget=budget,
                                  find_amplitude=False)
        except RflError as exc:
            out[c] = {"verdict": "no certificate", "bound": None, "reasons": [str(exc)], "notes": []}
            continue
        bound = tc.tracking_bound.tolist() if (tc.certified and tc.tracking_bound is not None) else None
        notes = list(tc.notes)
        if spec.sensors != "ideal":
            notes.append(f"the {spec.sensors} sensor chain and sampling at Ts are outside the certificate")
        out[c] = {"verdict": tc.verdict, "bound": bound, "reasons": list(tc.reasons), "notes": notes}
    return out


def summary(res: SweepResult, certs: dict[str, dict] | None = None) -> dict:
    """Per controller: runs, diverged, max |e_j| (median, p95, worst per joint), MSE median, peak torque,
    time saturated; and the worst case against the certificate's bound where there is one."""
    out = {}
    for c in res.spec.controllers:
        E = res.metric(c, "max_e")
        if E.size == 0:
            continue
        div = res.column(c, "diverged").astype(bool)
        ok = E[~div]
        worst_sample = int(res.column(c, "sample")[np.argmax(np.max(np.where(np.isfinite(E), E, np.inf), axis=1))])
        d = {
            "runs": int(E.shape[0]),
            "diverged": int(div.sum()),
            "max_e_median": np.median(ok, axis=0).tolist() if ok.size else None,
            "max_e_p95": np.percentile(ok, 95, axis=0).tolist() if ok.size else None,
            "max_e_worst": np.max(E, axis=0).tolist(),
            "worst_sample": worst_sample,
            "mse_median": np.median(res.metric(c, "mse")[~div], axis=0).tolist() if ok.size else None,
            "peak_tau_worst": np.max(res.metric(c, "peak_tau"), axis=0).tolist(),
            "t_saturated_mean": float(np.mean(res.column(c, "t_saturated"))),
        }
        if certs and c in certs:
            cert = certs[c]
            d["certificate"] = dict(cert)
            if cert["bound"] is not None:
                d["certificate"]["inside"] = bool(np.all(np.asarray(d["max_e_worst"]) <= np.asarray(cert["bound"])))
        out[c] = d
    return out


def summary_text(res: SweepResult, summ: dict) -> str:
    from ..report.format import describe_reference, table

    sp = res.spec
    j = sp.joints
    unc = SweepUncertainty(**sp.uncertainty)
    lines = [f"sweep {sp.robot}: {sp.samples} samples ({sp.method}, seed {sp.seed}) x {len(sp.controllers)} "
             f"controller(s), reference {describe_reference(sp.reference)}, sensors {sp.sensors}, {sp.t_end:g} s at dt {sp.dt:g}",
             f"uncertainty: link masses +-{100 * unc.mass:g}%, payload 0..{unc.payload:g} kg, "
             f"extra viscous 0..{unc.viscous:g} N m s/rad per joint",
             f"{res.ran} run(s) in {res.wall_time:.1f} s ({res.where}; {res.cpu_time:.1f} CPU s, "
             f"{1e6 * res.cpu_time / max(1, res.ran * round(sp.t_end / sp.dt)):.2f} us a step); "
             f"{len(res.rows) - res.ran} resumed", ""]
    rows = []
    for c, d in summ.items():
        for k, name in enumerate(j):
            rows.append([c if k == 0 else "", name, f"{d['max_e_median'][k]:.3g}" if d["max_e_median"] else "-",
                         f"{d['max_e_p95'][k]:.3g}" if d["max_e_p95"] else "-", f"{d['max_e_worst'][k]:.3g}",
                         cert_cell(d, k), f"{d['mse_median'][k]:.3g}" if d["mse_median"] else "-",
                         f"{d['peak_tau_worst'][k]:.3g}"])
    lines.append(table(["controller", "joint", "max|e| median [rad]", "p95 [rad]", "worst [rad]", "certified bound [rad]",
                        "MSE median [rad^2]", "peak |tau| [N m]"], rows))
    lines.append("")
    for c, d in summ.items():
        s = (f"{c}: {d['runs']} runs, {d['diverged']} diverged, saturated {d['t_saturated_mean']:.3g} s on average, "
             f"worst case sample {d['worst_sample']}")
        cert = d.get("certificate")
        if cert:
            if cert["bound"] is None:
                why = "; ".join(cert["reasons"]) or cert["verdict"]
                s += f"; the reference is not certified ({cert['verdict']}: {why})"
            else:
                s += (f"; worst case {'inside' if cert['inside'] else 'OUTSIDE'} the certificate's bound for "
                      f"mass +-{100 * unc.mass:g}%, payload {unc.payload:g} kg")
                if cert["notes"]:
                    s += " (the certificate assumes: " + "; ".join(cert["notes"]) + ")"
        lines.append(s)
    return "\n".join(lines)


def cert_cell(d: dict, k: int) -> str:
    cert = d.get("certificate")
    if not cert:
        return "-"
    if cert["bound"] is None:
        return "not certified"
    return f"{cert['bound'][k]:.3g}"


def plot(res: SweepResult, summ: dict, path: str | Path) -> Path:
    """Per joint: the distribution of max |e_j| over the runs for each controller (log scale), with the
    certificate's bound as a dashed line where there is one (needs matplotlib, the ``plots`` extra)."""
    from ..report.plots import pyplot

    plt = pyplot("the sweep's figure")

    sp = res.spec
    n = len(sp.joints)
    fig, axes = plt.subplots(1, n, figsize=(max(6.0, 3.2 * n + 1), 4.2), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, ax in enumerate(axes[0]):
        data, labels = [], []
        for c in sp.controllers:
            E = res.metric(c, "max_e")[:, k]
            data.append(E[np.isfinite(E) & (E > 0)])  # a log axis: diverged (inf) and exact (0) runs are left out
            labels.append(c)
        ax.boxplot(data, whis=(0, 100), widths=0.5)
        rng = np.random.default_rng(0)
        for i, (e, c) in enumerate(zip(data, sp.controllers)):
            ax.scatter(i + 1 + rng.uniform(-0.15, 0.15, e.size), e, s=4, alpha=0.4, color=colors[i % len(colors)])
            b = (summ.get(c, {}).get("certificate") or {}).get("bound")
            if b is not None:
                ax.hlines(b[k], i + 0.6, i + 1.4, colors=colors[i % len(colors)], linestyles="--",
                          label=f"certified bound ({c})")
        ax.set_xticks(range(1, len(labels) + 1), labels, rotation=15)
        if any(e.size for e in data) or ax.get_legend_handles_labels()[0]:
            ax.set_yscale("log")
        else:  # every run diverged (or tracked exactly): still a figure, saying so
            ax.text(0.5, 0.5, "no run with a finite error > 0", ha="center", va="center", transform=ax.transAxes,
                    fontsize=8)
        ax.set_title(sp.joints[k])
        if k == 0:
            ax.set_ylabel("max |e_j| over the run [rad]")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="lower right")
    from ..report.format import describe_reference

    unc = SweepUncertainty(**sp.uncertainty)
    fig.suptitle(f"{sp.robot}: max |e_j| over {sp.samples} sampled plants, reference {describe_reference(sp.reference)}, "
                 f"sensors {sp.sensors}\n"
                 f"mass +-{100 * unc.mass:g}%, payload <= {unc.payload:g} kg, extra viscous <= {unc.viscous:g} N m s/rad",
                 fontsize=9)
    uncert = [c for c in sp.controllers if (summ.get(c, {}).get("certificate") or {"bound": 0})["bound"] is None]
    if uncert:
        fig.text(0.5, 0.01, f"no certified bound for {', '.join(uncert)} on this reference and box", ha="center",
                 fontsize=8, style="italic")
    fig.tight_layout(rect=(0, 0.04 if uncert else 0, 1, 1))
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


__all__ = ["Context", "SweepResult", "SweepSpec", "SweepUncertainty", "certificate_bounds", "columns", "connect",
           "parse_sweep_uncertainty", "plot", "prepare", "read_rows", "run_batch", "run_sweep", "sample_params",
           "summary", "summary_text"]

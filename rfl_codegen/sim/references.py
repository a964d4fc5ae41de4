"""Reference trajectories: q_d, dq_d, ddq_d sampled on a time grid (n x N arrays)."""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.integrate

from ..errors import DesignError


@dataclass
class Reference:
    """A reference sampled at times ``t``: ``q_d``, ``dq_d``, ``ddq_d`` of shape (N, n)."""

    name: str
    t: np.ndarray
    q_d: np.ndarray  # (N, n)
    dq_d: np.ndarray
    ddq_d: np.ndarray

    def __repr__(self) -> str:
        return f"Reference({self.name!r}, n={self.q_d.shape[1]}, samples={self.t.size})"


def duffing(t: np.ndarray, omega: float = 2.0, gain: float = 7.0) -> Reference:
    """The chaotic Duffing reference (34) of section 5.1:

    z1' = z2 w pi,  z2' = (-0.25 z2 + z1 - 1.05 z1^3 + 0.3 sin(w pi t)) w pi,  q_d = 7 z1,
    z(0) = 0, w = 2 rad/s; integrated with scipy's DOP853 to 1e-11.
    """
    wp = omega * np.pi

    def f(tt, z):
        return [z[1] * wp, (-0.25 * z[1] + z[0] - 1.05 * z[0] ** 3 + 0.3 * np.sin(wp * tt)) * wp]

    sol = scipy.integrate.solve_ivp(f, (float(t[0]), float(t[-1])), [0.0, 0.0], method="DOP853", t_eval=t,
                                    rtol=1e-11, atol=1e-12)
    z1, z2 = sol.y
    dz1 = z2 * wp
    dz2 = (-0.25 * z2 + z1 - 1.05 * z1**3 + 0.3 * np.sin(wp * t)) * wp
    return Reference("duffing", t, (gain * z1)[:, None], (gain * dz1)[:, None], (gain * dz2 * wp)[:, None])


def setpoint(t: np.ndarray, value, n: int) -> Reference:
    v = np.broadcast_to(np.asarray(value, dtype=float), (n,))
    N = t.size
    return Reference("setpoint", t, np.tile(v, (N, 1)), np.zeros((N, n)), np.zeros((N, n)))


def _exo4_terms(t, sin, cos):
    """(36) and its exact derivatives, per joint, for numpy or CasADi sin/cos."""
    w = np.pi / 3
    s, c = sin(w * t), cos(w * t)
    q = [0.3 * s, np.pi / 2 - 0.4 * c, -0.2 - 0.55 * s, 0.35 + 0.2 * c]
    dq = [0.3 * w * c, 0.4 * w * s, -0.55 * w * c, -0.2 * w * s]
    ddq = [-0.3 * w * w * s, 0.4 * w * w * c, 0.55 * w * w * s, -0.2 * w * w * c]
    return q, dq, ddq


def exo4_trajectory(t: np.ndarray) -> Reference:
    """The exoskeleton trajectories (36) of section 5.2, with exact derivatives."""
    q, dq, ddq = (np.stack(x, axis=1) for x in _exo4_terms(np.asarray(t, dtype=float), np.sin, np.cos))
    return Reference("exo4", t, q, dq, ddq)


SINE_AMPLITUDE = 0.1  # rad (m for a prismatic joint)
SINE_PERIOD = 4.0  # s


def parse_sine(spec: str) -> tuple[float, float]:
    """(amplitude, period) of ``sine[:AMP[,PERIOD]]``; defaults :data:`SINE_AMPLITUDE`, :data:`SINE_PERIOD`."""
    args = spec.split(":", 1)[1] if ":" in spec else ""
    try:
        vals = [float(x) for x in args.split(",")] if args.strip() else []
    except ValueError:
        raise DesignError(f"--reference: bad numbers in {spec!r} (use sine[:AMP[,PERIOD]])") from None
    if len(vals) > 2:
        raise DesignError(f"--reference: {spec!r} has {len(vals)} values (use sine[:AMP[,PERIOD]])")
    amp = vals[0] if vals else SINE_AMPLITUDE
    period = vals[1] if len(vals) > 1 else SINE_PERIOD
    if not (np.isfinite(amp) and amp >= 0):
        raise DesignError(f"--reference: sine amplitude must be finite and >= 0, got {amp:g}")
    if not (np.isfinite(period) and period > 0):
        raise DesignError(f"--reference: sine period must be > 0, got {period:g}")
    return amp, period


def _sine_terms(t, q_l, amp: float, period: float, sin, cos):
    """q_d = q_l + amp sin(w t) on every joint, w = 2 pi / period, with exact derivatives."""
    w = 2.0 * np.pi / period
    s, c = sin(w * t), cos(w * t)
    return [q + amp * s for q in q_l], [amp * w * c for _ in q_l], [-amp * w * w * s for _ in q_l]


def sine(t: np.ndarray, q_l, amp: float = SINE_AMPLITUDE, period: float = SINE_PERIOD) -> Reference:
    """A sinusoid around the operating point on every joint: ``q_d(t) = q_l + amp sin(2 pi t / period)``.

    Parameters
    ----------
    t : ndarray
        Sample times, seconds.
    q_l : array_like
        Operating-point position (n values): the centre of the motion.
    amp : float
        Amplitude, rad (m for a prismatic joint).
    period : float
        Period, seconds.

    Returns
    -------
    Reference
        Starting at ``q_l`` with velocity ``amp * 2 pi / period`` on every joint.
    """
    q_l = [float(x) for x in np.asarray(q_l, dtype=float).reshape(-1)]
    t = np.asarray(t, dtype=float)
    q, dq, ddq = (np.stack(x, axis=1) for x in _sine_terms(t, q_l, amp, period, np.sin, np.cos))
    return Reference(f"sine:{amp:g},{period:g}", t, q, dq, ddq)


@dataclass(frozen=True)
class SymbolicReference:
    """A reference known in closed form: ``f(t) -> (q_d, dq_d, ddq_d)`` as a CasADi SX Function.

    ``period`` is its period in seconds (None if constant), so that one period
    covers all time.
    """

    name: str
    f: object  # casadi.Function
    period: float | None


def symbolic_reference(spec: str, n: int, robot_name: str = "", q_l=None) -> SymbolicReference | None:
    """The closed form of ``setpoint[...]``, ``exo4`` and ``sine[...]``; None for references known only on samples.

    The certificate encloses a closed-form reference rigorously over a whole
    period; ``duffing`` (an ODE solution) and ``csv:`` files are samples.
    ``sine`` needs ``q_l``, the operating point it moves around.
    """
    import casadi as ca

    t = ca.SX.sym("t")
    if spec == "sine" or spec.startswith("sine:"):
        ref = make_reference(spec, np.zeros(1), n, robot_name, q_l=q_l)  # the same checks
        amp, period = parse_sine(spec)
        q_list = [float(x) for x in np.asarray(q_l, dtype=float).reshape(-1)]
        q, dq, ddq = (ca.vertcat(*x) for x in _sine_terms(t, q_list, amp, period, ca.sin, ca.cos))
        return SymbolicReference(ref.name, ca.Function("ref", [t], [q, dq, ddq], ["t"], ["q_d", "dq_d", "ddq_d"]),
                                 period if amp > 0 else None)
    if spec.startswith("setpoint"):
        ref = make_reference(spec, np.zeros(1), n, robot_name)
        z = ca.DM.zeros(n)
        f = ca.Function("ref", [t], [ca.DM(ref.q_d[0]) + 0 * t, z + 0 * t, z + 0 * t], ["t"], ["q_d", "dq_d", "ddq_d"])
        return SymbolicReference(ref.name, f, None)
    if spec == "exo4":
        make_reference(spec, np.zeros(1), n, robot_name)  # the same checks
        q, dq, ddq = (ca.vertcat(*x) for x in _exo4_terms(t, ca.sin, ca.cos))
        return SymbolicReference("exo4", ca.Function("ref", [t], [q, dq, ddq], ["t"], ["q_d", "dq_d", "ddq_d"]), 6.0)
    if not spec.startswith("csv:"):
        make_reference(spec, np.array([0.0, 1e-3]), n, robot_name)  # unknown names and wrong sizes fail here
    return None


def from_csv(path: str | Path, t: np.ndarray, n: int) -> Reference:
    """A user reference: CSV with a header, column ``t`` and ``q1..qn`` (optionally ``dq1..dqn``,
    ``ddq1..ddqn``, all n of a kind or none); missing derivatives come from a second-order finite
    difference of the linearly interpolated samples.

    Every value of every column read must be a finite number (the first one that is not is named
    with its line); the file is at most :data:`~rfl_codegen.validate.MAX_CSV_BYTES`, UTF-8.
    """
    from .. import validate

    p = Path(path)
    where = f"--reference: {p}"
    text = validate.decode(validate.read_bytes(p, where, validate.MAX_CSV_BYTES, err=_csv_fail(where)), where,
                           err=_csv_fail(where))
    try:
        rows = list(csv.DictReader(io.StringIO(text, newline="")))
    except csv.Error as exc:
        raise DesignError(f"{where}: not a CSV file ({exc})") from None
    if not rows:
        raise DesignError(f"{where}: no data rows")
    cols = [c for c in (rows[0].keys()) if c is not None]
    need = ["t"] + [f"q{i + 1}" for i in range(n)]
    missing = [c for c in need if c not in cols]
    if missing:
        raise DesignError(f"{where}: missing column(s) {', '.join(missing)} (need t, q1..q{n})")
    for prefix in ("dq", "ddq"):
        have = [f"{prefix}{i + 1}" in cols for i in range(n)]
        if any(have) and not all(have):
            lack = ", ".join(f"{prefix}{i + 1}" for i in range(n) if not have[i])
            raise DesignError(f"{where}: has some {prefix} columns but not {lack} (give {prefix}1..{prefix}{n} or none)")

    def col(name):
        out = np.empty(len(rows))
        for k, r in enumerate(rows):
            try:
                out[k] = float(r[name])
            except (TypeError, ValueError):
                raise DesignError(f"{where}: line {k + 2}, column {name}: not a number ({r[name]!r})") from None
            if not np.isfinite(out[k]):
                raise DesignError(f"{where}: line {k + 2}, column {name}: {r[name].strip()} is not a finite number")
        return out

    ts = col("t")
    if np.any(np.diff(ts) <= 0):
        raise DesignError(f"{where}: column t must increase strictly")

    def interp(prefix):
        return np.stack([np.interp(t, ts, col(f"{prefix}{i + 1}")) for i in range(n)], axis=1)

    q = interp("q")
    dt = t[1] - t[0] if t.size > 1 else 1.0
    dq = interp("dq") if "dq1" in cols else np.gradient(q, dt, axis=0)
    ddq = interp("ddq") if "ddq1" in cols else np.gradient(dq, dt, axis=0)
    return Reference(f"csv:{p.name}", t, q, dq, ddq)


def _csv_fail(where):
    return lambda reason: DesignError(f"{where}: {reason}")


def check_reference(ref: Reference, spec: str) -> Reference:
    """``ref`` if every value of q_d, dq_d, ddq_d is finite and within :data:`~rfl_codegen.validate.MAX_ABS_VALUE`
    (every form, every column, every command: a NaN velocity would be clamped into a normal-looking run);
    else one DesignError naming the quantity, joint and time."""
    from ..validate import MAX_ABS_VALUE

    for label, a in (("q", ref.q_d), ("dq", ref.dq_d), ("ddq", ref.ddq_d)):
        a = np.asarray(a, dtype=float)
        bad = ~np.isfinite(a) | (np.abs(a) > MAX_ABS_VALUE)
        if bad.any():
            k, j = np.argwhere(bad)[0]
            x = a[k, j]
            why = "is not finite" if not np.isfinite(x) else f"is beyond any joint (magnitudes at most {MAX_ABS_VALUE:g})"
            raise DesignError(f"--reference {spec}: {label}{j + 1} at t = {ref.t[k]:g} s is {x:g}, which {why}"
                              .replace(f"is {x:g}, which is not finite", f"is {x:g} (not finite)"))
    return ref


def make_reference(spec: str, t: np.ndarray, n: int, robot_name: str = "", q_l=None) -> Reference:
    """The reference ``spec`` sampled at the times ``t``.

    Parameters
    ----------
    spec : str
        ``duffing`` (1 joint, eq. 34), ``setpoint[:v1,v2,...]`` (default pi/4),
        ``exo4`` (4 joints, eq. 36), ``sine[:AMP[,PERIOD]]`` (any n: ``q_l + AMP
        sin(2 pi t / PERIOD)`` on every joint, default 0.1 rad and 4 s) or ``csv:PATH``.
    t : ndarray
        Sample times, seconds.
    n : int
        Number of joints.
    robot_name : str
        For error messages.
    q_l : array_like, optional
        The operating point; needed by ``sine``.

    Returns
    -------
    Reference

    Raises
    ------
    DesignError
        If ``spec`` is not a reference, or any value of it (position, velocity, acceleration, every
        joint) is not finite or beyond any joint (:func:`check_reference`).
    """
    if not isinstance(spec, str) or len(spec) > 4096:
        raise DesignError("--reference: expected a reference string of at most 4096 characters")
    t = np.asarray(t, dtype=float)
    if not np.all(np.isfinite(t)):
        raise DesignError("--reference: the sample times must be finite")
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # non-finite values are named below
        ref = _make_reference(spec, t, n, robot_name, q_l)
    return check_reference(ref, spec)


def _make_reference(spec: str, t: np.ndarray, n: int, robot_name: str, q_l) -> Reference:
    if spec == "sine" or spec.startswith("sine:"):
        if q_l is None:
            raise DesignError("--reference sine moves around the operating point: give q_l")
        q_l = np.asarray(q_l, dtype=float).reshape(-1)
        if q_l.size != n or not np.all(np.isfinite(q_l)):
            raise DesignError(f"--reference sine: q_l needs {n} finite values, got {q_l.size}")
        return sine(t, q_l, *parse_sine(spec))
    if spec == "duffing":
        if n != 1:
            raise DesignError(f"--reference duffing is the 1-DOF reference (34); {robot_name} has {n} joints")
        return duffing(t)
    if spec.startswith("setpoint"):
        vals = spec.split(":", 1)[1] if ":" in spec else None
        try:
            v = [float(x) for x in vals.split(",")] if vals else [np.pi / 4]
        except ValueError:
            raise DesignError(f"--reference: bad set-point values in {spec!r}") from None
        if len(v) not in (1, n):
            raise DesignError(f"--reference: set-point needs 1 or {n} values")
        if not all(np.isfinite(v)):
            raise DesignError(f"--reference: set-point values must be finite, got {spec!r}")
        return setpoint(t, v if len(v) == n else v * n, n)
    if spec == "exo4":
        if n != 4:
            raise DesignError(f"--reference exo4 is the 4-DOF trajectory (36); {robot_name} has {n} joints")
        return exo4_trajectory(t)
    if spec.startswith("csv:"):
        return from_csv(spec[4:], t, n)
    raise DesignError(f"--reference: unknown {spec!r} (use duffing, setpoint[:v,...], exo4, sine[:AMP[,PERIOD]] "
                      "or csv:PATH)")


__all__ = ["SINE_AMPLITUDE", "SINE_PERIOD", "Reference", "SymbolicReference", "duffing", "exo4_trajectory", "from_csv",
           "make_reference", "parse_sine", "setpoint", "sine", "symbolic_reference"]

"""Closed-loop simulation of the nonlinear robot with a controller in the loop.

The plant is integrated by fixed-step RK4 (the paper's ODE4) at ``dt``; the
controller runs every ``Ts`` (a multiple of ``dt``) on sensor readings and its
torque is held (zero-order hold) and saturated at the plant's torque limits.
With ``delay = d`` (the rig's computation delay, in controller periods) the torque applied on
[t_k, t_k+1) is the command computed from the measurement at t_{k-d}; the first d periods apply
the command computed from the measurement at t_0 (the controller is running when the run starts).
One control period -- sensors, controller, delay, saturation, ``Ts/dt`` RK4 steps --
is one CasADi Function, and the whole run is its ``mapaccum`` (evaluated in
CasADi's virtual machine, not a Python loop), in chunks for the progress bar.

Controllers in the loop:

* ``python``: the controller's CasADi Function (the Python reference);
* ``sil``: the package's compiled CasADi C, loaded with ``casadi.external``
  into the same loop (double precision only: CasADi's external interface is double);
* ``sil-api``: the package's public C API through ctypes, one call per period
  (any precision; status codes recorded), with the same sensor and plant Functions.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from .. import progress
from ..errors import DesignError
from ..model.robot import Robot
from ..model.spec import RobotSpec
from .references import Reference
from .sensors import SensorConfig, initial_sensor_state, sensor_function


@dataclass
class SimConfig:
    """How to simulate: duration ``t_end``, RK4 step ``dt``, controller period ``Ts`` (a multiple of ``dt``;
    default ``dt``), sensor chain, torque saturation, initial state (default: the reference at t = 0),
    the computation ``delay`` in controller periods (0: the torque computed from the measurement at t_k
    is applied on [t_k, t_k+1); 1: the rig's one-sample delay, it is applied on [t_k+1, t_k+2))
    and the progress bar (False, True, or None = only on a terminal)."""

    t_end: float
    dt: float = 1e-4
    Ts: float | None = None
    sensors: SensorConfig = field(default_factory=SensorConfig)
    saturate: bool = True
    q0: np.ndarray | None = None
    dq0: np.ndarray | None = None
    progress: bool | None = False  # a bar on stderr; None = only when stderr is a terminal
    delay: int = 0  # controller periods between a measurement and the torque computed from it

    def state_size(self, n: int) -> int:
        """Size of the loop's discrete state besides the plant's: the sensor filters, then the delayed
        commands (newest first)."""
        return self.sensors.state_size(n) + self.delay * n

    def steps(self) -> tuple[int, int]:
        Ts = self.Ts or self.dt
        if not (self.dt > 0 and Ts > 0 and self.t_end > 0):
            raise DesignError("simulation: dt, Ts and t_end must be > 0")
        if not (isinstance(self.delay, (int, np.integer)) and not isinstance(self.delay, bool)
                and 0 <= self.delay <= 100):
            raise DesignError(f"simulation: delay must be a whole number of controller periods in 0..100, "
                              f"got {self.delay!r}")
        m = Ts / self.dt
        if abs(m - round(m)) > 1e-9 or round(m) < 1:
            raise DesignError(f"simulation: Ts ({Ts:g}) must be a whole multiple of dt ({self.dt:g})")
        N = int(round(self.t_end / Ts))
        if N < 1:
            raise DesignError("simulation: t_end shorter than one controller period")
        if N > 20_000_000:
            raise DesignError(f"simulation: {N} controller periods is too many (limit 2e7)")
        return int(round(m)), N


@dataclass
class SimResult:
    """A run, sampled at the controller period: true and measured state, commanded and applied torque,
    the reference; ``e = q_d - q``, ``de = dq_d - dq``; ``status`` the C API's codes (``sil-api``).
    ``tau_cmd[k]`` is the command applied on [t_k, t_k+1) before saturation (with a delay d, the one
    computed from the measurement at t_{k-d}); ``tau[k]`` the torque applied (saturated)."""

    t: np.ndarray  # controller sample times, (N,)
    q: np.ndarray  # true state at the sample times, (N, n)
    dq: np.ndarray
    q_meas: np.ndarray
    dq_meas: np.ndarray
    tau_cmd: np.ndarray  # controller output applied in the period (computed ``delay`` periods earlier)
    tau: np.ndarray  # applied (saturated)
    q_d: np.ndarray
    dq_d: np.ndarray
    ddq_d: np.ndarray
    status: np.ndarray | None
    mode: str
    wall_time: float
    plant: Robot | None = None  # the simulated robot (joint names, units and limits for plots)

    def __repr__(self) -> str:
        name = self.plant.name if self.plant is not None else "?"
        return (f"SimResult({name!r}, mode={self.mode!r}, samples={self.t.size}, t_end={float(self.t[-1]):g}, "
                f"max_abs_e={float(np.max(np.abs(self.e))):.3g})")

    @property
    def e(self) -> np.ndarray:
        return self.q_d - self.q

    @property
    def de(self) -> np.ndarray:
        return self.dq_d - self.dq


def scaled_robot(robot: Robot, mass_scale: float = 1.0, name_suffix: str = "_plant") -> Robot:
    """Plant/model mismatch: every link's mass and inertia scaled by ``mass_scale``."""
    if not mass_scale > 0:
        raise DesignError("--mismatch: mass scale must be > 0")
    s: RobotSpec = robot.spec
    joints = tuple(dataclasses.replace(j, mass=j.mass * mass_scale,
                                       inertia=tuple(tuple(x * mass_scale for x in row) for row in j.inertia))
                   for j in s.joints)
    return Robot(dataclasses.replace(s, joints=joints, name=s.name + name_suffix))


def _rk4_function(plant: Robot, dt: float) -> ca.Function:
    d = plant.dynamics
    n = plant.n
    x = ca.SX.sym("x", 2 * n)
    u = ca.SX.sym("u", n)
    fd = ca.Function("fd", [d.q, d.dq, d.u], [d.ddq_fd])

    def rhs(z):
        return ca.vertcat(z[n:], fd(z[:n], z[n:], u))

    k1 = rhs(x)
    k2 = rhs(x + dt / 2 * k1)
    k3 = rhs(x + dt / 2 * k2)
    k4 = rhs(x + dt * k3)
    return ca.Function("rk4", [x, u], [x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)], {"cse": True})


def _limits(plant: Robot, saturate: bool):
    if not saturate:
        return None
    lims = [j.limits.torque for j in plant.spec.joints]
    if any(lim is None for lim in lims):
        return None
    return np.array([lim[0] for lim in lims]), np.array([lim[1] for lim in lims])


def closed_loop_parts(plant: Robot, cfg: SimConfig):
    """(sense, advance, limits): the sensor Function and the plant over one controller period."""
    m, _ = cfg.steps()
    n = plant.n
    Ts = (cfg.Ts or cfg.dt)
    sense = sensor_function(cfg.sensors, n, Ts, [j.type == "revolute" for j in plant.spec.joints])
    rk4 = _rk4_function(plant, cfg.dt)
    x = ca.SX.sym("x", 2 * n)
    u = ca.SX.sym("u", n)
    if m <= 8:
        z = x
        for _ in range(m):
            z = rk4(z, u)
        advance = ca.Function("advance", [x, u], [z])
    else:
        xm = ca.MX.sym("x", 2 * n)
        um = ca.MX.sym("u", n)
        advance = ca.Function("advance", [xm, um], [rk4.mapaccum(m)(xm, ca.repmat(um, 1, m))[:, -1]])
    return sense, advance, _limits(plant, cfg.saturate)


def loop_period(sense, law, lims, cfg: SimConfig, n: int, x, s, r):
    """One period's discrete part, symbolically: (q_meas, dq_meas, tau_cmd, tau, s_next).

    ``s`` is the sensor state followed by the ``cfg.delay`` commands computed in the last periods,
    newest first; ``tau_cmd`` is the command applied this period (the oldest of them, or the one just
    computed without delay) and ``tau`` the same saturated.  Shared by :func:`simulate` and the compiled
    loop (:mod:`.compiled`), so both run the same loop.
    """
    ns = cfg.sensors.state_size(n)
    qm, dqm, s_next = sense(x[:n], x[n:], s[:ns])
    u_new = law(qm, dqm, r[:n], r[n : 2 * n], r[2 * n :])
    d = cfg.delay
    if d:
        hist = s[ns:]
        tau_cmd = hist[(d - 1) * n :]
        s_next = ca.vertcat(s_next, u_new, *([hist[: (d - 1) * n]] if d > 1 else []))
    else:
        tau_cmd = u_new
    tau = ca.fmin(ca.fmax(tau_cmd, ca.DM(lims[0])), ca.DM(lims[1])) if lims is not None else tau_cmd
    return qm, dqm, tau_cmd, tau, s_next


def initial_loop_state(plant: Robot, cfg: SimConfig, q0, dq0, r0, command=None) -> np.ndarray:
    """The loop's discrete state at t_0: the sensor filters settled at (q0, dq0) (:func:`initial_sensor_state`)
    and, with a delay, the command computed from the measurement at t_0 in every slot.

    ``command(q_meas, dq_meas, q_d, dq_d, ddq_d) -> tau`` evaluates the controller (needed only with a
    delay); ``r0`` is the reference (q_d, dq_d, ddq_d) at t_0, one vector of 3n values.
    """
    n = plant.n
    s0 = np.asarray(initial_sensor_state(cfg.sensors, q0, dq0), dtype=float)
    if not cfg.delay:
        return s0
    if command is None:
        raise DesignError("simulation: with a delay the initial state needs the controller (command=)")
    Ts = cfg.Ts or cfg.dt
    sense = sensor_function(cfg.sensors, n, Ts, [j.type == "revolute" for j in plant.spec.joints])
    qm, dqm, _ = (np.array(v, dtype=float).reshape(-1) for v in sense(np.asarray(q0, float), np.asarray(dq0, float), s0))
    r0 = np.asarray(r0, dtype=float).reshape(-1)
    u0 = np.asarray(command(qm, dqm, r0[:n], r0[n : 2 * n], r0[2 * n :]), dtype=float).reshape(-1)
    return np.concatenate([s0, np.tile(u0, cfg.delay)])


def _casadi_command(law):
    def call(*args):
        return np.array(law(*args), dtype=float)
    return call


def _fused_step(plant: Robot, law: ca.Function, cfg: SimConfig, expand: bool) -> tuple[ca.Function, int]:
    n = plant.n
    sense, advance, lims = closed_loop_parts(plant, cfg)
    ns = cfg.state_size(n)
    xs = ca.MX.sym("xs", 2 * n + ns)
    r = ca.MX.sym("r", 3 * n)
    x, s = xs[: 2 * n], xs[2 * n :]
    qm, dqm, tau_cmd, tau, s_next = loop_period(sense, law, lims, cfg, n, x, s, r)
    x_next = advance(x, tau)
    out = ca.vertcat(x, qm, dqm, tau_cmd, tau)
    F = ca.Function("step", [xs, r], [ca.vertcat(x_next, s_next), out])
    if expand:
        F = F.expand()
    return F, ns


def _initial(ref: Reference, cfg: SimConfig):
    q0 = ref.q_d[0] if cfg.q0 is None else np.asarray(cfg.q0, float)
    dq0 = ref.dq_d[0] if cfg.dq0 is None else np.asarray(cfg.dq0, float)
    return q0, dq0


def _reference_on_grid(ref: Reference, cfg: SimConfig, N: int) -> np.ndarray:
    Ts = cfg.Ts or cfg.dt
    t = np.arange(N) * Ts
    if ref.t.size != N or np.max(np.abs(ref.t - t)) > 1e-12:
        raise DesignError("simulation: the reference must be sampled at the controller period (use reference_grid)")
    return np.vstack([ref.q_d.T, ref.dq_d.T, ref.ddq_d.T])


def reference_grid(cfg: SimConfig) -> np.ndarray:
    _, N = cfg.steps()
    return np.arange(N) * (cfg.Ts or cfg.dt)


def simulate(plant: Robot, law, ref: Reference, cfg: SimConfig, mode: str = "python", clib=None,
             c_name: str | None = None) -> SimResult:
    """Simulate ``plant`` under ``law`` tracking ``ref`` (see the module docstring for ``mode``).

    ``law`` is the controller's CasADi Function for ``python``; for ``sil`` a
    ``casadi.external`` Function of the compiled package; for ``sil-api`` it is
    ignored and ``clib`` (a :class:`~rfl_codegen.codegen.build.CLibrary`) with
    ``c_name`` (the function's name in the package) is called.
    """
    m, N = cfg.steps()
    n = plant.n
    R = _reference_on_grid(ref, cfg, N)
    q0, dq0 = _initial(ref, cfg)
    if mode == "sil-api":
        if clib is None or c_name is None:
            raise DesignError("sil-api needs a compiled package")

        def command(*args):
            return clib.call(c_name, *args)[1][0].astype(float)
    else:
        command = _casadi_command(law)
    s0 = initial_loop_state(plant, cfg, q0, dq0, R[:, 0], command if cfg.delay else None)
    # inside an ambient bar (reproduce) report there; else a bar of its own when asked (None: on a terminal)
    own = cfg.progress is True or (cfg.progress is None and not progress.has_ambient())
    bar = progress.bar(N, f"simulate {plant.name} ({mode})", "period", cfg.progress if own else False)
    t0 = time.perf_counter()
    if mode in ("python", "sil"):
        F, ns = _fused_step(plant, law, cfg, expand=(mode == "python"))
        # building a mapaccum costs time linear in its length: evaluate in chunks of 1000 periods
        chunk = min(N, 1000)
        Fc = F.mapaccum(chunk)
        xs = np.concatenate([q0, dq0, s0])
        outs = []
        done = 0
        while done < N:
            L = min(chunk, N - done)
            FL = Fc if L == chunk else F.mapaccum(L)
            X, O = FL(xs, R[:, done : done + L])
            X, O = np.array(X), np.array(O)
            outs.append(O)
            xs = X[:, -1]
            done += L
            bar.update(L)
            progress.advance(L / N)
        O = np.hstack(outs)
        status = None
    elif mode == "sil-api":
        sense, advance, lims = closed_loop_parts(plant, cfg)
        x = np.concatenate([q0, dq0])
        s = np.array(s0)
        O = np.empty((6 * n, N))
        status = np.empty(N, dtype=int)
        report_every = max(1, N // 200)
        ns_s, d = cfg.sensors.state_size(n), cfg.delay
        for k in range(N):
            qm, dqm, s_next = (np.array(v).reshape(-1) for v in sense(x[:n], x[n:], s[:ns_s]))
            st, (u_new,) = clib.call(c_name, qm, dqm, R[:n, k], R[n : 2 * n, k], R[2 * n :, k])
            u_new = u_new.astype(float)
            if d:  # the same shift register as loop_period
                hist = s[ns_s:]
                tau_cmd = hist[(d - 1) * n :].copy()
                s_next = np.concatenate([s_next, u_new, hist[: (d - 1) * n]])
            else:
                tau_cmd = u_new
            tau = np.minimum(np.maximum(tau_cmd, lims[0]), lims[1]) if lims is not None else tau_cmd
            O[:, k] = np.concatenate([x, qm, dqm, tau_cmd, tau])
            status[k] = st
            x = np.array(advance(x, tau)).reshape(-1)
            s = s_next
            if (k + 1) % report_every == 0 or k + 1 == N:
                step = (k + 1) - int(bar.n)
                bar.update(step)
                progress.advance(step / N)
    else:
        raise DesignError(f"simulation: unknown mode {mode!r} (python, sil, sil-api)")
    wall = time.perf_counter() - t0
    bar.close()
    O = O.T
    return SimResult(
        t=ref.t, q=O[:, :n], dq=O[:, n : 2 * n], q_meas=O[:, 2 * n : 3 * n], dq_meas=O[:, 3 * n : 4 * n],
        tau_cmd=O[:, 4 * n : 5 * n], tau=O[:, 5 * n : 6 * n], q_d=ref.q_d, dq_d=ref.dq_d, ddq_d=ref.ddq_d,
        status=status, mode=mode, wall_time=wall, plant=plant,
    )


def external_law(pkg_dir, build_dir, name: str) -> ca.Function:
    """The compiled CasADi function ``name`` of a generated (double) package, as a casadi.external."""
    from ..codegen.build import compile_casadi_external, load_manifest

    man = load_manifest(pkg_dir)
    if man["options"]["precision"] != "double":
        raise DesignError("sil mode loads the package with casadi.external, which is double only: use sil-api for float")
    so = compile_casadi_external(pkg_dir, build_dir)
    return ca.external(f"{man['robot']['prefix']}_cg_{name}", str(so))


__all__ = ["SimConfig", "SimResult", "closed_loop_parts", "external_law", "initial_loop_state", "loop_period",
           "reference_grid", "scaled_robot", "simulate"]

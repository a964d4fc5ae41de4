"""The whole closed loop as compiled C: many controller periods in one call, plant parameters at run time.

One controller period is what :func:`~rfl_codegen.sim.simulate.simulate` does in mode ``python``: the
sensor chain on the true state, the controller on the readings, the computation delay (``SimConfig.delay``:
the delayed commands ride in the loop's state ``s`` after the filters', see
:func:`~rfl_codegen.sim.simulate.loop_period`; start it with
:func:`~rfl_codegen.sim.simulate.initial_loop_state`), saturation at the plant's torque limits,
then ``Ts/dt`` RK4 steps of the plant's forward dynamics with the torque held.  Here the period and the
RK4 step are CasADi Functions emitted as C by CasADi's code generator, and a small C driver
(``templates/c/closed_loop.c.jinja2``) loops over the periods, records the run (optional) and measures
it (max |e_j|, sum of e_j^2, max |tau_j|, saturated periods), so Python is called once per run.

The plant is parametric, with the meaning of :mod:`rfl_codegen.model.uncertain`: link i's mass, first
and second moments scaled by ``s[i]``, a point mass ``m_p`` at the tip, and an extra viscous friction
``c[i]`` (N m s/rad) added to joint i's; the parameter vector is ``p = (s, m_p, c)`` (2n + 1 values),
an input of the compiled code, so one build serves a whole campaign.  ``plant_robot`` builds the same
plant as an ordinary :class:`~rfl_codegen.model.robot.Robot` for the Python reference loop.
"""

from __future__ import annotations

import ctypes
import dataclasses
import hashlib
import os
import platform
import tempfile
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from ..codegen.build import require, run
from ..codegen.templates import template_env
from ..errors import DesignError
from ..model.robot import Robot
from ..model.uncertain import UncertainDynamics, payload_robot
from .sensors import sensor_function
from .simulate import SimConfig, _limits, loop_period

CL_NAME = "rfl_cl"
# -march=native: each machine (a cluster's worker too) compiles its own copy; no -ffast-math and no
# contraction, so the arithmetic is IEEE double as written, the same on every machine
CFLAGS = ["-std=c99", "-O3", "-march=native", "-fPIC", "-shared", "-ffp-contract=off"]


def nominal_params(n: int) -> np.ndarray:
    """p = (s, m_p, c) of the nominal plant: s = 1, no payload, no extra friction."""
    return np.concatenate([np.ones(n), [0.0], np.zeros(n)])


def pack_params(n: int, s=1.0, m_p: float = 0.0, viscous=0.0) -> np.ndarray:
    s = np.broadcast_to(np.asarray(s, dtype=float), (n,))
    c = np.broadcast_to(np.asarray(viscous, dtype=float), (n,))
    return np.concatenate([s, [float(m_p)], c])


def plant_robot(robot: Robot, p) -> Robot:
    """The plant of parameters ``p = (s, m_p, c)`` as a Robot (the Python reference's plant)."""
    n = robot.n
    p = np.asarray(p, dtype=float)
    s, m_p, c = p[:n], float(p[n]), p[n + 1 :]
    if np.all(s == 1.0) and m_p == 0.0 and np.all(c == 0.0):
        return robot
    r = payload_robot(robot, s, m_p)
    joints = tuple(dataclasses.replace(j, viscous=j.viscous + float(c[i])) for i, j in enumerate(r.spec.joints))
    return Robot(dataclasses.replace(r.spec, joints=joints))


def parametric_rk4(robot: Robot, dt: float) -> ca.Function:
    """rk4(x, u, p) -> x_next: one RK4 step of the parametric plant (the structure of simulate's RK4)."""
    n = robot.n
    ud = UncertainDynamics(robot)
    d = robot.dynamics
    c = ca.SX.sym("c", n)
    ddq = ud.forward(d.q, d.dq, d.u - c * d.dq)
    p = ca.vertcat(ud.s, ud.m_p, c)
    fd = ca.Function("fd", [d.q, d.dq, d.u, p], [ddq])
    x = ca.SX.sym("x", 2 * n)
    u = ca.SX.sym("u", n)
    pp = ca.SX.sym("p", 2 * n + 1)

    def rhs(z):
        return ca.vertcat(z[n:], fd(z[:n], z[n:], u, pp))

    k1 = rhs(x)
    k2 = rhs(x + dt / 2 * k1)
    k3 = rhs(x + dt / 2 * k2)
    k4 = rhs(x + dt * k3)
    return ca.Function(f"{CL_NAME}_rk4", [x, u, pp], [x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)], {"cse": True})


def period_function(robot: Robot, law: ca.Function, cfg: SimConfig) -> ca.Function:
    """period(x, s, r) -> (q_meas, dq_meas, tau_cmd, tau, s_next): sensors, controller, delay, saturation
    (``s``: the sensor state, then the delayed commands)."""
    n = robot.n
    Ts = cfg.Ts or cfg.dt
    sense = sensor_function(cfg.sensors, n, Ts, [j.type == "revolute" for j in robot.spec.joints])
    ns = cfg.state_size(n)
    x = ca.SX.sym("x", 2 * n)
    s = ca.SX.sym("s", ns)
    r = ca.SX.sym("r", 3 * n)
    if isinstance(law, ca.Function) and law.is_a("MXFunction"):
        law = law.expand()
    qm, dqm, tau_cmd, tau, s_next = loop_period(sense, law, _limits(robot, cfg.saturate), cfg, n, x, s, r)
    return ca.Function(f"{CL_NAME}_period", [x, s, r], [qm, dqm, tau_cmd, tau, s_next], {"cse": True})


@dataclass(frozen=True)
class LoopSource:
    """The closed loop's C source and its shape: picklable, compiled where it runs (a worker)."""

    code: str
    n: int
    ns: int
    m: int
    robot: str

    @property
    def digest(self) -> str:
        return hashlib.sha256((self.code + " ".join(CFLAGS) + platform.node()).encode()).hexdigest()[:16]


def loop_source(robot: Robot, law: ca.Function, cfg: SimConfig) -> LoopSource:
    """Emit the closed loop of ``robot`` under ``law`` as one C file (CasADi code + the driver)."""
    m, _ = cfg.steps()
    n = robot.n
    ns = cfg.state_size(n)
    period = period_function(robot, law, cfg)
    rk4 = parametric_rk4(robot, cfg.dt)
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{CL_NAME}_casadi.c", {"with_header": False})
        cg.add(period)
        cg.add(rk4)
        cg.generate(tmp + os.sep)
        casadi_code = Path(tmp, f"{CL_NAME}_casadi.c").read_text()
    sizes = {k: max(getattr(period, k)(), getattr(rk4, k)()) for k in ("sz_arg", "sz_res", "sz_iw", "sz_w")}
    driver = template_env().get_template("c/closed_loop.c.jinja2").render(
        robot=robot.name, n=n, ns=ns, np=2 * n + 1, m=m, dt=repr(cfg.dt), cl_name=CL_NAME, **sizes)
    return LoopSource(code=casadi_code + "\n" + driver, n=n, ns=ns, m=m, robot=robot.name)


def _cache_dir() -> Path:
    d = Path(os.environ.get("RFL_CL_CACHE") or Path(tempfile.gettempdir()) / f"rfl_closed_loop_{os.getuid()}")
    d.mkdir(parents=True, exist_ok=True)
    return d


def build(src: LoopSource, build_dir: str | Path | None = None) -> Path:
    """Compile ``src`` to a shared library (cached by the source's hash; written atomically)."""
    d = Path(build_dir) if build_dir is not None else _cache_dir()
    d.mkdir(parents=True, exist_ok=True)
    so = d / f"lib{CL_NAME}_{src.digest}.so"
    if so.exists():
        return so
    c = d / f"{CL_NAME}_{src.digest}.c"
    tmp_c = c.with_suffix(f".{os.getpid()}.tmp.c")
    tmp_so = so.with_suffix(f".{os.getpid()}.tmp.so")
    tmp_c.write_text(src.code)
    try:
        run([require("gcc"), *CFLAGS, str(tmp_c), "-o", str(tmp_so), "-lm"])
        os.replace(tmp_so, so)
        os.replace(tmp_c, c)
    finally:
        for f in (tmp_c, tmp_so):
            f.unlink(missing_ok=True)
    return so


_DP = ctypes.POINTER(ctypes.c_double)


def _ptr(a: np.ndarray | None):
    return None if a is None else a.ctypes.data_as(_DP)


@dataclass
class LoopRun:
    """One compiled run: ``steps`` periods done (fewer than asked if the state left the finite numbers),
    the final state and sensor state, the metrics and (if asked) the record (N, 6n):
    x, q_meas, dq_meas, tau_cmd, tau."""

    steps: int
    x: np.ndarray
    s: np.ndarray
    max_abs_e: np.ndarray
    sum_e2: np.ndarray
    peak_tau: np.ndarray
    saturated: int
    out: np.ndarray | None

    @property
    def finite(self) -> bool:
        return bool(np.all(np.isfinite(self.x)))


class CompiledLoop:
    """A compiled closed loop loaded through ctypes (the GIL is released during a run)."""

    _loaded: dict[str, CompiledLoop] = {}

    def __init__(self, src: LoopSource, build_dir: str | Path | None = None):
        self.src = src
        self.so = build(src, build_dir)
        self.lib = ctypes.CDLL(str(self.so))
        fn = getattr(self.lib, f"{CL_NAME}_run")
        fn.argtypes = [_DP, _DP, _DP, _DP, ctypes.c_long, ctypes.c_long, _DP, _DP]
        fn.restype = ctypes.c_long
        self._fn = fn

    @classmethod
    def cached(cls, src: LoopSource) -> CompiledLoop:
        """One loaded library per source per process (workers call this)."""
        key = src.digest
        if key not in cls._loaded:
            cls._loaded[key] = cls(src)
        return cls._loaded[key]

    def run(self, R: np.ndarray, p, x0, s0, record: bool = False, k_window: int = 0) -> LoopRun:
        """Run the periods of ``R`` ((3n, N): q_d, dq_d, ddq_d per period) from state ``x0`` and sensor
        state ``s0`` with plant parameters ``p``; e^2 is summed over periods ``k >= k_window``."""
        n, ns = self.src.n, self.src.ns
        R = np.asfortranarray(np.asarray(R, dtype=np.float64))
        if R.ndim != 2 or R.shape[0] != 3 * n:
            raise DesignError(f"compiled loop: the reference must be (3n, N) = ({3 * n}, N), got {R.shape}")
        N = R.shape[1]
        x = np.array(x0, dtype=np.float64).reshape(-1).copy()
        s = np.array(s0, dtype=np.float64).reshape(-1).copy()
        p = np.ascontiguousarray(np.asarray(p, dtype=np.float64).reshape(-1))
        if x.size != 2 * n or s.size != ns or p.size != 2 * n + 1:
            raise DesignError(f"compiled loop: x0 needs {2 * n}, s0 {ns}, p {2 * n + 1} values")
        s_buf = np.zeros(max(ns, 1))
        s_buf[:ns] = s
        met = np.zeros(3 * n + 1)
        out = np.zeros((N, 6 * n)) if record else None
        steps = int(self._fn(_ptr(x), _ptr(s_buf), _ptr(R), _ptr(p), N, int(k_window), _ptr(out), _ptr(met)))
        return LoopRun(steps=steps, x=x, s=s_buf[:ns].copy(), max_abs_e=met[:n].copy(), sum_e2=met[n : 2 * n].copy(),
                       peak_tau=met[2 * n : 3 * n].copy(), saturated=int(met[3 * n]), out=out)


def compile_loop(robot: Robot, law: ca.Function, cfg: SimConfig, build_dir: str | Path | None = None) -> CompiledLoop:
    """Emit and compile the closed loop of ``robot`` (the nominal model; the plant's parameters are run-time
    inputs) under ``law`` with the sensors, saturation, ``dt`` and ``Ts`` of ``cfg``."""
    return CompiledLoop(loop_source(robot, law, cfg), build_dir)


__all__ = ["CompiledLoop", "LoopRun", "LoopSource", "build", "compile_loop", "loop_source", "nominal_params",
           "pack_params", "parametric_rk4", "period_function", "plant_robot"]

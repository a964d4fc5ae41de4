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
``c[i]`` (N m s/rad) added to joint i's; the parameter vector is ``p = (s, m_p, c)`` (2n + 1 values).
``plant_robot`` builds that plant as an ordinary :class:`~rfl_codegen.model.robot.Robot` for the Python
reference loop, and the compiled plant takes the same plant's constants as its run-time input
(:func:`plant_constants`: per link the mass, centre of mass, inertia and gyroscopic coefficients the
reference's RNEA folds in as numbers, and each joint's viscous friction), computed once per run from p,
so one build serves a whole campaign and no step recomputes what is constant over the run.  Its forward
dynamics is the reference's (M from the RNEA's derivative in ddq, the L D L' solve) except that C dq + G
is one RNEA pass instead of two; the results equal the reference's to rounding
(``tests/test_compiled_loop.py``).
"""

from __future__ import annotations

import ctypes
import dataclasses
import hashlib
import os
import platform
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from ..codegen.build import require, run
from ..codegen.templates import template_env
from ..errors import DesignError
from ..model.dynamics import (
    _U,
    _const,
    _gyro_coefficients,
    _origin,
    _products,
    _rot_T,
    backward_pass,
    cholesky_solve,
    joint_frames,
    joint_motion,
)
from ..model.robot import Robot
from ..model.spec import RobotSpec
from ..model.uncertain import payload_robot
from .sensors import sensor_function
from .simulate import SimConfig, _limits, loop_period

CL_NAME = "rfl_cl"
# -march=native: each machine (a cluster's worker too) compiles its own copy; no -ffast-math and no
# contraction, so the arithmetic is IEEE double as written, the same on every machine.  Neither of the
# last two changes a result: -fno-semantic-interposition lets the driver call (and inline) the CasADi
# functions directly instead of through the PLT, and the pre-register-allocation scheduler under register
# pressure interleaves the long straight-line code (together 0.607 -> 0.534 us a step on exo4 here)
CFLAGS = ["-std=c99", "-O3", "-march=native", "-fPIC", "-shared", "-ffp-contract=off", "-fno-semantic-interposition",
          "-fschedule-insns", "-fsched-pressure"]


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


# ------------------------------------------------------------------ the plant, its constants a run-time input

# per link: mass, centre of mass (3), inertia about it (3 x 3), gyroscopic coefficients C[k, a, b] (27),
# in the motion frame J_i of rnea; then the viscous friction of each joint
_PER_LINK = 1 + 3 + 9 + 27


def plant_constants_full(plant: Robot) -> np.ndarray:
    """Every constant of ``plant``'s dynamics that the parameters p = (s, m_p, c) move, as
    :func:`~rfl_codegen.model.dynamics.rnea` uses it: per link (motion frame J_i) the mass, the centre of
    mass, the inertia about it and the gyroscopic coefficients of w x (I w), then the viscous friction of
    each joint.  Computed from ``plant_robot(robot, p)`` by the reference's own code, so the compiled plant
    multiplies by the very numbers the Python reference folds into its expressions."""
    out = []
    for jf in joint_frames(plant.chain):
        out += [np.array([jf.mass]), np.asarray(jf.com, dtype=float).reshape(3),
                np.asarray(jf.inertia, dtype=float).reshape(9), _gyro_coefficients(jf.inertia).reshape(27)]
    out.append(np.asarray(plant.dynamics.F, dtype=float))
    return np.concatenate(out)


def constants_layout(robot: Robot) -> tuple[int, ...]:
    """The constants (indices into :func:`plant_constants_full`) that some p can make nonzero: those of the
    nominal plant and of probe plants with every parameter nonzero (a scale keeps a link's exact zeros; a
    payload fills the last link's by the parallel-axis theorem), and every joint's viscous friction.
    The others are exact zeros for every p, folded into the emitted code (checked on every run)."""
    n = robot.n
    rng = np.random.default_rng(0)
    probes = [nominal_params(n)] + [pack_params(n, rng.uniform(0.5, 1.5, n), rng.uniform(0.1, 1.0),
                                                rng.uniform(0.01, 0.1, n)) for _ in range(3)]
    mask = np.zeros(_PER_LINK * n + n, dtype=bool)
    for p in probes:
        mask |= plant_constants_full(plant_robot(robot, p)) != 0
    mask[_PER_LINK * n :] = True
    return tuple(int(i) for i in np.flatnonzero(mask))


def plant_constants(robot: Robot, p, layout: tuple[int, ...]) -> np.ndarray:
    """The compiled plant's input for parameters ``p``: the constants of ``plant_robot(robot, p)`` at ``layout``."""
    full = plant_constants_full(plant_robot(robot, p))
    rest = np.ones(full.size, dtype=bool)
    rest[list(layout)] = False
    if np.any(full[rest] != 0):
        raise DesignError(f"compiled loop: the plant of p = {np.asarray(p).tolist()} has a nonzero constant (index "
                          f"{int(np.flatnonzero(rest & (full != 0))[0])}) where the compiled plant holds an exact zero "
                          "(constants_layout found it zero on every probe plant)")
    return full[list(layout)]


def _rnea_k(frames, gravity_vec, links, q, dq, ddq, gravity: bool = True) -> list:
    """:func:`~rfl_codegen.model.dynamics.rnea` with each link's mass, centre of mass, inertia and gyroscopic
    coefficients taken from ``links`` (SX: symbols, or exact zeros) instead of numbers: the same recursion,
    operation for operation, so that evaluated at a plant's constants it computes what the reference's
    expressions of that plant compute.  Returns the joint torques as a list."""
    n = len(frames)
    zero3 = ca.SX.zeros(3, 1)
    w, dw = zero3, zero3
    a = _const(-gravity_vec) if gravity else zero3
    U = None
    F_list, N_list = [], []
    for i, jf in enumerate(frames):
        mass, c, I, C = links[i]
        p = _origin(jf, q[i])
        a_par = a + ca.mtimes(U, p) if (p is not None and U is not None) else a
        a_i, w_i, dw_i = joint_motion(jf, None if dq is None else dq[i], None if ddq is None else ddq[i],
                                      *(_rot_T(jf, q[i], x) for x in (a_par, w, dw)))
        P = _products(w_i)
        U = _U(dw_i, P)
        F_list.append(mass * (a_i + ca.mtimes(U, c)))
        gyro = []
        for k in range(3):
            acc = ca.SX(0)
            for (ia, ib), prod in P.items():
                acc = acc + C[k][ia][ib] * prod
            gyro.append(acc)
        N_list.append(ca.mtimes(I, dw_i) + ca.vertcat(*gyro))
        w, dw, a = w_i, dw_i, a_i
    return backward_pass(frames, q, F_list, N_list, [links[i][1] for i in range(n)])


def plant_fd(robot: Robot, layout: tuple[int, ...]) -> ca.Function:
    """fd(q, dq, u, k) -> ddq: the forward dynamics of the plant of constants ``k`` (at ``layout``), by the
    reference's algorithm (:attr:`~rfl_codegen.model.dynamics.Dynamics.ddq_fd`: M from the RNEA's
    derivative in ddq, friction, the L D L' solve), except that C dq + G is one RNEA pass (the reference's
    ``Cdq`` and ``G`` are two)."""
    n = robot.n
    k = ca.SX.sym("k", len(layout))
    full = [ca.SX(0)] * (_PER_LINK * n + n)
    for j, i in enumerate(layout):
        full[i] = k[j]
    links = []
    for i in range(n):
        b = _PER_LINK * i
        I = ca.SX.zeros(3, 3)
        for r in range(3):
            for c in range(3):
                I[r, c] = full[b + 4 + 3 * r + c]
        C = [[[full[b + 13 + 9 * kk + 3 * ia + ib] for ib in range(3)] for ia in range(3)] for kk in range(3)]
        links.append((full[b], ca.vertcat(*full[b + 1 : b + 4]), I, C))
    frames = joint_frames(robot.chain)
    g = robot.chain.gravity
    d = robot.dynamics
    q, dq, u = d.q, d.dq, d.u
    M = ca.jacobian(ca.vertcat(*_rnea_k(frames, g, links, q, None, d.ddq, gravity=False)), d.ddq)
    Cdq_G = ca.vertcat(*_rnea_k(frames, g, links, q, dq, None, gravity=True))  # one pass (the reference: two)
    friction = []
    for i in range(n):
        t = full[_PER_LINK * n + i] * dq[i]
        if d.Fc[i] != 0:
            t = t + float(d.Fc[i]) * ca.sign(dq[i])
        friction.append(t)
    return ca.Function("fd", [q, dq, u, k], [cholesky_solve(M, u - Cdq_G - ca.vertcat(*friction))])


def parametric_rk4(robot: Robot, dt: float, layout: tuple[int, ...] | None = None) -> ca.Function:
    """rk4(x, u, k) -> x_next: one RK4 step of the plant of constants ``k`` (:func:`plant_constants` at
    ``layout``, default :func:`constants_layout`; the structure of simulate's RK4)."""
    n = robot.n
    layout = constants_layout(robot) if layout is None else layout
    fd = plant_fd(robot, layout)
    x = ca.SX.sym("x", 2 * n)
    u = ca.SX.sym("u", n)
    k = ca.SX.sym("k", len(layout))

    def rhs(z):
        return ca.vertcat(z[n:], fd(z[:n], z[n:], u, k))

    k1 = rhs(x)
    k2 = rhs(x + dt / 2 * k1)
    k3 = rhs(x + dt / 2 * k2)
    k4 = rhs(x + dt * k3)
    return ca.Function(f"{CL_NAME}_rk4", [x, u, k], [x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)], {"cse": True})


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
    spec: RobotSpec | None = None  # the nominal robot: the plant's constants for p are computed from it
    layout: tuple[int, ...] = ()  # which constants the compiled plant takes (constants_layout)
    sincos_pairs: int = 0  # sin/cos pairs of one argument evaluated together (merge_sincos)

    @property
    def digest(self) -> str:
        return hashlib.sha256((self.code + " ".join(CFLAGS) + platform.node()).encode()).hexdigest()[:16]

    def constants(self, p) -> np.ndarray:
        """The compiled plant's input for parameters ``p = (s, m_p, c)`` (:func:`plant_constants`)."""
        key = hashlib.sha256(repr(self.spec).encode()).hexdigest()
        robot = _ROBOTS.get(key)
        if robot is None:
            robot = _ROBOTS[key] = Robot(self.spec)
        return plant_constants(robot, p, self.layout)


_ROBOTS: dict[str, Robot] = {}  # the nominal robot of each LoopSource's spec, built once per process


_SINCOS = re.compile(r"^  (a\d+)=(sin|cos)\((a\d+)\);$")
_ASSIGN = re.compile(r"^  (a\d+)=")


def merge_sincos(code: str) -> tuple[str, int]:
    """Pair CasADi's ``a=sin(x);`` and ``b=cos(x);`` of the same ``x`` (not reassigned in between, in one
    function body) into one call of the inlined ``rfl_sincos`` (``templates/c/closed_loop_sincos.c.jinja2``);
    returns the code and the number of pairs.  Lines of another form stay as they are (libm's)."""
    lines = code.split("\n")
    out = list(lines)
    done: set[int] = set()
    pairs = 0
    for i, line in enumerate(lines):
        m = _SINCOS.match(line)
        if not m or i in done:
            continue
        res, fn, arg = m.groups()
        if res == arg:  # x itself is overwritten: a later sin/cos of that name is of another value
            continue
        other = "cos" if fn == "sin" else "sin"
        for j in range(i + 1, len(lines)):
            mj = _SINCOS.match(lines[j])
            if mj and j not in done and mj.group(2) == other and mj.group(3) == arg:
                tmp = f"rfl_sc{pairs}"
                s_ptr, c_ptr = (f"&{res}", f"&{tmp}") if fn == "sin" else (f"&{tmp}", f"&{res}")
                out[i] = f"  casadi_real {tmp}; rfl_sincos({arg}, {s_ptr}, {c_ptr});"
                out[j] = f"  {mj.group(1)}={tmp};"
                done.update((i, j))
                pairs += 1
                break
            ma = _ASSIGN.match(lines[j])
            if lines[j].startswith("}") or (ma and ma.group(1) == arg):
                break
    return "\n".join(out), pairs


def loop_source(robot: Robot, law: ca.Function, cfg: SimConfig) -> LoopSource:
    """Emit the closed loop of ``robot`` under ``law`` as one C file (CasADi code + the driver)."""
    m, _ = cfg.steps()
    n = robot.n
    ns = cfg.state_size(n)
    period = period_function(robot, law, cfg)
    layout = constants_layout(robot)
    rk4 = parametric_rk4(robot, cfg.dt, layout)
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{CL_NAME}_casadi.c", {"with_header": False})
        cg.add(period)
        cg.add(rk4)
        cg.generate(tmp + os.sep)
        casadi_code = Path(tmp, f"{CL_NAME}_casadi.c").read_text()
    # sin and cos of one angle (each joint's, every RK4 stage and the controller's model) in one inlined
    # kernel instead of a libm call each: the largest single cost of a step (equal to libm's within 1 ulp)
    casadi_code, pairs = merge_sincos(casadi_code)
    sincos = template_env().get_template("c/closed_loop_sincos.c.jinja2").render()
    sizes = {k: max(getattr(period, k)(), getattr(rk4, k)()) for k in ("sz_arg", "sz_res", "sz_iw", "sz_w")}
    driver = template_env().get_template("c/closed_loop.c.jinja2").render(
        robot=robot.name, n=n, ns=ns, nk=len(layout), m=m, dt=repr(cfg.dt), cl_name=CL_NAME, **sizes)
    return LoopSource(code=sincos + casadi_code + "\n" + driver, n=n, ns=ns, m=m, robot=robot.name, spec=robot.spec,
                      layout=layout, sincos_pairs=pairs)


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
        p = np.asarray(p, dtype=np.float64).reshape(-1)
        if x.size != 2 * n or s.size != ns or p.size != 2 * n + 1:
            raise DesignError(f"compiled loop: x0 needs {2 * n}, s0 {ns}, p {2 * n + 1} values")
        k = np.ascontiguousarray(self.src.constants(p))
        s_buf = np.zeros(max(ns, 1))
        s_buf[:ns] = s
        met = np.zeros(3 * n + 1)
        out = np.zeros((N, 6 * n)) if record else None
        steps = int(self._fn(_ptr(x), _ptr(s_buf), _ptr(R), _ptr(k), N, int(k_window), _ptr(out), _ptr(met)))
        return LoopRun(steps=steps, x=x, s=s_buf[:ns].copy(), max_abs_e=met[:n].copy(), sum_e2=met[n : 2 * n].copy(),
                       peak_tau=met[2 * n : 3 * n].copy(), saturated=int(met[3 * n]), out=out)


def compile_loop(robot: Robot, law: ca.Function, cfg: SimConfig, build_dir: str | Path | None = None) -> CompiledLoop:
    """Emit and compile the closed loop of ``robot`` (the nominal model; the plant's parameters are run-time
    inputs) under ``law`` with the sensors, saturation, ``dt`` and ``Ts`` of ``cfg``."""
    return CompiledLoop(loop_source(robot, law, cfg), build_dir)


__all__ = ["CompiledLoop", "LoopRun", "LoopSource", "build", "compile_loop", "constants_layout", "loop_source",
           "merge_sincos", "nominal_params", "pack_params", "parametric_rk4", "period_function", "plant_constants",
           "plant_constants_full", "plant_fd", "plant_robot"]

"""Base inertial parameters: the same dynamics from fewer, regrouped inertial parameters.

The rigid-body torque is linear in each link's ten standard inertial parameters
(Khalil and Kleinfinger 1986; Gautier and Khalil 1990; Khalil and Dombre,
*Modeling, Identification and Control of Robots*, ch. 9 and 12): the mass m,
the first moment h = m c and the inertia J about the origin, all in the
link's motion frame J_i (:func:`~rfl_codegen.model.dynamics.joint_frames`).
Some of them can be moved into the parent link without changing tau, and
some do not act at all.  :func:`regroup` produces a :class:`BaseModel` whose
numeric parameters carry exact zeros in their place, so that the symbolic
:func:`rnea_base` (CasADi SX, which folds multiplications by 0 and 1) is
cheaper, while tau stays the original model's to rounding.

The two moves, from the tip to the base, each exact for any geometry:

* revolute joint j about a coordinate axis u of J_j: a body made of a mass m_j
  at the origin of J_j, the first moment (h_j . u) u along the axis and the
  inertia a (I - u u') about the origin moves with link j-1 (its kinetic and
  potential energy do not depend on q_j, because u is the rotation axis and
  (I - u u') u = 0).  With u = z and a = YY_j this is Khalil's regrouping:
  XXR_j = XX_j - YY_j, YY_j = MZ_j = M_j = 0 and the removed part added to link
  j-1 through the constant placement (R_F, p_F) of J_j in J_{j-1} (the DH
  offsets).  About any other axis only the mass moves.
* prismatic joint j: the whole inertia J_j moves (link j does not turn
  relative to link j-1, and a body with no mass and no first moment has the
  same inertia about every point).

What reaches the fixed base is dropped.  Then the parameters that do not act
on tau (e.g. link 1's XX, XY, XZ, YZ, and its MX, MY when gravity is along
the first axis) are found from the regressor dtau/dtheta at seeded states
(a column that is zero to rounding) and set to zero.  The result is checked
against the original parameters at seeded states (relative 1e-11, else the
standard parameters are used).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .chain import Chain
from .dynamics import (
    _U,
    _const,
    _gyro_coefficients,
    _JointFrame,
    _origin,
    _products,
    _rot,
    _rot_T,
    joint_frames,
    joint_motion,
    rnea,
)

#: parameter order of one link in the regressor (J symmetric: one entry per pair)
NAMES = ("m", "mx", "my", "mz", "xx", "xy", "xz", "yy", "yz", "zz")
_J_INDEX = {"xx": (0, 0), "xy": (0, 1), "xz": (0, 2), "yy": (1, 1), "yz": (1, 2), "zz": (2, 2)}
#: a parameter whose regressor column is below this (relative to the largest column) does not act
ZERO_COLUMN_RTOL = 1e-11
#: the regrouped model must give the original tau to this (relative to the largest |tau|)
CHECK_RTOL = 1e-11
#: values this small relative to the largest of their kind (mass, first moment, inertia) are zero
SNAP_RTOL = 1e-13


@dataclass(frozen=True)
class LinkParams:
    """Linear inertial parameters of one link, in its motion frame J_i."""

    mass: float
    h: np.ndarray  # first moment m c (3)
    J: np.ndarray  # inertia about the origin of J_i (3 x 3, symmetric)

    def __add__(self, other: LinkParams) -> LinkParams:
        return LinkParams(self.mass + other.mass, self.h + other.h, self.J + other.J)

    def __sub__(self, other: LinkParams) -> LinkParams:
        return LinkParams(self.mass - other.mass, self.h - other.h, self.J - other.J)

    def vector(self) -> np.ndarray:
        """The ten parameters in the order of :data:`NAMES`."""
        return np.array([self.mass, *self.h] + [self.J[_J_INDEX[k]] for k in NAMES[4:]])

    @classmethod
    def from_vector(cls, v) -> LinkParams:
        v = np.asarray(v, dtype=float)
        J = np.zeros((3, 3))
        for k, x in zip(NAMES[4:], v[4:]):
            a, b = _J_INDEX[k]
            J[a, b] = J[b, a] = x
        return cls(float(v[0]), v[1:4].copy(), J)


@dataclass(frozen=True)
class BaseModel:
    """A chain's kinematics (its joint frames) with one :class:`LinkParams` per link."""

    gravity: np.ndarray
    frames: tuple[_JointFrame, ...]
    links: tuple[LinkParams, ...]

    @property
    def n(self) -> int:
        return len(self.frames)

    def count_nonzero(self) -> int:
        """How many of the 10 n parameters are not exactly zero."""
        return int(sum(np.count_nonzero(p.vector()) for p in self.links))

    def function(self) -> ca.Function:
        """tau(q, dq, ddq) of :func:`rnea_base` as a CasADi Function."""
        q, dq, ddq = (ca.SX.sym(s, self.n) for s in ("q", "dq", "ddq"))
        return ca.Function("tau", [q, dq, ddq], [rnea_base(self, q, dq, ddq)])


def _skew(v) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def standard_parameters(chain: Chain) -> BaseModel:
    """The chain's own parameters in linear form: m, h = m c, J = I_c + m (c'c I - c c')."""
    frames = tuple(joint_frames(chain))
    links = []
    for jf in frames:
        c, m = np.asarray(jf.com, float), float(jf.mass)
        links.append(LinkParams(m, m * c, jf.inertia + m * (float(c @ c) * np.eye(3) - np.outer(c, c))))
    return BaseModel(np.asarray(chain.gravity, float), frames, tuple(links))


def transfer(R: np.ndarray, p: np.ndarray, par: LinkParams) -> LinkParams:
    """The parameters of a body given in a frame placed at (R, p) in a parent frame, in the parent frame.

    J' = R J R' - m [p]^2 - ([p][R h] + [R h][p]) (the parallel-axis theorem for linear parameters).
    """
    Rh = R @ par.h
    S, Sh = _skew(p), _skew(Rh)
    J = R @ par.J @ R.T - par.mass * (S @ S) - (S @ Sh + Sh @ S)
    return LinkParams(par.mass, Rh + par.mass * p, 0.5 * (J + J.T))


def _coordinate_axis(axis) -> int | None:
    a = np.asarray(axis, float)
    k = int(np.argmax(np.abs(a)))
    return k if abs(a[k]) == 1.0 and np.count_nonzero(a) == 1 else None


def movable(jf: _JointFrame, par: LinkParams) -> LinkParams:
    """The part of link j's parameters that moves with link j-1 (see the module docstring)."""
    zero3 = np.zeros(3)
    if not jf.revolute:
        return LinkParams(0.0, zero3, par.J.copy())
    k = _coordinate_axis(jf.axis)
    if k is None:
        return LinkParams(par.mass, zero3, np.zeros((3, 3)))
    u = np.zeros(3)
    u[k] = 1.0
    other = (k + 2) % 3  # u = z: YY (Khalil); x: ZZ; y: XX
    return LinkParams(par.mass, par.h[k] * u, par.J[other, other] * (np.eye(3) - np.outer(u, u)))


def _snap(links: list[LinkParams]) -> list[LinkParams]:
    scale = [max(max(abs(p.mass) for p in links), 1e-300), max(max(np.abs(p.h).max() for p in links), 1e-300),
             max(max(np.abs(p.J).max() for p in links), 1e-300)]
    out = []
    for p in links:
        m = 0.0 if abs(p.mass) <= SNAP_RTOL * scale[0] else p.mass
        h = np.where(np.abs(p.h) <= SNAP_RTOL * scale[1], 0.0, p.h)
        J = np.where(np.abs(p.J) <= SNAP_RTOL * scale[2], 0.0, p.J)
        out.append(LinkParams(m, h, J))
    return out


def _states(n: int, k: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.vstack([rng.uniform(-np.pi, np.pi, (1, n, k)), rng.uniform(-2, 2, (2, n, k))])


def regressor(model: BaseModel, states: np.ndarray) -> np.ndarray:
    """dtau/dtheta (theta: :data:`NAMES` per link, base to tip) stacked over states (3, n, k)."""
    n = model.n
    theta = ca.SX.sym("theta", 10 * n)
    q, dq, ddq = (ca.SX.sym(s, n) for s in ("q", "dq", "ddq"))
    links = []
    for i in range(n):
        t = theta[10 * i : 10 * i + 10]
        J = ca.vertcat(ca.horzcat(t[4], t[5], t[6]), ca.horzcat(t[5], t[7], t[8]), ca.horzcat(t[6], t[8], t[9]))
        links.append((t[0], t[1:4], J))
    tau = _rnea(model.gravity, model.frames, links, q, dq, ddq, True)
    f = ca.Function("Y", [q, dq, ddq], [ca.jacobian(tau, theta)])
    k = states.shape[2]
    Y = f.map(k)(states[0], states[1], states[2])
    return np.array(Y)  # (n, 10 n k): one n x 10 n block per state


def _columns(model: BaseModel, states: np.ndarray) -> np.ndarray:
    """Regressor as (rows = n k, columns = 10 n)."""
    Y = regressor(model, states)
    n, k = model.n, states.shape[2]
    return np.vstack([Y[:, 10 * n * s : 10 * n * (s + 1)] for s in range(k)])


def regroup(chain: Chain, seed: int = 0) -> BaseModel:
    """The chain with its inertial parameters regrouped into base parameters (module docstring).

    Parameters
    ----------
    chain : Chain
    seed : int
        Seed of the states at which the regressor and the result are checked.

    Returns
    -------
    BaseModel
        Equal in tau to :func:`standard_parameters` (checked), with more exact zeros.
    """
    std = standard_parameters(chain)
    links = list(std.links)
    for j in range(std.n - 1, -1, -1):
        mv = movable(std.frames[j], links[j])
        links[j] = links[j] - mv
        if j > 0:
            links[j - 1] = links[j - 1] + transfer(std.frames[j].R_F, std.frames[j].p_F, mv)
    links = _snap(links)
    model = BaseModel(std.gravity, std.frames, tuple(links))
    # parameters that do not act: a zero column of the regressor
    states = _states(std.n, 8, seed)
    W = _columns(model, states)
    norms = np.abs(W).max(axis=0)
    dead = norms <= ZERO_COLUMN_RTOL * max(norms.max(), 1e-300)
    vecs = [p.vector() for p in links]
    for col in np.flatnonzero(dead):
        vecs[col // 10][col % 10] = 0.0
    model = BaseModel(std.gravity, std.frames, tuple(LinkParams.from_vector(v) for v in vecs))
    if not _same_tau(std, model, states):
        return std
    return model


def _same_tau(a: BaseModel, b: BaseModel, states: np.ndarray) -> bool:
    k = states.shape[2]
    ta, tb = (np.array(m.function().map(k)(*states)) for m in (a, b))
    return bool(np.max(np.abs(ta - tb)) <= CHECK_RTOL * max(np.max(np.abs(ta)), 1.0))


def _moment(J: np.ndarray, h: np.ndarray, dw: ca.SX, P: dict, a: ca.SX) -> ca.SX:
    """J dw + w x (J w) + h x a for numeric J, h, as linear forms in the atoms w_a w_b, dw, a.

    Each component is sum_j c_j x_j with numeric c_j; atoms whose coefficients are equal up to
    sign share one multiplication (c (x_1 - x_2) instead of c x_1 - c x_2): for a general J
    this is Khalil's customised form, e.g. XY (dw_y - w_x w_z) + YZ (w_y^2 - w_z^2) in the x row.
    """
    atoms = [P[key] for key in sorted(P)] + [dw[k] for k in range(3)] + [a[k] for k in range(3)]
    C = np.zeros((3, len(atoms)))
    G = _gyro_coefficients(J)
    for col, key in enumerate(sorted(P)):
        C[:, col] = G[:, key[0], key[1]]
    C[:, 6:9] = J
    C[:, 9:12] = _skew(h)
    out = []
    for k in range(3):
        groups: dict[float, ca.SX] = {}
        groups_sign: dict[float, float] = {}
        for c, x in zip(C[k], atoms):
            if c == 0.0:
                continue
            key = abs(float(c))
            if key in groups:
                groups[key] = groups[key] + x if (c > 0) == (groups_sign[key] > 0) else groups[key] - x
            else:
                groups[key], groups_sign[key] = x, c
        acc = ca.SX(0)
        for key, sx in groups.items():
            acc = acc + groups_sign[key] * sx
        out.append(acc)
    return ca.vertcat(*out)


def axisymmetric(jf: _JointFrame, par: LinkParams) -> bool:
    """True if link j's parameters do not change under its own joint's rotation: a revolute joint
    about a coordinate axis u, h along u and J = a (I - u u') + b u u' (e.g. the PUMA 560's last
    link after regrouping: ZZ only)."""
    k = _coordinate_axis(jf.axis) if jf.revolute else None
    if k is None:
        return False
    o1, o2 = [x for x in range(3) if x != k]
    off = [par.J[a, b] for a in range(3) for b in range(3) if a != b]
    return par.h[o1] == 0.0 and par.h[o2] == 0.0 and all(v == 0.0 for v in off) and par.J[o1, o1] == par.J[o2, o2]


def _rnea(gravity, frames, links, q, dq, ddq, with_gravity: bool, still: frozenset = frozenset()) -> ca.SX:
    """The RNEA of :func:`~rfl_codegen.model.dynamics.rnea` on linear parameters (m, h, J about the origin):

    f_i = m a_i + U_i h + (children), n_i = J dw_i + w_i x J w_i + h x a_i + (children),
    with U = [dw]x + [w]x^2 from the six products w_a w_b.  Numeric parameters fold their zeros;
    symbolic ones (SX) give the regressor.  Links in ``still`` (the tip, when :func:`axisymmetric`)
    are computed in the frame J_{i-1} F_i before their joint's rotation, where their parameters
    are the same: that rotation, and the sine and cosine of q_i, are not needed.
    """
    n = len(frames)
    zero3 = ca.SX.zeros(3, 1)
    w, dw = zero3, zero3
    a = _const(-np.asarray(gravity, float)) if with_gravity else zero3
    U = None
    F_list, N_list = [], []
    for i, jf in enumerate(frames):
        p = _origin(jf, q[i])
        a_par = a + ca.mtimes(U, p) if (p is not None and U is not None) else a
        if i in still:
            parent = (ca.mtimes(_const(jf.R_F.T), x) for x in (a_par, w, dw))
        else:
            parent = (_rot_T(jf, q[i], x) for x in (a_par, w, dw))
        a_i, w_i, dw_i = joint_motion(jf, None if dq is None else dq[i], None if ddq is None else ddq[i], *parent)
        P = _products(w_i)
        U = _U(dw_i, P)
        m, h, J = links[i]
        if isinstance(h, np.ndarray):
            h = _const(h)
        F = ca.mtimes(U, h)
        if not (isinstance(m, float) and m == 0.0):
            F = F + m * a_i
        F_list.append(F)
        if isinstance(J, np.ndarray):
            N_list.append(_moment(J, links[i][1], dw_i, P, a_i))
        else:
            N_list.append(ca.mtimes(J, dw_i) + ca.cross(w_i, ca.mtimes(J, w_i)) + ca.cross(h, a_i))
        w, dw, a = w_i, dw_i, a_i
    tau = [None] * n
    f_next = n_next = None
    for i in range(n - 1, -1, -1):
        jf = frames[i]
        f, nn = F_list[i], N_list[i]
        if f_next is not None:
            nxt = frames[i + 1]
            if i + 1 in still:
                f_par, n_par = ca.mtimes(_const(nxt.R_F), f_next), ca.mtimes(_const(nxt.R_F), n_next)
            else:
                f_par, n_par = _rot(nxt, q[i + 1], f_next), _rot(nxt, q[i + 1], n_next)
            f = f + f_par
            nn = nn + n_par
            p = _origin(nxt, q[i + 1])
            if p is not None:
                nn = nn + ca.cross(p, f_par)
        tau[i] = ca.dot(_const(jf.axis), nn if jf.revolute else f)
        f_next, n_next = f, nn
    return ca.vertcat(*tau)


def _mul_count(n: int, build) -> int:
    from ..codegen.opcount import count_ops  # codegen imports model, not the other way round at import time

    q, dq, ddq = (ca.SX.sym(s, n) for s in ("q", "dq", "ddq"))
    return count_ops(ca.Function("tau", [q, dq, ddq], [build(q, dq, ddq)], {"cse": True}))["mul"]


_CHOICE: dict[int, tuple[weakref.ref, BaseModel | None]] = {}


def cheapest_model(chain: Chain) -> BaseModel | None:
    """The regrouped model of ``chain`` if its RNEA needs fewer multiplications (CasADi ``cse``) than
    the original one, else ``None`` (the original parameters are cheaper: e.g. exo4, whose links
    have isotropic inertias about their centres of mass).  Cached per chain object."""
    hit = _CHOICE.get(id(chain))
    if hit is not None and hit[0]() is chain:
        return hit[1]
    model = regroup(chain)
    n = chain.n
    cheaper = _mul_count(n, lambda q, dq, ddq: rnea_base(model, q, dq, ddq)) < _mul_count(
        n, lambda q, dq, ddq: rnea(chain, q, dq, ddq))
    out = model if cheaper else None
    key = id(chain)
    _CHOICE[key] = (weakref.ref(chain, lambda _r, key=key: _CHOICE.pop(key, None)), out)
    return out


def rnea_cheapest(chain: Chain, q, dq, ddq) -> ca.SX:
    """Rigid-body inverse dynamics of ``chain`` (as :func:`~rfl_codegen.model.dynamics.rnea`) from
    whichever parameters make it cheaper: the regrouped base parameters or the original ones."""
    model = cheapest_model(chain)
    return rnea(chain, q, dq, ddq) if model is None else rnea_base(model, q, dq, ddq)


def rnea_base(model: BaseModel, q, dq, ddq, gravity: bool = True) -> ca.SX:
    """Rigid-body inverse dynamics (no friction) of a :class:`BaseModel`; ``dq``/``ddq`` may be ``None`` (zero)."""
    links = [(p.mass, p.h, p.J) for p in model.links]
    tip = model.n - 1
    still = frozenset([tip]) if model.n and axisymmetric(model.frames[tip], model.links[tip]) else frozenset()
    return _rnea(model.gravity, model.frames, links, q, dq, ddq, gravity, still)


__all__ = ["CHECK_RTOL", "NAMES", "BaseModel", "LinkParams", "cheapest_model", "movable", "regressor", "regroup",
           "rnea_base", "rnea_cheapest", "standard_parameters", "transfer"]

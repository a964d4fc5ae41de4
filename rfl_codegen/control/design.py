"""The design: one operating point, the gains of every Taylor-PD variant, and where they came from.

A :class:`Design` is the record that flows down to the laws, the emitter and
the simulator; nothing downstream rebuilds it from options.  Build one with
:func:`make_design` (gains from Lambda1, Lambda2, section 3) or
:func:`given_design` (Kp, Kd chosen by the user), or change one by hand and
hand it on.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import DesignError
from ..model.robot import Robot
from .gains import Gains, GainWarning, _as_matrix, check_A, design_gains
from .linearize import linearize
from .registry import CONTROLLERS, REGISTRY, TAYLOR_CONTROLLERS, controller

SOURCES = ("lambdas", "given")


@dataclass
class Design:
    """Everything a controller needs: per-model linearizations and gains at one point.

    Attributes
    ----------
    robot : Robot
    q_l : ndarray
        Operating-point position.
    lambda1, lambda2 : ndarray or None
        Desired closed-loop matrices: the gains' origin when ``source ==
        "lambdas"``, and computed torque's gains (eq. 35).  None in a given
        design without them (then there is no computed torque).
    gains : dict
        Controller name -> :class:`Gains` (its own linear model per controller).
    at_name : str or None
        The spec configuration the point was named by.
    source : str
        ``"lambdas"``: Kp = A Lambda2 - B, Kd = A Lambda1 - D; ``"given"``: Kp, Kd
        as the user chose them.
    request : dict
        The arguments the design was made from (``at``, ``lambda1``, ``lambda2``,
        ``omega``; None = the spec's ``[design]``), recorded in a package's
        manifest so that ``check`` and ``crosscheck`` can rebuild it.
    """

    robot: Robot
    q_l: np.ndarray
    lambda1: np.ndarray | None
    lambda2: np.ndarray | None
    gains: dict[str, Gains]
    at_name: str | None = None
    source: str = "lambdas"
    request: dict = field(default_factory=lambda: {"at": None, "lambda1": None, "lambda2": None, "omega": None})

    def __repr__(self) -> str:
        return (f"Design({self.robot.name!r}, at={self.at_name or self.q_l.tolist()!r}, source={self.source!r}, "
                f"controllers={list(self.controllers)})")

    @property
    def controllers(self) -> tuple[str, ...]:
        """The controllers this design can drive, in registry order."""
        return tuple(c for c in CONTROLLERS
                     if (c in self.gains if REGISTRY[c].taylor else self.lambda1 is not None))

    @property
    def lin(self):
        """The complete (model 6) linearization at the operating point, of any controller's gains."""
        g = self.gains.get("taylor_pd") or next(iter(self.gains.values()))
        return g.lin if g.lin.model == "taylor" else linearize(self.robot, g.lin.point.q_l, g.lin.point.dq_l,
                                                              g.lin.point.ddq_l, model="taylor")

    def require(self, name: str) -> None:
        """Raise DesignError unless this design can drive controller ``name``."""
        controller(name)
        if name not in self.controllers:
            what = "Lambda1/Lambda2" if not REGISTRY[name].taylor else "gains"
            raise DesignError(f"controller {name!r}: this design has no {what} for it "
                              f"(it has: {', '.join(self.controllers) or 'none'})")

    def values(self, name: str) -> dict:
        """The parameter values of one controller (for the run-time layouts, direct and factored;
        ``lambda1``, ``lambda2`` are None in a given design without them)."""
        self.require(name)
        if not REGISTRY[name].taylor:
            p = self.lin.point
            return {"lambda1": self.lambda1, "lambda2": self.lambda2, "q_l": p.q_l, "dq_l": p.dq_l}
        g = self.gains[name]
        L = g.lin
        p = L.point
        return {"Kp": g.Kp, "Kd": g.Kd, "A": L.A, "B": L.B, "D": L.D, "B0": L.B0, "q_l": p.q_l, "dq_l": p.dq_l,
                "ddq_l": p.ddq_l, "lambda1": self.lambda1, "lambda2": self.lambda2}


def default_at(robot: Robot):
    """The spec's design point: ``[design] at`` (a configuration name, or values from a design file),
    else a configuration named ``operating_point``, else zero."""
    at = robot.spec.design.at
    if at is None and "operating_point" in robot.spec.configurations:
        at = "operating_point"
    if at is None:
        return np.zeros(robot.n)
    return at if isinstance(at, str) else np.array(at, dtype=float)


def _listed(x):
    return None if x is None else np.asarray(x, dtype=float).tolist()


def make_design(robot: Robot, at=None, lambda1=None, lambda2=None, omega=None) -> Design:
    """Linearize at ``at`` with each model of the paper and design the gains of every controller.

    Parameters
    ----------
    robot : Robot
    at : str or array_like, optional
        A configuration name or n joint positions; default :func:`default_at`.
    lambda1, lambda2 : array_like, optional
        Desired closed-loop matrices (diagonals or n x n); default the spec's ``[design]``.
    omega : array_like, optional
        Per-joint natural frequency instead: Lambda1 = 2 w, Lambda2 = w^2.

    Returns
    -------
    Design
        With ``source == "lambdas"``.
    """
    request = {"at": at if at is None or isinstance(at, str) else _listed(at), "lambda1": _listed(lambda1),
               "lambda2": _listed(lambda2), "omega": _listed(omega)}
    if at is None:
        at = default_at(robot)
    if lambda1 is None and lambda2 is None and omega is None:
        d = robot.spec.design
        if d.lambda1 is None or d.lambda2 is None:
            raise DesignError(f"{robot.name} has no [design] lambdas: give lambda1/lambda2 or omega")
        lambda1, lambda2 = d.lambda1, d.lambda2
    gains = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GainWarning)
        for ctrl in TAYLOR_CONTROLLERS:
            lin = linearize(robot, at, model=REGISTRY[ctrl].model)
            gains[ctrl] = design_gains(lin, lambda1, lambda2, omega=omega)
    g = gains["taylor_pd"]
    return Design(robot, g.lin.point.q_l, g.lambda1, g.lambda2, gains, at if isinstance(at, str) else None,
                  "lambdas", request)


def given_design(robot: Robot, Kp, Kd, at=None, *, controllers=("taylor_pd",), lambda1=None,
                 lambda2=None) -> Design:
    """A design with gains the user chose: ``Kp``, ``Kd`` for each of ``controllers``.

    Parameters
    ----------
    robot : Robot
    Kp, Kd : array_like
        n x n gain matrices of eq. (8) (or a dict controller -> matrix, per controller).
    at : str or array_like, optional
        Operating point, as for :func:`make_design`.
    controllers : sequence of str
        Taylor-PD variants that get these gains (each keeps its own linear model).
    lambda1, lambda2 : array_like, optional
        Closed-loop matrices for computed torque (eq. 35); without them the
        design has no computed torque.

    Returns
    -------
    Design
        With ``source == "given"``.
    """
    n = robot.n
    request = {"at": at if at is None or isinstance(at, str) else _listed(at), "lambda1": _listed(lambda1),
               "lambda2": _listed(lambda2), "omega": None}
    if at is None:
        at = default_at(robot)
    if (lambda1 is None) != (lambda2 is None):
        raise DesignError("lambda1 and lambda2 go together")
    L1 = None if lambda1 is None else _as_matrix(lambda1, n, "lambda1")
    L2 = None if lambda2 is None else _as_matrix(lambda2, n, "lambda2")
    if not controllers:
        raise DesignError("given_design: no controllers")
    gains = {}
    for ctrl in controllers:
        if not controller(ctrl).taylor:
            raise DesignError(f"given_design: {ctrl} has no Kp, Kd (give lambda1, lambda2 for computed torque)")
        lin = linearize(robot, at, model=REGISTRY[ctrl].model)
        check_A(lin.A)
        K = [np.asarray(k[ctrl] if isinstance(k, dict) else k, dtype=float) for k in (Kp, Kd)]
        for nm, k in zip(("Kp", "Kd"), K):
            if k.shape != (n, n) or not np.all(np.isfinite(k)):
                raise DesignError(f"{nm} for {ctrl}: needs a finite {n}x{n} matrix, got shape {k.shape}")
        gains[ctrl] = Gains(lin, L1, L2, K[0].copy(), K[1].copy(), "given")
    g = next(iter(gains.values()))
    return Design(robot, g.lin.point.q_l, L1, L2, {c: gains[c] for c in CONTROLLERS if c in gains},
                  at if isinstance(at, str) else None, "given", request)


__all__ = ["SOURCES", "Design", "default_at", "given_design", "make_design"]

"""The linear models as python-control systems, for its analysis and plotting tools.

* :func:`linear_model_ss`: the open loop (12), ``x' = A_2 x + B_2 u_r`` with
  ``x = [q_r; dq_r]`` (deviations from the operating point) and ``u_r = u - B0``,
  output the whole state.
* :func:`closed_loop_ss`: the closed loop (11), ``x' = A_K x + [0; -I] eta``
  with ``x = [e; de]`` (``e = q_d - q``) and the input ``eta``, the model error
  per unit inertia (``eta = A^-1 eps_f`` in section 4), output the whole state.

States, inputs and outputs are named after the joints, e.g. ``e[elbow]``.  python-control is an optional
extra (``pip install 'rfl_codegen[control]'``; it pulls matplotlib): without it both raise one RflError.
"""

from __future__ import annotations

import numpy as np

from .gains import Gains
from .linearize import Linearization
from .stability import closed_loop_matrix, open_loop_matrices


def _control(what: str):
    """python-control, or RflError naming ``what`` and the extra that installs it."""
    try:
        import control
    except ImportError:
        from ..errors import RflError

        raise RflError(f"{what} returns a python-control system, and python-control is not installed: "
                       "pip install 'rfl_codegen[control]'") from None
    return control


def _names(robot, prefix: str) -> list[str]:
    return [f"{prefix}[{nm}]" for nm in robot.joint_names]


def linear_model_ss(lin: Linearization):
    """The linear model (12) as a ``control.StateSpace``.

    Parameters
    ----------
    lin : Linearization
        From :func:`~rfl_codegen.control.linearize.linearize` (any model).

    Returns
    -------
    control.StateSpace
        ``A = A_2``, ``B = B_2``, ``C = I`` (2n x 2n), ``D = 0``; states and outputs
        ``q_r[j]``, ``dq_r[j]``, inputs ``u_r[j]`` (torque minus B0).  Its poles are the
        eigenvalues of A_2.
    """
    control = _control("linear_model_ss")

    A2, B2 = open_loop_matrices(lin.A, lin.B, lin.D)
    nx = A2.shape[0]
    r = lin.robot
    states = _names(r, "q_r") + _names(r, "dq_r")
    return control.ss(A2, B2, np.eye(nx), np.zeros((nx, lin.n)), states=states, outputs=states,
                      inputs=_names(r, "u_r"), name=f"{r.name}_{lin.model}")


def closed_loop_ss(gains, controller: str = "taylor_pd"):
    """The closed loop (11) with the input eta as a ``control.StateSpace``.

    Parameters
    ----------
    gains : Gains or Design
        Designed gains; or a :class:`~rfl_codegen.control.design.Design`, of which
        ``controller``'s gains are taken.
    controller : str
        With a Design: which Taylor-PD variant.

    Returns
    -------
    control.StateSpace
        ``A = A_K``, ``B = [0; -I]``, ``C = I``, ``D = 0``; states and outputs ``e[j]``,
        ``de[j]``, inputs ``eta[j]``.  Its poles are the eigenvalues of A_K (for gains from
        Lambdas, the roots of ``s^2 + Lambda1 s + Lambda2``); its DC gain from eta to e is
        ``-(Kp + B)^-1 A`` (``-Lambda2^-1`` for gains from Lambdas).
    """
    control = _control("closed_loop_ss")

    g = gains if isinstance(gains, Gains) else _design_gains(gains, controller)
    L = g.lin
    AK = closed_loop_matrix(L.A, L.B, L.D, g.Kp, g.Kd)
    n = L.n
    E = np.vstack([np.zeros((n, n)), -np.eye(n)])
    r = L.robot
    states = _names(r, "e") + _names(r, "de")
    return control.ss(AK, E, np.eye(2 * n), np.zeros((2 * n, n)), states=states, outputs=states,
                      inputs=_names(r, "eta"), name=f"{r.name}_{L.model}_closed_loop")


def _design_gains(design, controller: str) -> Gains:
    design.require(controller)
    if controller not in design.gains:
        from ..errors import DesignError

        raise DesignError(f"closed_loop_ss: {controller} has no Kp, Kd (the closed loop (11) is Taylor-PD's)")
    return design.gains[controller]


__all__ = ["closed_loop_ss", "linear_model_ss"]

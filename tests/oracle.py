"""An oracle independent of the project's simulator: the continuous closed loop integrated by scipy's DOP853.

``simulate`` (RK4, a zero-order hold of the controller at its period) is the project's own model of the loop;
the certificates of the continuous loop are statements about the loop with the law applied continuously.  Here
that loop is written once more from the plant's forward dynamics and the law's CasADi Function and integrated
at rtol 1e-11, so a certified bound can be compared with no allowance beyond the integration's own error.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from rfl_codegen.control.laws import controller_function
from rfl_codegen.sim.references import symbolic_reference

TOL = 1e-9  # what the comparisons allow: the integration's error at rtol 1e-11 on these short runs


class Loop:
    """The continuous loop of ``plant`` under ``ctrl`` designed in ``design``, tracking the closed-form ``spec``."""

    def __init__(self, plant, design, ctrl: str, spec: str):
        n = self.n = plant.n
        ref = symbolic_reference(spec, n, plant.name, q_l=design.lin.point.q_l)
        assert ref is not None, spec
        law = controller_function(design, ctrl)
        t = ca.SX.sym("t")
        x = ca.SX.sym("x", 2 * n)
        q, dq = x[:n], x[n:]
        qd, dqd, ddqd = ref.f(t)
        u = law(q, dq, qd, dqd, ddqd)
        ddq = plant.dynamics.f_fd(q, dq, u)
        self.f = ca.Function("rhs", [t, x], [ca.vertcat(dq, ddq)])
        self.err = ca.Function("err", [t, x], [qd - q, dqd - dq, u])
        self.ref = ca.Function("ref", [t], [qd, dqd])
        self.M = plant.dynamics.f_M

    def run(self, t0: float, t_end: float, x0_err=None, points: int = 4000):
        """From t0 (the reference's time) for t_end seconds, with e(t0), de(t0) = ``x0_err`` (default 0):
        (t, e, de, tau) on a grid of ``points`` and the solver's own step times."""
        n = self.n
        r = np.array(ca.vertcat(*self.ref(t0))).ravel()
        x0 = r - (np.zeros(2 * n) if x0_err is None else np.asarray(x0_err, dtype=float))
        sol = solve_ivp(lambda tt, xx: np.array(self.f(tt, xx)).ravel(), (t0, t0 + t_end), x0, method="DOP853",
                        rtol=1e-11, atol=1e-12, dense_output=True)
        assert sol.success, sol.message
        ts = np.unique(np.concatenate([np.linspace(t0, t0 + t_end, points), sol.t]))
        X = sol.sol(ts)
        out = self.err.map(ts.size)(ts[None, :], X)
        e, de, tau = (np.array(o).T for o in out)
        return ts, e, de, tau, X

    def worst(self, t0: float, t_end: float, x0_err=None):
        """max |e_j|, max |de_j| over the run."""
        _, e, de, _, _ = self.run(t0, t_end, x0_err)
        return np.max(np.abs(e), axis=0), np.max(np.abs(de), axis=0)

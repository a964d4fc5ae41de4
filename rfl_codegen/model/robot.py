"""The user-facing robot: a validated spec, its chain and its dynamics."""

from __future__ import annotations

from functools import cached_property
from pathlib import Path

import numpy as np

from ..errors import SpecError
from .chain import Chain, build_chain
from .dynamics import Dynamics
from .load import load_spec
from .spec import RobotSpec


class Robot:
    """A serial manipulator ``M(q) ddq + C(q, dq) dq + F dq + G(q) = u`` (eq. 2).

    Every method takes and returns numpy arrays; the CasADi Functions behind
    them are reachable as ``robot.dynamics.f_M``, ``f_C``, ``f_Cdq``, ``f_G``,
    ``f_friction``, ``f_tau`` and ``f_fd``, and the SX expressions as
    ``robot.dynamics.M`` etc.
    """

    def __init__(self, spec: RobotSpec):
        self.spec = spec
        self.chain: Chain = build_chain(spec)
        self.dynamics = Dynamics(self.chain)

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, n={self.n})"

    @property
    def name(self) -> str:
        """The spec's name (sanitised into the C prefix ``rfl_<name>``)."""
        return self.spec.name

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.spec.n

    @property
    def joint_names(self) -> list[str]:
        """Joint names, base to tip."""
        return [j.name for j in self.spec.joints]

    @cached_property
    def viscous_friction(self) -> np.ndarray:
        """The paper's F as a diagonal matrix."""
        return np.diag(self.dynamics.F)

    def _vec(self, x, what: str) -> np.ndarray:
        a = np.asarray(x, dtype=float).reshape(-1)
        if a.shape != (self.n,):
            raise ValueError(f"{what} must have {self.n} elements, got {a.size}")
        return a

    def configuration(self, name_or_values) -> np.ndarray:
        """A named configuration of the spec, or the values themselves as an array."""
        if isinstance(name_or_values, str):
            cfg = self.spec.configurations
            if name_or_values not in cfg:
                have = ", ".join(cfg) or "none"
                raise SpecError(self.spec.source, "configurations", f"no configuration named {name_or_values!r} (have: {have})")
            return np.array(cfg[name_or_values])
        return self._vec(name_or_values, "configuration")

    def mass_matrix(self, q) -> np.ndarray:
        """M(q), n x n."""
        return np.array(self.dynamics.f_M(self._vec(q, "q")))

    def coriolis_matrix(self, q, dq) -> np.ndarray:
        """C(q, dq), n x n (Christoffel symbols: M' - 2C is skew)."""
        return np.array(self.dynamics.f_C(self._vec(q, "q"), self._vec(dq, "dq")))

    def coriolis_torque(self, q, dq) -> np.ndarray:
        """C(q, dq) dq, n."""
        return np.array(self.dynamics.f_Cdq(self._vec(q, "q"), self._vec(dq, "dq"))).reshape(-1)

    def gravity_torque(self, q) -> np.ndarray:
        """G(q), n."""
        return np.array(self.dynamics.f_G(self._vec(q, "q"))).reshape(-1)

    def friction_torque(self, dq) -> np.ndarray:
        """Viscous plus Coulomb friction F dq + Fc sign(dq), n."""
        return np.array(self.dynamics.f_friction(self._vec(dq, "dq"))).reshape(-1)

    def inverse_dynamics(self, q, dq, ddq) -> np.ndarray:
        """tau = M ddq + C dq + F dq + G (eq. 2), n."""
        f = self.dynamics.f_tau
        return np.array(f(self._vec(q, "q"), self._vec(dq, "dq"), self._vec(ddq, "ddq"))).reshape(-1)

    def forward_dynamics(self, q, dq, tau) -> np.ndarray:
        """ddq = M^-1 (tau - C dq - F dq - G), n."""
        f = self.dynamics.f_fd
        return np.array(f(self._vec(q, "q"), self._vec(dq, "dq"), self._vec(tau, "tau"))).reshape(-1)


def load_robot(name_or_path: str | Path, base: str | None = None, tip: str | None = None) -> Robot:
    """Load a robot.

    Parameters
    ----------
    name_or_path : str or Path
        A bundled robot (``"pendulum1"``, ``"exo4"``, ``"puma560"``), a TOML spec
        (docs/spec.md), a URDF file or a design file (docs/urdf.md).
    base, tip : str, optional
        The chain of a URDF tree (default: the root link; the tip of the only chain).

    Returns
    -------
    Robot

    Raises
    ------
    SpecError
        Naming the file, the field and the reason.
    """
    return Robot(load_spec(name_or_path, base=base, tip=tip))


__all__ = ["Robot", "load_robot"]



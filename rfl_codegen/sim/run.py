"""One call from a design to a closed-loop run: ``rfl_codegen.simulate``.

The building blocks (:func:`~rfl_codegen.sim.simulate.simulate` with a
:class:`~rfl_codegen.sim.simulate.SimConfig`, a
:class:`~rfl_codegen.sim.references.Reference` and a law) stay available for
the C-in-the-loop modes; this is the Python reference in the loop.
"""

from __future__ import annotations

from ..control.design import Design
from ..control.laws import controller_function
from .references import make_reference
from .sensors import preset
from .simulate import SimConfig, SimResult, reference_grid, scaled_robot
from .simulate import simulate as _simulate


def simulate(design: Design, controller: str = "taylor_pd", reference: str = "sine", t_end: float = 5.0, *,
             dt: float = 1e-4, Ts: float | None = None, sensors: str = "ideal", mismatch: float = 1.0,
             saturate: bool = True, q0=None, dq0=None, progress: bool | None = False) -> SimResult:
    """Simulate the nonlinear robot of ``design`` under one of its controllers.

    Parameters
    ----------
    design : Design
        From :func:`~rfl_codegen.control.design.make_design` or
        :func:`~rfl_codegen.control.design.given_design`.
    controller : str
        A controller the design drives (``design.controllers``).
    reference : str
        ``sine[:AMP[,PERIOD]]`` (around the design's operating point), ``setpoint[:v,...]``,
        ``duffing``, ``exo4`` or ``csv:PATH`` (see :func:`~rfl_codegen.sim.references.make_reference`).
    t_end : float
        Seconds.
    dt : float
        RK4 step, seconds.
    Ts : float, optional
        Controller period, a multiple of ``dt`` (default ``dt``).
    sensors : str
        ``ideal``, ``pendulum`` or ``exo4`` (the paper's sensor chains).
    mismatch : float
        The plant's masses and inertias scaled by this factor (model error).
    saturate : bool
        Clamp the torque at the spec's limits.
    q0, dq0 : array_like, optional
        Initial state (default: the reference at t = 0).
    progress : bool or None
        Progress bar on stderr (None: only on a terminal).

    Returns
    -------
    SimResult
        ``t``, ``q``, ``dq``, ``tau``, ``q_d``, ``e`` ... at the controller period.
    """
    design.require(controller)
    robot = design.robot
    plant = scaled_robot(robot, mismatch) if mismatch != 1.0 else robot
    cfg = SimConfig(t_end=t_end, dt=dt, Ts=Ts, sensors=preset(sensors), saturate=saturate, q0=q0,
                    dq0=dq0 if dq0 is not None or q0 is None else [0.0] * robot.n, progress=progress)
    ref = make_reference(reference, reference_grid(cfg), robot.n, robot.name, q_l=design.q_l)
    return _simulate(plant, controller_function(design, controller), ref, cfg)


__all__ = ["simulate"]

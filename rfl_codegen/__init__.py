"""rfl_codegen: robust feedback linearization of robot manipulators, emitted as C.

The whole pipeline as flat functions on plain objects (docs/api.md)::

    import rfl_codegen as rfl

    robot = rfl.load_robot("exo4")                      # Robot
    lin = rfl.linearize(robot, "operating_point")       # Linearization, eq. (6)
    gains = rfl.design_gains(lin, omega=30)             # Gains, section 3
    cert = rfl.section4(gains, xi_bar=0.5)              # Certificate: the paper's section 4 analysis
    tc = rfl.certify_tracking(design, "taylor_pd", "exo4")  # TrackingCertificate: a guaranteed bound
    design = rfl.make_design(robot, omega=30)           # Design: every controller
    pkg, path = rfl.generate(design, "build/gen")       # C package
    run = rfl.simulate(design, "taylor_pd", "sine", 2.0)  # SimResult
    sys = rfl.closed_loop_ss(gains)                     # python-control StateSpace

``rfl.certify`` is the certificate package (:mod:`rfl_codegen.certify`), whose face
``certify_tracking``, ``certify_sampled``, ``TrackingCertificate`` and ``CertifiedRegion`` are
also here; the paper's section-4 analysis is ``rfl.section4`` (``control.stability.certify``).

Everything but the errors is imported on first use (``import rfl_codegen``
stays fast; CasADi, SciPy and python-control load when needed).
"""

from __future__ import annotations

import importlib

from ._version import __version__
from .errors import BuildError, DesignError, GenerationError, LinearizationError, RflError, SpecError

# public name -> the module that defines it (imported on first access, PEP 562)
_LAZY = {
    "Robot": ".model.robot",
    "load_robot": ".model.robot",
    "RobotSpec": ".model.spec",
    "load_spec": ".model.load",
    "bundled_robots": ".model.load",
    "MODELS": ".control.linearize",
    "Linearization": ".control.linearize",
    "linearize": ".control.linearize",
    "Gains": ".control.gains",
    "design_gains": ".control.gains",
    "Certificate": ".control.stability",
    "section4": ".control.stability:certify",
    "certify_tracking": ".certify",
    "certify_sampled": ".certify",
    "TrackingCertificate": ".certify",
    "CertifiedRegion": ".certify",
    "CONTROLLERS": ".control.registry",
    "Design": ".control.design",
    "make_design": ".control.design",
    "given_design": ".control.design",
    "controller_function": ".control.laws",
    "linear_model_ss": ".control.bridge",
    "closed_loop_ss": ".control.bridge",
    "GenOptions": ".codegen.options",
    "generate": ".codegen.emit",
    "simulate": ".sim.run",
    "SimConfig": ".sim.simulate",
    "SimResult": ".sim.simulate",
    "make_reference": ".sim.references",
}

__all__ = [
    "BuildError",
    "CONTROLLERS",
    "Certificate",
    "CertifiedRegion",
    "Design",
    "DesignError",
    "GenOptions",
    "GenerationError",
    "Gains",
    "Linearization",
    "LinearizationError",
    "MODELS",
    "RflError",
    "Robot",
    "RobotSpec",
    "SimConfig",
    "SimResult",
    "SpecError",
    "TrackingCertificate",
    "__version__",
    "bundled_robots",
    "certify",
    "certify_sampled",
    "certify_tracking",
    "closed_loop_ss",
    "controller_function",
    "design_gains",
    "generate",
    "given_design",
    "linear_model_ss",
    "linearize",
    "load_robot",
    "load_spec",
    "make_design",
    "make_reference",
    "section4",
    "simulate",
]


def __getattr__(name: str):
    mod = _LAZY.get(name)
    if name == "certify":  # the subpackage (a function of that name could not coexist with it)
        return importlib.import_module(".certify", __name__)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    mod, _, attr = mod.partition(":")
    value = getattr(importlib.import_module(mod, __name__), attr or name)
    globals()[name] = value  # next access is a plain lookup
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))

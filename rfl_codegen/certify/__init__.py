"""The tracking certificate: guaranteed per-joint error bounds for the loop a robot runs.

The public face (docs/stability.md, "The tracking certificate")::

    from rfl_codegen.certify import certify_tracking, certify_sampled, CertifiedRegion

    cert = certify_tracking(design, "taylor_pd", "exo4", uncertainty=Uncertainty(mass=0.1))
    cert.verdict, cert.tracking_bound, cert.starts      # what is proved, and for which starts
    region = cert.certified_region()                    # CertifiedRegion, for generate(... certified_region=)

One module per argument, each implementing the shared tube protocol of :mod:`.tube`:

- :mod:`.small_gain`: the designed loop's L1 gain against a rigorous enclosure of the remainder eta;
- :mod:`.orbit`: a validated enclosure of the loop's own computed orbit, proved with an energy function
  in the true inertia;
- :mod:`.sampled`: the sampled-data loop (zero-order hold, sensor chain, delay).

:mod:`.closed_loop` holds the closed loop's symbolic parts shared by the arguments, :mod:`.linear_bounds`
the rigorous bounds on linear systems (L1 gains, transients, decay rates), :mod:`.region` the
certified region record and its use in the firmware, and :mod:`.interval` the interval arithmetic.
"""

from __future__ import annotations

import importlib

_LAZY = {
    "TrackingCertificate": ".result",
    "Verdict": ".result",
    "certify_tracking": ".tracking",
    "Starts": ".result",
    "certify_sampled": ".sampled",
    "SampledCertificate": ".sampled",
    "CertifiedRegion": ".region",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(mod, __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))

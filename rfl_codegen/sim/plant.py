"""A concrete plant inside the uncertainty box: ``mass=S1,...,Sn,payload=KG,viscous=C1,...,Cn``.

One meaning of plant error across the commands (:mod:`rfl_codegen.model.uncertain`):
``analyze --uncertainty mass=0.2,payload=0.5`` and ``sweep --uncertainty ...,viscous=0.05`` describe a
*box*; ``simulate --plant`` names one plant in it, in the parameters the sweep samples and writes to
``runs.csv`` (``s_<joint>``, ``m_p``, ``c_<joint>``):

* ``mass``: link i's mass, first and second moments scaled by S_i (one value for every link, or n);
* ``payload``: a point mass of KG kg at the tip (the last link frame's origin);
* ``viscous``: an extra viscous friction C_j N m s/rad added to joint j's (one value or n).

:func:`plant_text` writes a parameter vector ``p = (s, m_p, c)`` back in this form with every float
exact (``repr``), so the sweep's worst sample pasted into ``simulate --plant`` is that very plant.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import DesignError

KEYS = ("mass", "payload", "viscous")


def parse_plant(text: str, n: int, what: str = "--plant") -> np.ndarray:
    """``p = (s, m_p, c)`` (2n + 1 values) of ``mass=..,payload=..,viscous=..`` (any key may be left out).

    A key's values run up to the next ``key=``: ``mass=1.1,0.9,payload=0.3``.
    """
    vals: dict[str, list[float]] = {}
    key = None
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        k, eq, v = part.partition("=")
        if eq:
            key = k.strip()
            if key not in KEYS:
                raise DesignError(f"{what}: unknown key {key!r} (use {', '.join(KEYS)})")
            if key in vals:
                raise DesignError(f"{what}: {key} given twice")
            vals[key] = []
        elif key is None:
            raise DesignError(f"{what}: expected key=value, got {part!r} (e.g. mass=1.1,payload=0.3,viscous=0.01)")
        else:
            v = part
        try:
            x = float(v)
        except ValueError:
            raise DesignError(f"{what}: {key}: {v.strip()!r} is not a number") from None
        if not math.isfinite(x):
            raise DesignError(f"{what}: {key}: values must be finite, got {v.strip()}")
        vals[key].append(x)
    if not vals:
        raise DesignError(f"{what}: no values given (e.g. mass=1.1,payload=0.3,viscous=0.01)")
    s = _per_joint(vals.get("mass", [1.0]), n, "mass", what)
    if np.any(s <= 0):
        raise DesignError(f"{what}: mass factors must be > 0, got {', '.join(f'{x:g}' for x in s if x <= 0)}")
    pay = vals.get("payload", [0.0])
    if len(pay) != 1:
        raise DesignError(f"{what}: payload is one mass in kg, got {len(pay)} values")
    if pay[0] < 0:
        raise DesignError(f"{what}: payload must be >= 0 kg, got {pay[0]:g}")
    c = _per_joint(vals.get("viscous", [0.0]), n, "viscous", what)
    if np.any(c < 0):
        raise DesignError(f"{what}: viscous friction must be >= 0 N m s/rad, got {', '.join(f'{x:g}' for x in c if x < 0)}")
    return np.concatenate([s, [pay[0]], c])


def _per_joint(v: list[float], n: int, key: str, what: str) -> np.ndarray:
    if len(v) not in (1, n):
        raise DesignError(f"{what}: {key} takes 1 or {n} values (one per joint), got {len(v)}")
    return np.array(v * n if len(v) == 1 else v, dtype=float)


def plant_text(p, n: int) -> str:
    """``mass=..,payload=..,viscous=..`` of ``p = (s, m_p, c)``, floats exact: :func:`parse_plant` gives ``p`` back."""
    p = [float(x) for x in np.asarray(p, dtype=float).reshape(-1)]
    if len(p) != 2 * n + 1:
        raise DesignError(f"plant parameters: expected {2 * n + 1} values for {n} joints, got {len(p)}")
    s, m_p, c = p[:n], p[n], p[n + 1:]
    return (f"mass={','.join(repr(x) for x in s)},payload={m_p!r},viscous={','.join(repr(x) for x in c)}")


def describe_plant(p, n: int) -> str:
    """A short reading of ``p`` for text output ("nominal" when it is the model)."""
    p = np.asarray(p, dtype=float).reshape(-1)
    s, m_p, c = p[:n], float(p[n]), p[n + 1:]
    parts = []
    if np.any(s != 1.0):
        parts.append(f"mass x{s[0]:.4g}" if np.all(s == s[0]) else "mass x" + ",".join(f"{x:.4g}" for x in s))
    if m_p:
        parts.append(f"payload {m_p:.4g} kg")
    if np.any(c != 0.0):
        parts.append(f"viscous +{c[0]:.4g}" if np.all(c == c[0]) else "viscous +" + ",".join(f"{x:.4g}" for x in c))
    return "plant " + (", ".join(parts) if parts else "nominal")


__all__ = ["KEYS", "describe_plant", "parse_plant", "plant_text"]

"""The controllers this project emits, in one table: names, the paper's labels, models, terms.

Every other module (the laws, the emitter, the report, the command line)
asks this registry instead of repeating names and ``if name in (...)`` tests.

The paper labels the same laws differently per table: Table 1 (pendulum)
names the *models* (3), (4), (5) the gains are designed on, which are this
project's ``u1``, ``u2``, ``u3``; Table 6 (exo4) writes ``u1``, ``u2``,
``u3 = u2 + B0`` and ``u4`` = computed torque.  The paper's ``u3`` drops the
``D dq_dr`` term of eq. (8); it equals this project's ``taylor_pd`` only
because ``D = 0`` on exo4 (``dq_l = 0``, no viscous friction).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType

from ..errors import DesignError

TERMS = ("A", "B", "D", "B0")


@dataclass(frozen=True)
class Controller:
    """One controller law.

    Attributes
    ----------
    name : str
        Code name: the key everywhere, the C symbol part (``rfl_<robot>_<name>``).
    model : str or None
        The linear model (``control.linearize.MODELS``) its gains are designed
        on; None for computed torque, which uses Lambda1, Lambda2 and the full
        dynamics instead of gains.
    terms : tuple of str
        Which of A, B, D, B0 of the linear model the law uses.
    doc : str
        One line: the law.
    labels : mapping
        The paper's label per table (``"table1"``, ``"table6"``), where the
        paper shows this law.
    """

    name: str
    model: str | None
    terms: tuple[str, ...]
    doc: str
    labels: MappingProxyType = field(default_factory=lambda: MappingProxyType({}))

    @property
    def taylor(self) -> bool:
        """True for the affine Taylor-PD family (gains Kp, Kd on a linear model)."""
        return self.model is not None

    def uses(self, term: str) -> bool:
        """True if the law has the term ``term`` (one of A, B, D, B0)."""
        if term not in TERMS:
            raise ValueError(f"unknown term {term!r} (use one of {', '.join(TERMS)})")
        return term in self.terms


def _c(name, model, terms, doc, **labels) -> Controller:
    return Controller(name, model, tuple(terms), doc, MappingProxyType(labels))


REGISTRY: MappingProxyType = MappingProxyType({c.name: c for c in (
    _c("u1", "double-integrator", ("A",), "Kp e + Kd de + A ddq_dr (double-integrator model (3))",
       table1="(3)", table6="u1"),
    _c("u2", "gravity", ("A", "B"), "u1 + B q_dr (gravity model (4))", table1="(4)", table6="u2"),
    _c("u3", "full-derivative", ("A", "B", "D"), "u2 + D dq_dr (model (5))", table1="(5)"),
    _c("taylor_pd", "taylor", ("A", "B", "D", "B0"),
       "Kp e + Kd de + B0 + B q_dr + D dq_dr + A ddq_dr, eq. (8) (model (6))", table6="u3"),
    _c("computed_torque", None, (), "M(q)(ddq_d + Lambda2 e + Lambda1 de) + C(q,dq) dq + G(q) + F dq, eq. (35)",
       table6="u4"),
)})

CONTROLLERS: tuple[str, ...] = tuple(REGISTRY)
TAYLOR_CONTROLLERS: tuple[str, ...] = tuple(c.name for c in REGISTRY.values() if c.taylor)


def controller(name: str) -> Controller:
    """The registry entry of ``name``.

    Raises
    ------
    DesignError
        If there is no such controller.
    """
    try:
        return REGISTRY[name]
    except KeyError:
        raise DesignError(f"unknown controller {name!r} (use: {', '.join(CONTROLLERS)})") from None


def labelled(table: str) -> dict[str, str]:
    """Code name -> the paper's label in ``table``, for the controllers that table shows."""
    return {c.name: c.labels[table] for c in REGISTRY.values() if table in c.labels}


_TABLE_NAMES = {"table1": "Table 1", "table6": "Table 6"}


def described(names=None) -> str:
    """The code names with the paper's label per table, for help texts: ``u1 (Table 1: (3); Table 6: u1), ...``."""
    out = []
    for name in names or CONTROLLERS:
        c = controller(name)
        labs = "; ".join(f"{_TABLE_NAMES[t]}: {lab}" for t, lab in c.labels.items())
        out.append(f"{name} ({labs})" if labs else name)
    return ", ".join(out)


__all__ = ["CONTROLLERS", "REGISTRY", "TAYLOR_CONTROLLERS", "TERMS", "Controller", "controller", "described",
           "labelled"]

"""Rigorous interval arithmetic for the certificates (docs/interval.md).

- :mod:`.ops`: the kernels (outward-rounded +, *, /, powers, trigonometry) on numpy arrays of bounds;
- :mod:`.function`: a CasADi Function evaluated over boxes (:class:`~.function.IntervalFunction`) and its
  centred (mean-value) form (:class:`~.function.CentredForm`);
- :mod:`.linalg`: interval matrix products, preconditioned interval linear solves (H-matrix test, componentwise
  bound, Krawczyk, parameters as generators) and eigenvalue / positive-definiteness bounds;
- :mod:`.bb`: branch and bound of ``max |f|`` over a box (:func:`~.bb.bound_max_abs`).
"""

__all__ = ["bb", "function", "linalg", "ops"]

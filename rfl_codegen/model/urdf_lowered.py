"""A lowered URDF chain (plain data, what the model cache stores) to a validated :class:`RobotSpec`.

Apart from :mod:`.urdf` so that a cache hit needs neither yourdfpy nor the XML parser.
"""

from __future__ import annotations

import dataclasses

from ..errors import SpecError
from .spec import RobotSpec, spec_from_dict


def spec_from_lowered(lowered: dict, source: str) -> RobotSpec:
    """Validate what :func:`~rfl_codegen.model.urdf.lower_urdf` returned.

    Parameters
    ----------
    lowered : dict
        ``doc`` (a spec document), ``sha256``, ``base``, ``tip`` and ``where`` (joint i's URDF joint
        and link, for messages).
    source : str
        The URDF file, as errors and the spec name it.

    Returns
    -------
    RobotSpec
        With ``origin = {"format": "urdf", "base", "tip"}``.
    """
    doc, where_of = lowered["doc"], lowered["where"]
    try:
        spec = spec_from_dict(doc, source, lowered["sha256"])
    except SpecError as exc:
        # name the URDF joint/link instead of the internal field path
        idx = exc.field.split("]")[0].split("[")[-1] if exc.field.startswith("joints[") else None
        where = where_of[int(idx)] if idx is not None else exc.field
        rest = exc.field.split("]", 1)[1].lstrip(".") if idx is not None else ""
        if rest:  # which quantity of the lowered link: com[1], mass, inertia, placement.xyz[0], ...
            where = f"{where} {rest}"
        raise SpecError(source, where, exc.reason) from None
    return dataclasses.replace(spec, origin={"format": "urdf", "base": lowered["base"], "tip": lowered["tip"]})


__all__ = ["spec_from_lowered"]

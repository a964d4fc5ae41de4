"""Which reading of the paper's Tables 4-5 reproduces its published exo4 A, B and B0?

The paper (section 5.2) gives the DH table (Table 4), masses, lengths and
inertias (Table 5) and the linear model A, B, B0 at q_l = [0, pi/2 + 0.1, 0,
0.1], but not the gravity direction, the centres of mass, the axes the
inertias are about, nor whether the table is standard or modified DH.  This
script tries every combination of

* convention: standard DH (Table 4 as printed) or modified DH (Craig),
* gravity: +-x, +-y, +-z of the base frame,
* centres of mass: mid-link, at the link's distal end, at its proximal joint,
* inertia: I_i about the centre of mass about every axis (I_i = m l^2 / 12,
  the rod-about-centre value: 8.4 * 0.228^2 / 12 = 0.0364 and
  2.7 * 0.22^2 / 12 = 0.0109, Table 5 to every digit), I_i as the slender
  transverse moment (axial 0.1 I_i), I_i about the proximal joint (about the
  centre: I_i - m d^2, skipped where negative), or point masses,

linearizes each (eq. 6, this project's ``linearize``) and reports which
published entries it reproduces: B and B0 within one unit of their last
printed digit, A within 2%.  Link 2 (no published length or inertia) is a point mass at the shoulder
in every reading.  Run: ``python benchmarks/exo4_readings.py`` (about 20 s).

The last part checks the argument of docs/model.md about the entries no
reading reproduces: with link 4's mass moment m4 c4 fixed by the gravity
terms, A24 - A44 = m4 l3 c4 cos q4 whatever link 4's inertia tensor and any
rotor (armature) inertia, 0.065 against the published 0.13.
"""

from __future__ import annotations

import itertools
import math
import sys
import time
import tomllib
from importlib import resources

import numpy as np

from rfl_codegen.control.linearize import linearize
from rfl_codegen.model.robot import Robot
from rfl_codegen.model.spec import spec_from_dict
from rfl_codegen.robots import paper_data

M = (8.4, 4.9, 2.7, 2.7)
L1, L3, L4 = 0.228, 0.22, 0.22
TABLE_I = (0.0364, None, 0.0109, 0.0109)
G = 9.81
GRAVITY = {"+x": (G, 0, 0), "-x": (-G, 0, 0), "+y": (0, G, 0), "-y": (0, -G, 0), "+z": (0, 0, G), "-z": (0, 0, -G)}
CONVENTIONS = ("dh", "mdh")
COMS = ("mid", "end", "proximal")
INERTIAS = ("about-com-isotropic", "slender-transverse", "about-joint", "point")


def _base_doc() -> dict:
    text = resources.files("rfl_codegen.robots").joinpath("exo4.toml").read_text()
    return tomllib.loads(text)


def _printed_decimals(x: float) -> int:
    s = repr(float(x))
    return len(s.split(".")[1]) if "." in s and "e" not in s else 0


def reading_doc(convention: str, gravity: str, com: str, inertia: str) -> dict | None:
    """The exo4 spec document for one reading, or None where it is not a physical body."""
    doc = _base_doc()
    doc.pop("design", None)
    doc["gravity"] = list(map(float, GRAVITY[gravity]))
    lengths = (L1, 0.0, L3, L4)
    frac = {"mid": 0.5, "end": 0.0, "proximal": 1.0}[com]  # distance back from the distal end, in link lengths
    for i, j in enumerate(doc["joints"]):
        dh = j.pop("dh")
        j[convention] = dh
        m, length = M[i], lengths[i]
        if i == 1:
            j["com"] = [0.0, 0.0, 0.0]
            j["inertia"] = {"ixx": 0.0, "iyy": 0.0, "izz": 0.0}
            continue
        if convention == "dh":
            # the DH frame of link i sits at its distal end; link 1 runs along z0 = y1, links 3, 4 along x_i
            back = -frac * length
            j["com"] = [0.0, back, 0.0] if i == 0 else [back, 0.0, 0.0]
        else:
            # modified DH: frame i at joint i; link 1 along z1 (d1 before the frame), links 3, 4 along x_i
            if i == 0:
                j["com"] = [0.0, 0.0, -frac * length]
            else:
                j["com"] = [(1.0 - frac) * length, 0.0, 0.0]
        Ii = TABLE_I[i]
        if inertia == "about-com-isotropic":
            t = {"ixx": Ii, "iyy": Ii, "izz": Ii}
        elif inertia == "slender-transverse":
            axial = 0.1 * Ii
            t = ({"ixx": Ii, "iyy": axial, "izz": Ii} if (i == 0 and convention == "dh")
                 else {"ixx": Ii, "iyy": Ii, "izz": axial} if i == 0 else {"ixx": axial, "iyy": Ii, "izz": Ii})
        elif inertia == "about-joint":
            d = (1.0 - frac) * length  # centre of mass to the proximal joint
            tc = Ii - m * d * d
            if tc < 0:
                return None
            t = {"ixx": tc, "iyy": tc, "izz": tc}
        else:
            t = {"ixx": 0.0, "iyy": 0.0, "izz": 0.0}
        j["inertia"] = t
    return doc


def score(lin, pub: dict) -> dict:
    """Published entries reproduced: B and B0 to printed digits, A within 2%."""
    out = {}
    for key in ("B", "B0"):
        P = np.asarray(pub[key], dtype=float)
        ours = getattr(lin, key)
        # one unit of the last printed digit: the paper's -2.85 for our -2.8555 is a truncation,
        # its 11.64 for our 11.6397 a rounding; half a unit would call the first a miss
        tol = np.vectorize(lambda x: 10.0 ** -max(_printed_decimals(x), 2) + 1e-12)(P)
        out[key] = (np.abs(ours - P) <= tol)
    P = np.asarray(pub["A"], dtype=float)
    out["A"] = np.where(P == 0, np.abs(lin.A) <= 5e-4, np.abs(lin.A - P) <= 0.02 * np.abs(P))
    return out


def _label(mask: np.ndarray, P: np.ndarray) -> str:
    if mask.ndim == 1:
        return ",".join(str(i + 1) for i in range(mask.size) if mask[i] and P[i] != 0) or "-"
    return ",".join(f"{i + 1}{j + 1}" for i in range(4) for j in range(i, 4) if mask[i, j] and P[i, j] != 0) or "-"


def search() -> list[dict]:
    pub = paper_data()["exo4"]
    q_l = pub["operating_point"]
    rows = []
    for conv, grav, com, inert in itertools.product(CONVENTIONS, GRAVITY, COMS, INERTIAS):
        doc = reading_doc(conv, grav, com, inert)
        if doc is None:
            continue
        robot = Robot(spec_from_dict(doc, f"exo4[{conv},{grav},{com},{inert}]", "0"))
        lin = linearize(robot, q_l)
        s = score(lin, pub)
        rows.append({
            "convention": conv, "gravity": grav, "com": com, "inertia": inert,
            "B": int(s["B"].sum()), "B0": int(s["B0"].sum()), "A": int(s["A"].sum()),
            "A_nonzero": _label(s["A"], np.asarray(pub["A"])),
            "all_B_B0": bool(s["B"].all() and s["B0"].all()),
            "lin": lin,
        })
    rows.sort(key=lambda r: (-(r["B"] + r["B0"]), -r["A"]))
    return rows


def a24_minus_a44_argument(seed: int = 0) -> dict:
    """A24 - A44 under random link-4 inertia tensors and armature, in the bundled reading."""
    rng = np.random.default_rng(seed)
    base = _base_doc()
    q4 = paper_data()["exo4"]["operating_point"][3]
    c4 = -base["joints"][3]["com"][0]
    values = []
    for _ in range(20):
        doc = _base_doc()
        R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        p = np.sort(rng.uniform(0.0, 0.05, 3))
        p[2] = min(p[2], p[0] + p[1])  # triangle inequality
        I = R @ np.diag(p) @ R.T
        doc["joints"][3]["inertia"] = [list(map(float, r)) for r in I]
        lin = linearize(Robot(spec_from_dict(doc, "exo4[random I4]", "0")), "operating_point")
        values.append(lin.A[1, 3] - lin.A[3, 3])
    # armature J on joint 4 adds to A44 only: the difference falls by J
    return {
        "predicted": M[3] * L3 * c4 * math.cos(q4),
        "min": float(min(values)), "max": float(max(values)),
        "published": 0.27 - 0.14,
    }


def main() -> int:
    t0 = time.perf_counter()
    rows = search()
    n = len(rows)
    pub = paper_data()["exo4"]
    print(f"{n} readings of Tables 4-5 (physical ones), scored against the published A, B, B0 "
          f"(B, B0 within one unit of the last printed digit: 16 + 4 entries; A within 2%: 16 entries)\n")
    print("| convention | gravity | centres of mass | inertia | B (16) | B0 (4) | A (16) "
          "| A entries (upper triangle, non-zero) |")
    print("|---|---|---|---|--:|--:|--:|---|")
    for r in rows[:12]:
        print(f"| {r['convention']} | {r['gravity']} | {r['com']} | {r['inertia']} | {r['B']} | {r['B0']} | {r['A']} "
              f"| {r['A_nonzero']} |")
    full = [r for r in rows if r["all_B_B0"]]
    print(f"\nreadings that reproduce all of B and B0 to the printed digits: {len(full)}")
    for r in full:
        A = r["lin"].A
        print(f"  {r['convention']}, gravity {r['gravity']}, COM {r['com']}, inertia {r['inertia']}: "
              f"A11 {A[0, 0]:.4f} A13 {A[0, 2]:.4f} A22 {A[1, 1]:.4f} A24 {A[1, 3]:.4f} A33 {A[2, 2]:.4f} "
              f"A44 {A[3, 3]:.4f}  (published 0.064 -0.044 0.75 0.27 0.35 0.14)")
    best = full[0] if full else rows[0]
    A, P = best["lin"].A, np.asarray(pub["A"])
    print(f"\nbest reading: {best['convention']}, gravity {best['gravity']}, COM {best['com']}, inertia {best['inertia']}")
    print(f"  armature (rotor) inertia that would close the diagonal: J2 = {P[1, 1] - A[1, 1]:.3f}, "
          f"J4 = {P[3, 3] - A[3, 3]:.3f} kg m^2 (A24 unchanged: {A[1, 3]:.4f} against 0.27)")
    arg = a24_minus_a44_argument()
    print(f"\nA24 - A44 with link 4's inertia tensor drawn at random (20 draws): {arg['min']:.5f} .. {arg['max']:.5f}; "
          f"m4 l3 c4 cos q4 = {arg['predicted']:.5f}; published {arg['published']:.2f}")
    print(f"\n({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The robustness campaign of docs/sweep.md, timed whole: 1,000 runs x 10 s of exo4, certificates included.

Runs, in a temporary folder and with a fresh certificate cache,

    rfl-codegen sweep exo4 --controllers taylor_pd,computed_torque --uncertainty mass=0.2,payload=0.5,viscous=0.05
        --sensors exo4 --reference exo4 --samples 500 --seed 1 --out DIR

and prints its wall time (goal: 60 s on this machine), then the same campaign into another folder, whose
certificates come from the cache (the entries the first one stored are counted).  The wall time counts
everything a user waits for: the loops' build, the runs, the certificates (beside the runs), the summary
and the figure.
Run: .venv/bin/python benchmarks/sweep_campaign.py [--samples 500]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

GOAL_S = 60.0


def campaign(out: Path, samples: int, env: dict) -> tuple[float, dict]:
    cmd = [sys.executable, "-m", "rfl_codegen", "sweep", "exo4", "--controllers", "taylor_pd,computed_torque",
           "--uncertainty", "mass=0.2,payload=0.5,viscous=0.05", "--sensors", "exo4", "--reference", "exo4",
           "--samples", str(samples), "--seed", "1", "--out", str(out), "--json", "--no-progress"]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if r.returncode:
        raise SystemExit(f"sweep failed ({r.returncode}): {r.stdout[-2000:]}{r.stderr[-2000:]}")
    return wall, json.loads(r.stdout)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=500, help="samples (runs = 2 x samples; default 500)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="rfl-campaign-") as tmp:
        env = dict(os.environ, RFL_CACHE_DIR=str(Path(tmp) / "cache"))
        env.pop("RFL_NO_CACHE", None)
        load = os.getloadavg()[0]
        wall, d = campaign(Path(tmp) / "a", args.samples, env)
        stored = len(list((Path(tmp) / "cache" / "certificates").glob("*.json")))
        wall2, d2 = campaign(Path(tmp) / "b", args.samples, env)
        load2 = os.getloadavg()[0]
    runs = d["runs"]
    verdicts = ", ".join(f"{c}: {s['certificate']['verdict']}" for c, s in d["summary"].items())
    print(f"exo4 campaign, {runs} runs x 10 s (500 samples x 2 controllers, exo4 sensors, trajectory (36)), "
          f"{os.cpu_count()} cores, load average {load:.1f} at the start:")
    print(f"  with the certificates computed beside the runs: {wall:.1f} s wall (goal {GOAL_S:.0f} s: "
          f"{'met' if wall <= GOAL_S else 'NOT met'}); the runs {d['wall_time_s']:.1f} s wall, "
          f"{d['cpu_time_s']:.1f} CPU s ({1e6 * d['cpu_time_s'] / (runs * 100_000):.2f} us a step); {verdicts}")
    print(f"  repeated, with the {stored} certificate(s) the first campaign stored in the cache: {wall2:.1f} s wall "
          f"(the runs {d2['wall_time_s']:.1f} s, {d2['cpu_time_s']:.1f} CPU s); load average {load2:.1f} at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The size of a runtime-only install: a fresh virtual environment, ``pip install`` of this repository.

Makes a venv in a temporary folder, installs the committed tree (``git archive HEAD``, so what a user's
``pip install .`` of a clone gets; ``--worktree`` installs the working tree instead), and prints its
size on disk (as ``du -sm``), the number of packages and the largest ones, against the goal of 600 MB.
Then, in that venv, the runtime works without the optional extras (``plots``: matplotlib; ``control``:
python-control): ``generate`` writes a package, and ``simulate --plot`` is refused in one line naming the extra.
It downloads nothing the machine's pip configuration does not give it; it takes a few minutes.
Run: .venv/bin/python benchmarks/install_size.py [--worktree] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOAL_MB = 600


def disk_mb(path: Path) -> float:
    """Disk usage in MiB, counted as du does (allocated blocks, hard links once)."""
    seen, total = set(), 0
    for dirpath, dirnames, filenames in os.walk(path):
        for name in dirnames + filenames:
            st = os.lstat(os.path.join(dirpath, name))
            if (st.st_dev, st.st_ino) in seen:
                continue
            seen.add((st.st_dev, st.st_ino))
            total += st.st_blocks * 512
    return total / 2**20


def runtime_without_extras(venv: Path, names: set[str], tmp: Path) -> bool:
    """The optional extras are not installed, ``generate`` works without them and ``simulate --plot`` says
    which extra it needs (one line, exit 2); prints what it found, returns whether all of that holds."""
    extras = sorted(names & {"matplotlib", "control"})
    cli = str(venv / "bin" / "rfl-codegen")
    gen = subprocess.run([cli, "generate", "pendulum1", "--out", str(tmp / "gen")], capture_output=True, text=True)
    plot = subprocess.run([cli, "simulate", "pendulum1", "--t-end", "0.01", "--plot", str(tmp / "run.png")],
                          capture_output=True, text=True)
    ok_gen = gen.returncode == 0 and (tmp / "gen" / "pendulum1" / "manifest.json").exists()
    ok_plot = plot.returncode == 2 and len(plot.stderr.splitlines()) == 1 and "rfl_codegen[plots]" in plot.stderr
    print(f"optional extras installed: {', '.join(extras) or 'none'}; generate without them: "
          f"{'ok' if ok_gen else 'FAILED ' + gen.stderr[-500:]}; simulate --plot without matplotlib: "
          f"{'exit 2, ' + plot.stderr.strip() if ok_plot else 'FAILED ' + plot.stderr[-500:]}")
    return not extras and ok_gen and ok_plot


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worktree", action="store_true", help="install the working tree, not HEAD")
    ap.add_argument("--keep", help="make the venv here and keep it (default: a temporary folder)")
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="rfl-install-"))
    venv = Path(args.keep) if args.keep else tmp / "venv"
    try:
        src = ROOT
        if not args.worktree:
            src = tmp / "src"
            src.mkdir()
            archive = subprocess.run(["git", "-C", str(ROOT), "archive", "HEAD"], check=True, capture_output=True).stdout
            subprocess.run(["tar", "-x", "-C", str(src)], input=archive, check=True)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        py = venv / "bin" / "python"
        r = subprocess.run([str(py), "-m", "pip", "install", "-v", str(src)], capture_output=True, text=True)
        if r.returncode:
            print(r.stdout[-3000:], r.stderr[-3000:], sep="\n")
            return 1
        # the build backend's warnings (pip -v shows its output): e.g. setuptools' deprecated license table
        warnings = sorted({ln.strip() for ln in (r.stdout + r.stderr).splitlines()
                           if "Warning" in ln and "Location 'file://" not in ln})
        secs = time.perf_counter() - t0
        pkgs = json.loads(subprocess.run([str(py), "-m", "pip", "list", "--format=json"], check=True,
                                         capture_output=True, text=True).stdout)
        site = next((venv / "lib").glob("python3*/site-packages"))
        sizes = {}
        for entry in site.iterdir():
            key = entry.name.split(".libs")[0].split("-")[0].lower()
            sizes[key] = sizes.get(key, 0.0) + (disk_mb(entry) if entry.is_dir() else entry.stat().st_size / 2**20)
        total = disk_mb(venv)
        big = sorted(sizes.items(), key=lambda kv: -kv[1])[:10]
        print(f"runtime install of {'the working tree' if args.worktree else 'HEAD'} into a fresh venv "
              f"({sys.version.split()[0]}): {total:.0f} MB on disk, {len(pkgs)} packages, {secs:.0f} s "
              f"(goal <= {GOAL_MB} MB: {'met' if total <= GOAL_MB else 'NOT met'})")
        print("largest: " + ", ".join(f"{k} {v:.0f}" for k, v in big) + " (MB)")
        print(f"setuptools/pip warnings at install: {len(warnings)}" + "".join(f"\n  {w}" for w in warnings[:5]))
        return 0 if runtime_without_extras(venv, {p["name"].lower() for p in pkgs}, tmp) else 1
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    raise SystemExit(main())

"""Every command of the README's "Command line" block and of every ``--help`` example runs as written.

Each runs in a scratch folder that sees the repository's ``generated/`` and ``examples/`` (so relative
paths resolve as in a clone, and nothing is written into the tree), in the order written (the README's
``crosscheck build/gen/exo4`` needs its ``generate``).  Optional parts in brackets are left out.  The
few that take minutes (the orbit certificate, a 1,000-run sweep, the whole reproduction, 10 s of the
Panda) are, by default, parsed and their files checked; ``RFL_DOCS_EXAMPLES=all`` runs them too.
"""

import os
import re
import shlex
from pathlib import Path

import pytest

from rfl_codegen.cli import EXAMPLES, build_parser, main

from .conftest import need_tool

ROOT = Path(__file__).resolve().parents[1]
ALL = os.environ.get("RFL_DOCS_EXAMPLES") == "all"

# minutes each on this machine: run with RFL_DOCS_EXAMPLES=all
SLOW = (
    "analyze pendulum1 --reference setpoint:0.5 --uncertainty mass=0.2",  # 45 CPU s of interval bounds
    # the orbit certificate of the paper's run (85 CPU s): tests/test_orbit.py proves the same certificate and
    # checks it against simulation
    "analyze exo4 --reference exo4 --starts reference_t0",
    "analyze exo4 --reference exo4 --ts 1e-4",  # the sampled-data certificate on (36)
    "analyze exo4 --reference exo4 --uncertainty mass=0.2",  # not certified: the amplitude search
    "simulate examples/panda.rfl.toml",  # 10 s of a 7-joint arm in the Python loop
    "reproduce ",
    "sweep exo4 ",
)


def readme_commands() -> list[str]:
    """The README's command-line block, one command per entry, continuation lines joined, comments and
    optional ``[...]`` parts dropped."""
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Command line\n\n```\n(.*?)```", text, flags=re.S).group(1)
    joined = re.sub(r"\\\n\s*", " ", block)
    cmds = []
    for line in joined.splitlines():
        line = line.split("  #", 1)[0].strip()
        if not line.startswith("rfl-codegen "):
            continue
        while re.search(r"\[[^\[\]]*\]", line):
            line = re.sub(r"\s*\[[^\[\]]*\]", "", line)
        cmds.append(" ".join(line.split()))
    return cmds


def examples() -> list[tuple[str, str]]:
    return ([(f"README {i + 1}", c) for i, c in enumerate(readme_commands())]
            + [(f"{k} --help", v) for k, v in EXAMPLES.items()])


def test_the_readme_block_is_found_and_every_command_has_a_help_example():
    cmds = readme_commands()
    assert len(cmds) >= 14 and all(c.startswith("rfl-codegen ") for c in cmds)
    assert "rfl-codegen simulate examples/panda.rfl.toml --reference sine:0.2,3 --csv run.csv" in cmds
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert set(EXAMPLES) == set(sub.choices)


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    d = tmp_path_factory.mktemp("docs-examples")
    for name in ("generated", "examples"):
        (d / name).symlink_to(ROOT / name)
    return d


def _paths(argv: list[str]) -> list[str]:
    """The files and folders an example names (its ROBOT when it is a path, crosscheck's and check's PACKAGE)."""
    out = []
    for a in argv[1:2]:
        if "/" in a or a.endswith((".toml", ".urdf")):
            out.append(a)
    return out


@pytest.mark.parametrize("where,command", examples(), ids=[w for w, _ in examples()])
def test_example_runs_as_written(where, command, scratch, monkeypatch, capsys):
    argv = shlex.split(command)
    assert argv[0] == "rfl-codegen"
    argv = argv[1:]
    monkeypatch.chdir(scratch)
    args = build_parser().parse_args(argv)  # every example parses (SystemExit 2 otherwise)
    assert args.func is not None
    slow = any(command.startswith("rfl-codegen " + s) for s in SLOW)
    for p in _paths(argv):
        if not p.startswith("build/"):
            assert (scratch / p).exists(), f"{where}: {command}: {p} does not exist"
    if slow and not ALL:
        return
    if argv[0] in ("generate", "crosscheck", "sweep") or "--sil" in argv or "--sil-api" in argv:
        need_tool("gcc")
    if argv[0] == "crosscheck" and argv[1].startswith("build/") and not (scratch / argv[1]).exists():
        pytest.skip(f"{argv[1]} is made by the README's generate example, which did not run")
    rc = main(argv + (["--no-progress"] if "progress" in vars(args) else []))
    out = capsys.readouterr()
    assert rc == 0, f"{where}: {command}: exit {rc}\n{out.out[-2000:]}\n{out.err[-2000:]}"
    assert "Traceback" not in out.err

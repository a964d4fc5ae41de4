"""Nothing half-written: a package changes all at once (SIGKILL at every rename), leftovers are
repaired, concurrent generates are refused, figures are written atomically, and every write error
is one line with status 2."""

import fcntl
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from rfl_codegen import fsatomic, load_robot
from rfl_codegen.codegen.check import check_package, find_packages
from rfl_codegen.codegen.emit import GenOptions, generate, render_package
from rfl_codegen.control.design import make_design
from rfl_codegen.errors import RflError

from .conftest import REQUIRE

CLI = [sys.executable, "-m", "rfl_codegen"]
NEW = ["--controllers", "taylor_pd,u1", "--no-plant", "--precision", "float"]


def cli(*args, env=None):
    """The command line in a subprocess (for strace and environment switches)."""
    r = subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, env=env)
    return r.returncode, r.stdout, r.stderr


@pytest.fixture
def run(capsys):
    """The command line in this process (fast): (status, stdout, stderr)."""
    from rfl_codegen.cli import main

    def go(*args):
        capsys.readouterr()
        try:
            rc = main([str(a) for a in args])
        except SystemExit as exc:  # argparse
            rc = exc.code
        o, e = capsys.readouterr()
        return rc, o, e

    return go


def one_line_error(rc, err, needle):
    assert rc == 2, err
    assert needle in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err


def _files(d: Path) -> dict:
    return {p.name: p.read_bytes() for p in d.iterdir()} if d.is_dir() else {}


def _rendered(opts: GenOptions) -> dict:
    return render_package(make_design(load_robot("pendulum1")), opts).files


def _need_strace():
    if shutil.which("strace") is None:
        if REQUIRE:
            pytest.fail("missing tool: strace (RFL_REQUIRE_TOOLCHAINS=1)")
        pytest.skip("missing tool: strace")
    r = subprocess.run(["strace", "-f", "-qq", "-o", os.devnull, "true"], capture_output=True)
    if r.returncode != 0:
        pytest.skip("strace cannot trace here (ptrace not permitted)")


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2-exchange", "fallback"])
def test_sigkill_at_every_rename_leaves_old_or_new(tmp_path, monkeypatch, exchange):
    """strace kills generate at its K-th rename, K = 1, 2, ...: the folder holds the complete old
    package or the complete new one (``check`` agrees), and the next run cleans up."""
    _need_strace()
    old = _rendered(GenOptions(controllers=("taylor_pd",), plant=False))
    new = _rendered(GenOptions(controllers=("taylor_pd", "u1"), plant=False, precision="float"))
    monkeypatch.setenv("RFL_NO_RENAME_EXCHANGE", "0" if exchange else "1")
    design = make_design(load_robot("pendulum1"))
    out = tmp_path / "out"
    pkg = out / "pendulum1"
    seen_kill = 0
    for k in range(1, 12):
        shutil.rmtree(out, ignore_errors=True)
        generate(design, out, GenOptions(controllers=("taylor_pd",), plant=False))
        (pkg / "notes.txt").write_text("mine")
        r = subprocess.run(["strace", "-f", "-qq", "-o", os.devnull, "-e", "trace=rename,renameat,renameat2",
                            "-e", f"inject=rename,renameat,renameat2:signal=SIGKILL:when={k}",
                            *CLI, "generate", "pendulum1", "--out", str(out), *NEW], capture_output=True, text=True)
        killed = r.returncode != 0
        if not pkg.exists():
            # only the fallback has an instant without the folder; the old package waits beside it
            assert not exchange and killed, k
            olds = [p for p in fsatomic.leftovers(pkg) if fsatomic.OLD_TAG in p.name]
            assert len(olds) == 1 and {n: v for n, v in _files(olds[0]).items() if n != "notes.txt"} == old
            with pytest.raises(RflError, match="the next generate"):
                find_packages(pkg)
            fsatomic.recover_folder(pkg)
        got = _files(pkg)
        assert got.pop("notes.txt") == b"mine", k
        assert got in (old, new), f"a mix after a kill at rename {k}: {sorted(got)}"
        if not killed:
            assert got == new and not fsatomic.leftovers(pkg), k
            break
        seen_kill += 1
        problems, notes = check_package(pkg)
        assert problems == ["notes.txt: not produced by the generator"], (k, problems)
        # the next run repairs whatever was left and writes the new package
        generate(design, out, GenOptions(controllers=("taylor_pd", "u1"), plant=False, precision="float"))
        assert not fsatomic.leftovers(pkg) and _files(pkg).keys() - {"notes.txt"} == new.keys()
    else:
        pytest.fail("generate never completed")
    assert seen_kill == (1 if exchange else 2)  # one exchange, or aside + in


def test_leftover_temporaries_do_not_survive_and_check_names_them(run, tmp_path):
    design = make_design(load_robot("pendulum1"))
    _, pkg = generate(design, tmp_path)
    (pkg / ".rfl_pendulum1.h.a1b2c3d4.tmp").write_text("half")  # the per-file scheme's leftover
    (pkg / ".hidden").write_text("x")
    (pkg / "sub").mkdir()
    (pkg / "sub" / "f.c").write_text("int x;")
    stale = tmp_path / ".pendulum1.rfl-new-zzzz"
    stale.mkdir()
    (stale / "manifest.json").write_text("{}")
    problems, notes = check_package(pkg)
    assert any("temporary file" in p and ".tmp" in p for p in problems)
    assert any(p.startswith(".hidden:") for p in problems) and any(p.startswith("sub/:") for p in problems)
    assert any("interrupted generate" in n for n in notes)
    rc, out, _ = run("check", tmp_path)
    assert rc == 1 and "STALE" in out and out.count("pendulum1") >= 3  # the leftover is no package of its own
    generate(design, tmp_path)
    names = {p.name for p in pkg.iterdir()}
    assert ".rfl_pendulum1.h.a1b2c3d4.tmp" not in names and {".hidden", "sub"} <= names
    assert not stale.exists()


def test_concurrent_generate_into_one_folder_is_refused(run, tmp_path):
    generate(make_design(load_robot("pendulum1")), tmp_path, GenOptions(controllers=("taylor_pd",), plant=False))
    with open(tmp_path / ".pendulum1.lock", "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        rc, _, err = run("generate", "pendulum1", "--out", tmp_path, *NEW)
    one_line_error(rc, err, "another rfl-codegen is writing")
    assert json.loads((tmp_path / "pendulum1" / "manifest.json").read_text())["options"]["precision"] == "double"


def test_unchanged_package_is_not_rewritten(tmp_path):
    design = make_design(load_robot("pendulum1"))
    _, pkg = generate(design, tmp_path)
    ino = {p.name: p.stat().st_ino for p in pkg.iterdir()}
    generate(design, tmp_path)
    assert {p.name: p.stat().st_ino for p in pkg.iterdir()} == ino


def test_folder_where_a_package_file_belongs(run, tmp_path):
    _, pkg = generate(make_design(load_robot("pendulum1")), tmp_path)
    (pkg / "rfl_pendulum1.h").unlink()
    (pkg / "rfl_pendulum1.h").mkdir()
    problems, _ = check_package(pkg)
    assert "rfl_pendulum1.h: a folder, not the generated file" in problems
    rc, _, err = run("generate", "pendulum1", "--out", tmp_path)
    one_line_error(rc, err, "is a folder where the package's file rfl_pendulum1.h belongs")
    rc, _, err = run("generate", "pendulum1", "--out", pkg / "manifest.json")
    one_line_error(rc, err, "exists and is not a folder")


def test_read_only_package_folder(tmp_path, monkeypatch):
    _, pkg = generate(make_design(load_robot("pendulum1")), tmp_path)
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, m: False if Path(p) == pkg else real(p, m))
    with pytest.raises(RflError, match="read-only"):
        generate(make_design(load_robot("pendulum1")), tmp_path, GenOptions(precision="float"))
    monkeypatch.setattr(os, "access", lambda p, m: False if Path(p) == tmp_path else real(p, m))
    with pytest.raises(RflError, match="not writable"):
        generate(make_design(load_robot("pendulum1")), tmp_path, GenOptions(precision="float"))


NOBODY = 65534  # Debian's nobody:nogroup


def _tree(root: Path) -> dict:
    """Every entry under ``root``: (st_mode, bytes or link target), by relative path."""
    out = {}
    for dirpath, dirs, files in os.walk(root):
        for name in dirs + files:
            p = Path(dirpath) / name
            st = p.lstat()
            body = os.readlink(p) if p.is_symlink() else (p.read_bytes() if p.is_file() else None)
            out[str(p.relative_to(root))] = (st.st_mode, body)
    return out


def _as_unprivileged():
    """(prefix, as_nobody): the command prefix that runs a command so that mode bits bind it, [] when not root.
    As root (CI), util-linux's setpriv runs it as nobody; where nobody cannot reach the repo or the venv (a clone
    inside a 0700 folder, as ``mktemp -d`` makes), as root without the capabilities that bypass mode bits
    (CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH), which binds root to the owner bits of its own files."""
    if os.geteuid() != 0:
        return [], False
    if shutil.which("setpriv") is None:
        pytest.fail("missing tool: setpriv (util-linux), needed to drop root's privileges for this test")
    probe_cmd = [sys.executable, "-c", "import os, rfl_codegen.cli; print(os.geteuid())"]
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    pre = ["setpriv", f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups", "--inh-caps=-all"]
    probe = subprocess.run([*pre, *probe_cmd], capture_output=True, text=True, env=env)
    if probe.returncode == 0 and probe.stdout.split() == [str(NOBODY)]:
        return pre, True
    pre = ["setpriv", "--bounding-set=-dac_override,-dac_read_search", "--inh-caps=-all"]
    probe = subprocess.run([*pre, *probe_cmd], capture_output=True, text=True, env=env)
    assert probe.returncode == 0 and probe.stdout.split() == ["0"], (
        f"cannot run {sys.executable} with rfl_codegen without root's DAC capabilities: {probe.stderr.strip()[-300:]}")
    return pre, False


@pytest.mark.parametrize("locked", ["out", "package"])
def test_read_only_folder_cli_as_unprivileged_user(locked):
    """generate into a folder whose mode bits forbid writing it, as a user those bits bind (root runs the CLI
    as nobody): one line, status 2, and nothing changed anywhere the user could write: the package and the
    folder around it, its home and its TMPDIR hold exactly what they held before."""
    pre, as_nobody = _as_unprivileged()
    work, mpl = Path(tempfile.mkdtemp(prefix="rfl-ro-")), Path(tempfile.mkdtemp(prefix="rfl-ro-mpl-"))
    try:
        out, home, tmp = work / "out", work / "home", work / "tmp"
        for d in (out, home, tmp):
            d.mkdir()
        _, pkg = generate(make_design(load_robot("pendulum1")), out)
        (pkg / "notes.txt").write_text("mine")
        # the user owns (so may write) everything but the locked folder, which is r-x to all
        if as_nobody:
            os.chown(mpl, NOBODY, NOBODY)
            for dirpath, dirs, files in os.walk(work):
                for name in [".", *dirs, *files]:
                    os.lchown(Path(dirpath) / name, NOBODY, NOBODY)
        locked_dir = out if locked == "out" else pkg
        if as_nobody:
            for p in [locked_dir, *locked_dir.iterdir()]:
                os.lchown(p, 0, 0)
        os.chmod(locked_dir, 0o555)
        before = _tree(work)
        # matplotlib's font cache goes to a folder of its own, not watched
        env = {**os.environ, "HOME": str(home), "TMPDIR": str(tmp), "RFL_CACHE_DIR": str(tmp / "cache"),
               "MPLCONFIGDIR": str(mpl), "PYTHONDONTWRITEBYTECODE": "1"}
        r = subprocess.run([*pre, *CLI, "generate", "pendulum1", "--out", str(out), "--precision", "float"],
                           capture_output=True, text=True, env=env)
        after = _tree(work)
        assert after == before, (f"written as uid {NOBODY if as_nobody else os.geteuid()}: "
                                 f"{sorted(set(after) ^ set(before)) or [k for k in after if after[k] != before[k]]}")
        one_line_error(r.returncode, r.stderr, "not writable" if locked == "out" else "is read-only")
    finally:
        for dirpath, _dirs, _ in os.walk(work):
            os.chmod(dirpath, 0o755)
        shutil.rmtree(work, ignore_errors=True)
        shutil.rmtree(mpl, ignore_errors=True)


# ------------------------------------------------------------------ check and manifests


def test_check_without_manifest_names_it(run, tmp_path):
    _, pkg = generate(make_design(load_robot("pendulum1")), tmp_path)
    (pkg / "manifest.json").unlink()
    rc, out, err = run("check", tmp_path)
    assert rc == 1, (out, err)
    assert "manifest.json: missing" in out


@pytest.mark.parametrize("text,needle", [
    ("[]", "a JSON table is needed"),
    ("{}", "generator must be a table"),
    ("DROP_ROBOT", "robot must be a table"),
    ("ROBOT_LIST", "robot must be a table"),
    ("FUNCTIONS_LIST", "functions must be a table"),
    ("not json", "not valid JSON"),
])
@pytest.mark.parametrize("command", ["check", "crosscheck"])
def test_malformed_manifest_is_one_line(run, tmp_path, text, needle, command):
    _, pkg = generate(make_design(load_robot("pendulum1")), tmp_path, GenOptions(controllers=("taylor_pd",),
                                                                                 plant=False))
    man = json.loads((pkg / "manifest.json").read_text())
    if text == "DROP_ROBOT":
        del man["robot"]
        text = json.dumps(man)
    elif text == "ROBOT_LIST":
        man["robot"] = [man["robot"]]
        text = json.dumps(man)
    elif text == "FUNCTIONS_LIST":
        man["functions"] = list(man["functions"])
        text = json.dumps(man)
    (pkg / "manifest.json").write_text(text)
    rc, _, err = run(command, pkg)
    one_line_error(rc, err, needle)


def test_check_unloadable_spec_is_exit_2(run, tmp_path):
    _, pkg = generate(make_design(load_robot("pendulum1")), tmp_path, GenOptions(controllers=("taylor_pd",),
                                                                                 plant=False))
    bad = tmp_path / "bad.toml"
    bad.write_text("schema = [")
    rc, _, err = run("check", pkg, "--spec", bad)
    one_line_error(rc, err, "bad.toml")
    rc, _, err = run("check", pkg, "--spec", tmp_path / "none.toml")
    assert rc == 2 and len(err.strip().splitlines()) == 1


# ------------------------------------------------------------------ single files


def test_write_bytes_is_atomic_and_one_line(tmp_path):
    p = fsatomic.write_bytes(tmp_path / "a.txt", b"one")
    assert p.read_bytes() == b"one" and [q.name for q in tmp_path.iterdir()] == ["a.txt"]
    with pytest.raises(RflError, match="--out: cannot write"):
        fsatomic.write_bytes(tmp_path / "missing" / "a.txt", b"x", "--out")
    with pytest.raises(RflError, match="is a folder"):
        fsatomic.write_bytes(tmp_path, b"x")

    def boom(fh):
        fh.write(b"half")
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError):
        fsatomic.write_with(tmp_path / "a.txt", boom)
    assert (tmp_path / "a.txt").read_bytes() == b"one" and len(list(tmp_path.iterdir())) == 1

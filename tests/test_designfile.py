"""Design files (a TOML naming a robot with its chain, operating point and Lambdas) and the user cache
of lowered URDF models: same result as a fresh load, bad entries ignored and rebuilt."""

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import rfl_codegen as rfl
from rfl_codegen.model import cache
from tests.test_urdf import URDF_TREE, erd_path, write

ROOT = Path(__file__).resolve().parents[1]


def run(*args, env=None):
    r = subprocess.run([sys.executable, "-m", "rfl_codegen", *args], capture_output=True, text=True, env=env)
    return r.returncode, r.stdout, r.stderr


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    d = tmp_path / "cache"
    monkeypatch.setenv("RFL_CACHE_DIR", str(d))
    return d


def test_cache_hit_equals_a_fresh_load_and_needs_no_yourdfpy(tmp_path, cache_dir):
    from rfl_codegen.model.urdf import load_urdf_spec

    p = write(tmp_path, URDF_TREE)
    fresh = load_urdf_spec(p, tip="tool")
    first = rfl.load_spec(str(p), tip="tool")  # miss: lowers and stores
    entries = list((cache_dir / "urdf").glob("*.json"))
    assert len(entries) == 1
    second = rfl.load_spec(str(p), tip="tool")  # hit
    assert first == fresh and second == fresh and second.origin == {"format": "urdf", "base": "base", "tip": "tool"}
    # a hit imports neither yourdfpy nor the URDF module
    code = (f"import sys, rfl_codegen as r; s = r.load_spec({str(p)!r}, tip='tool'); "
            "print(s.n, 'yourdfpy' in sys.modules, 'rfl_codegen.model.urdf' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["2", "False", "False"]
    # another chain, another entry; a changed file, another key
    rfl.load_spec(str(p), tip="side")
    assert len(list((cache_dir / "urdf").glob("*.json"))) == 2
    assert cache.urdf_key(p.read_bytes(), None, "tool") != cache.urdf_key(p.read_bytes() + b" ", None, "tool")


@pytest.mark.parametrize("damage", ["truncate", "garbage", "checksum", "wrong_doc", "empty"])
def test_a_bad_cache_entry_is_ignored_and_rebuilt(tmp_path, cache_dir, damage):
    p = write(tmp_path, URDF_TREE)
    good = rfl.load_spec(str(p), tip="tool")
    (entry,) = (cache_dir / "urdf").glob("*.json")
    text = entry.read_text()
    if damage == "truncate":
        entry.write_text(text[: len(text) // 2])
    elif damage == "garbage":
        entry.write_bytes(b"\x00\xff" * 100)
    elif damage == "empty":
        entry.write_text("")
    else:
        d = json.loads(text)
        d["payload"]["doc"]["joints"][0]["mass"] = 99.0  # a different robot under the same key
        if damage == "wrong_doc":  # ... even with a matching checksum: validated, and it is a valid robot,
            d["payload"]["doc"]["joints"][0]["mass"] = "heavy"  # so make it invalid to force a rebuild
            d["checksum"] = cache._checksum(d["payload"])
        entry.write_text(json.dumps(d))
    again = rfl.load_spec(str(p), tip="tool")
    assert again == good
    assert json.loads(entry.read_text())["checksum"] == json.loads(text)["checksum"]  # rewritten whole


def test_cache_off_and_unwritable(tmp_path, monkeypatch):
    p = write(tmp_path, URDF_TREE)
    monkeypatch.setenv("RFL_NO_CACHE", "1")
    assert cache.cache_dir() is None
    assert rfl.load_spec(str(p), tip="tool").n == 2
    monkeypatch.delenv("RFL_NO_CACHE")
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("RFL_CACHE_DIR", str(blocker / "sub"))  # cannot be created: skipped silently
    assert rfl.load_spec(str(p), tip="tool").n == 2
    monkeypatch.delenv("RFL_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.cache_dir() == tmp_path / "xdg" / "rfl_codegen"


def test_cached_urdf_is_written_once_and_read_back(tmp_path, cache_dir):
    """The CLI on a URDF: the first command lowers the file into the cache, later ones read it (the entry is not
    rewritten) and answer the same.  (Its speed is a benchmark's business, not a test's: since the URDF reader is
    the project's own, lowering is already fast.)"""
    p = write(tmp_path, URDF_TREE)
    env = dict(__import__("os").environ, RFL_CACHE_DIR=str(cache_dir))
    outs, stamps = [], []
    for _ in range(2):
        rc, out, err = run("info", str(p), "--tip", "tool", "--json", env=env)
        assert rc == 0, err
        outs.append(out)
        entries = sorted(f for f in cache_dir.rglob("*") if f.is_file())
        assert entries, "the first command wrote no cache entry"
        stamps.append({f: f.stat().st_mtime_ns for f in entries})
    assert json.loads(outs[1])["n"] == 2 and outs[0] == outs[1]
    assert stamps[0] == stamps[1], "the second command rewrote the cache instead of reading it"


# ------------------------------------------------------------------ design files


def _design_file(tmp_path, text):
    d = tmp_path / "robot.rfl.toml"
    d.write_text(text)
    return d


def test_design_file_supplies_chain_point_and_lambdas(tmp_path):
    write(tmp_path, URDF_TREE)
    d = _design_file(tmp_path, 'robot = "r.urdf"\ntip = "tool"\n[configurations]\nup = [0.3, -0.2]\n'
                               '[design]\nat = "up"\nomega = [10, 20]\n')
    robot = rfl.load_robot(str(d))
    assert robot.joint_names == ["j1", "j2"] and robot.spec.source == str(d)
    assert robot.spec.origin["tip"] == "tool"
    design = rfl.make_design(robot)
    assert design.at_name == "up" and np.allclose(design.q_l, [0.3, -0.2])
    assert np.allclose(np.diag(design.lambda1), [20, 40]) and np.allclose(np.diag(design.lambda2), [100, 400])
    # values instead of a name; lambdas instead of omega
    d2 = _design_file(tmp_path, 'robot = "r.urdf"\ntip = "tool"\n[design]\nat = [0.1, 0.2]\nlambda1 = 8\n'
                                'lambda2 = [16, 25]\n')
    des = rfl.make_design(rfl.load_robot(str(d2)))
    assert np.allclose(des.q_l, [0.1, 0.2]) and np.allclose(np.diag(des.lambda2), [16, 25])
    # the design file's sha covers both files
    r1 = rfl.load_robot(str(d2)).spec.sha256
    (tmp_path / "r.urdf").write_text((tmp_path / "r.urdf").read_text() + "\n")
    assert rfl.load_robot(str(d2)).spec.sha256 != r1


@pytest.mark.parametrize("text,needle", [
    ('robot = "nope.urdf"\n', "robot: nope.urdf: file not found"),
    ('robot = "r.urdf"\ntip = "tool"\ncolour = 1\n', "colour: unknown key"),
    ('robot = "r.urdf"\ntip = "tool"\n[design]\nat = "nowhere"\n', "design.at: names no configuration"),
    ('robot = "r.urdf"\ntip = "tool"\n[design]\nat = [1, 2, 3]\n', "design.at: must have 2 elements"),
    ('robot = "r.urdf"\ntip = "tool"\n[design]\nomega = -1\n', "design.omega: must be > 0"),
    ('robot = "r.urdf"\ntip = "tool"\n[design]\nomega = 1\nlambda1 = 1\nlambda2 = 1\n', "not both"),
    ('robot = "r.urdf"\ntip = "tool"\n[design]\nlambda1 = 1\n', "lambda1 and lambda2 go together"),
    ('robot = "exo4"\ntip = "x"\n', "tip: base/tip select a chain of a URDF file"),
    ('robot = "again.rfl.toml"\n', "not another design file"),
])
def test_design_file_errors_name_the_file_and_key(tmp_path, text, needle):
    write(tmp_path, URDF_TREE)
    (tmp_path / "again.rfl.toml").write_text('robot = "exo4"\n')
    d = _design_file(tmp_path, text)
    rc, out, err = run("gains", str(d))
    assert rc == 2 and needle in err, err
    assert len(err.strip().splitlines()) == 1


def test_design_file_on_a_bundled_robot_and_flags_override(tmp_path):
    d = _design_file(tmp_path, 'robot = "pendulum1"\n[design]\nat = [0.5]\nomega = 10\n')
    rc, out, err = run("gains", str(d), "--json")
    assert rc == 0, err
    g = json.loads(out)
    assert g["lambda1"] == [[20.0]] and g["lambda2"] == [[100.0]]
    rc, out, err = run("gains", str(d), "--omega", "5", "--json")
    assert json.loads(out)["lambda2"] == [[25.0]]


def _doc_toml_block(md: Path, heading: str) -> str:
    text = md.read_text()
    section = text[text.index(heading):]
    return re.search(r"```toml\n(.*?)```", section, flags=re.S).group(1)


def test_docs_design_file_example(tmp_path):
    """The design file of docs/urdf.md, next to the example-robot-data Panda: every command takes it."""
    panda = erd_path("panda_description/urdf/panda.urdf")
    (tmp_path / "panda.urdf").write_bytes(panda.read_bytes())
    d = tmp_path / "panda.rfl.toml"
    d.write_text(_doc_toml_block(ROOT / "docs" / "urdf.md", "## Design files"))
    robot = rfl.load_robot(str(d))
    assert robot.n == 7 and robot.spec.origin["tip"] == "panda_hand"
    rc, out, err = run("gains", str(d), "--json")
    assert rc == 0, err
    assert len(json.loads(out)["Kp"]) == 7
    out_dir = tmp_path / "gen"
    rc, out, err = run("generate", str(d), "--out", str(out_dir), "--no-plant", "--controllers", "taylor_pd",
                       "--json")
    assert rc == 0, err
    man = json.loads((out_dir / "panda" / "manifest.json").read_text())
    assert man["robot"]["source"] == "../../panda.rfl.toml" and man["options"]["at"] is None
    rc, out, err = run("check", str(out_dir), "--json")
    assert rc == 0 and json.loads(out)["stale"] is False, out + err
    rc, out, err = run("simulate", str(d), "--reference", "sine", "--t-end", "0.2", "--json", "--series-dt", "0.1")
    assert rc == 0, err
    assert json.loads(out)["joints"][0] == "panda_joint1"

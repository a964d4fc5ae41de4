"""Progress off a terminal: a plain line every RFL_PROGRESS_EVERY seconds (10 by default), nothing for short
work, nothing at all under --no-progress (flag False)."""

import time

from rfl_codegen import progress


def test_lines_off_a_terminal(capsys, monkeypatch):
    monkeypatch.setenv("RFL_PROGRESS_EVERY", "0.05")
    b = progress.bar(10, "sweep exo4", "run", None)  # capsys: stderr is not a terminal
    for _ in range(10):
        time.sleep(0.03)
        b.update(1)
    b.close()
    lines = capsys.readouterr().err.splitlines()
    assert 2 <= len(lines) <= 11, lines  # at most one a step (10) and the last
    assert lines[0].startswith("sweep exo4: ") and "/10 run (" in lines[0] and "s elapsed" in lines[0]
    assert "s left" in lines[0]
    assert lines[-1].startswith("sweep exo4: 10/10 run (100%)") and lines[-1].endswith(", done")
    counts = [int(x.split(": ")[1].split("/")[0]) for x in lines]
    assert counts == sorted(counts)


def test_short_work_and_no_progress_print_nothing(capsys, monkeypatch):
    b = progress.bar(5, "simulate", "period", None)  # the default 10 s: nothing for a short job
    b.update(5)
    b.close()
    monkeypatch.setenv("RFL_PROGRESS_EVERY", "0.01")
    b = progress.bar(5, "simulate", "period", False)
    for _ in range(5):
        time.sleep(0.02)
        b.update(1)
    b.close()
    assert capsys.readouterr().err == ""


def test_ambient_lines_count_fractions(capsys, monkeypatch):
    monkeypatch.setenv("RFL_PROGRESS_EVERY", "0.02")
    with progress.ambient(2, "reproduce", "run", None):
        for _ in range(4):
            time.sleep(0.03)
            progress.advance(0.5)
    err = capsys.readouterr().err.splitlines()
    assert err and err[-1].startswith("reproduce: 2/2 run (100%)") and "1.5/2 run" in "\n".join(err)

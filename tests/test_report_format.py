"""Text and figures a user reads (issue 22): eigenvalues without rounding noise, matrices aligned to the joint
names, residue printed as 0, a limits legend only where a limit is drawn."""

import numpy as np

import rfl_codegen as rfl
from rfl_codegen.report.format import describe_reference, eigenvalues, matrix


def test_eigenvalues_drop_rounding_and_pair_conjugates():
    # a double root as LAPACK returns it, split by ~1e-7; a true complex pair; a real one
    A = np.array([[0.0, 1.0], [-100.0, -20.0]])  # (s + 10)^2
    ev = np.linalg.eigvals(A + 1e-14 * np.array([[0, 0], [1, 0]]))
    assert eigenvalues(ev) == "-10, -10"
    assert eigenvalues([-3 + 4j, -3 - 4j, -2.0]) == "-3 +- 4j, -2"
    assert eigenvalues([-1 + 1e-3j]) == "-1+0.001j"  # not a conjugate pair, and not rounding: kept


def test_matrix_rows_are_as_wide_as_the_longest_name_and_residue_is_zero():
    text = matrix("G(q)", [2.2e-16, -4.00026, 22.0222], "N m", labels=["j1", "panda_joint2", "j3"]).splitlines()
    assert text[0] == "G(q)  [N m]"
    rows = text[1:]
    assert len({r.index("[") for r in rows}) == 1  # aligned, whatever the names' lengths
    assert rows[0].split("[")[1].split("]")[0].split() == ["0", "-4.00026", "22.0222"]
    # a small entry that is not residue stays
    assert "1e-06" in matrix("x", [1e-6, 1.0])


def test_describe_reference():
    assert describe_reference("setpoint:0.0,1.6707963267948966") == "setpoint:0,1.671"
    assert describe_reference("setpoint") == "setpoint (pi/4 on every joint)"
    assert describe_reference("exo4") == "exo4"


def test_limits_legend_only_where_a_limit_is_drawn(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rfl_codegen.report import plots
    from rfl_codegen.report.reproduce import Run

    robot = rfl.load_robot("pendulum1")
    figs = []
    monkeypatch.setattr(plt, "close", lambda fig: figs.append(fig))
    run = rfl.simulate(rfl.make_design(robot), "taylor_pd", "sine:0.01,2", 0.2)  # torques far from the limits
    plots.plot_runs(tmp_path / "a.png", [Run("taylor_pd", run)], "t", panels=("e", "tau"))
    run2 = rfl.simulate(rfl.make_design(robot), "taylor_pd", "sine:2.5,0.5", 0.2)  # at the torque limit
    plots.plot_runs(tmp_path / "b.png", [Run("taylor_pd", run2)], "t", panels=("e", "tau"))
    far, near = ([t.get_text() for t in f.legends[0].get_texts()] for f in figs)
    drawn = [ln for ln in figs[1].axes[1].get_lines() if ln.get_gid() == plots.LIMIT_GID]
    assert "limits" not in far and drawn and "limits" in near

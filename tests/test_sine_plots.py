"""The generic `sine` reference (any n, around the operating point, closed form for the certificate) and
the shared figures (joint names, error and torque panels with limits, legend clear of the title)."""

import casadi as ca
import numpy as np
import pytest

import rfl_codegen as rfl
from rfl_codegen.errors import DesignError
from rfl_codegen.sim.references import make_reference, parse_sine, symbolic_reference


def test_sine_is_around_q_l_with_exact_derivatives():
    q_l = np.array([0.1, -0.4, 1.0])
    t = np.linspace(0, 3, 3001)
    r = make_reference("sine:0.3,1.5", t, 3, "arm", q_l=q_l)
    w = 2 * np.pi / 1.5
    assert np.allclose(r.q_d, q_l + 0.3 * np.sin(w * t)[:, None])
    assert np.allclose(r.dq_d, np.gradient(r.q_d, t, axis=0), atol=2e-4)
    assert np.allclose(r.ddq_d, -w * w * (r.q_d - q_l))
    assert make_reference("sine", t, 3, q_l=q_l).name == "sine:0.1,4"
    assert parse_sine("sine:0.2") == (0.2, 4.0)


@pytest.mark.parametrize("spec,needle", [("sine:x", "bad numbers"), ("sine:1,2,3", "3 values"),
                                         ("sine:-1", "amplitude"), ("sine:0.1,0", "period")])
def test_sine_errors(spec, needle):
    with pytest.raises(DesignError, match=needle):
        make_reference(spec, np.zeros(2), 2, q_l=[0, 0])
    with pytest.raises(DesignError, match="operating point"):
        make_reference("sine", np.zeros(2), 2)


def test_sine_closed_form_matches_the_samples():
    q_l = [0.0, np.pi / 2 + 0.1, 0.0, 0.1]
    sref = symbolic_reference("sine:0.25,3", 4, "exo4", q_l=q_l)
    assert sref.period == 3.0 and sref.name == "sine:0.25,3"
    t = np.linspace(0, 6, 61)
    r = make_reference("sine:0.25,3", t, 4, "exo4", q_l=q_l)
    f = sref.f.map(t.size)
    q, dq, ddq = (np.array(x).T for x in f(ca.DM(t).T))
    assert np.allclose(q, r.q_d) and np.allclose(dq, r.dq_d) and np.allclose(ddq, r.ddq_d)
    assert symbolic_reference("sine:0", 4, q_l=q_l).period is None  # amplitude 0: a constant


def test_sine_fits_a_seven_joint_arm_and_tracks(tmp_path, monkeypatch):
    """The Panda-sized case of the issue: n = 7, from the reference's start, with a plot a user would keep."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rfl_codegen.model.random import random_spec
    from rfl_codegen.model.robot import Robot
    from rfl_codegen.report.plots import plot_runs
    from rfl_codegen.report.reproduce import Run

    robot = Robot(random_spec(7, seed=3))
    design = rfl.make_design(robot, omega=20)
    res = [rfl.simulate(design, c, "sine:0.1,2", 0.5) for c in ("taylor_pd", "u1")]
    assert np.max(np.abs(res[0].e)) < 0.05 and res[0].e.shape == (5000, 7)
    png = tmp_path / "arm7.png"
    figs = []
    monkeypatch.setattr(plt, "close", lambda fig: figs.append(fig))
    plot_runs(png, [Run("Taylor-PD (8)", res[0]), Run("u1", res[1])], "a 7-joint arm on sine:0.1,2")
    (fig,) = figs
    # one row of panels per joint, each named, with both runs drawn on the error panels
    rows = [ax.get_ylabel().split("\n")[0] for ax in fig.axes[:21:3]]
    assert rows == robot.joint_names, rows
    assert all(len(ax.get_lines()) >= 2 for ax in fig.axes[1:21:3])
    assert png.stat().st_size > 0


def test_plot_layout_names_joints_and_keeps_legend_clear(tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rfl_codegen.report import plots
    from rfl_codegen.report.reproduce import Run

    robot = rfl.load_robot("exo4")
    run = rfl.simulate(rfl.make_design(robot), "taylor_pd", "sine", 0.2)
    figs = []
    monkeypatch.setattr(plt, "close", lambda fig: figs.append(fig))
    plots.plot_runs(tmp_path / "a.png", [Run("taylor_pd", run)], "exo4 on sine")
    (fig,) = figs
    axes = np.array(fig.axes[:12]).reshape(4, 3)
    assert [ax.get_ylabel().split("\n")[0] for ax in axes[:, 0]] == robot.joint_names
    assert all(ax.get_ylabel().split("\n")[1] == "[rad]" for ax in axes[:, 0])
    assert [ax.get_title() for ax in axes[0]] == ["position q and reference q_d", "error e = q_d - q",
                                                   "applied torque tau"]
    # torque limits on every torque panel (the exo4 spec has them): drawn, or written when off scale
    for j, ax in enumerate(axes[:, 2]):
        drawn = {round(float(line.get_ydata()[0]), 3) for line in ax.get_lines() if line.get_linestyle() == "--"}
        written = ax.get_ylabel()
        lim = robot.spec.joints[j].limits.torque
        for v in lim:
            assert round(v, 3) in drawn or f"{abs(v):.4g} off scale" in written, (j, v, drawn, written)
    # the legend sits below every panel and the title above: no overlap for any n
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    leg = fig.legends[0].get_window_extent(r)
    title = fig._suptitle.get_window_extent(r)
    panels = [ax.get_tightbbox(r) for ax in fig.axes]
    assert all(leg.y1 <= p.y0 + 1 for p in panels) and all(title.y0 >= p.y1 - 1 for p in panels)


def test_bars_name_the_joints(tmp_path):
    from rfl_codegen.report.plots import plot_bars

    plot_bars(tmp_path / "b.png", ["u1", "u2"], [[1, 2, 3], [2, 3, 4]], "bars", joint_names=["a", "b", "c"])
    assert (tmp_path / "b.png").stat().st_size > 5000

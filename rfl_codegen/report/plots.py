"""Figures of closed-loop runs, shared by ``simulate --plot`` and ``reproduce``.

:func:`plot_runs` draws one row per joint (named by the robot's joint names,
with units by joint type) and three columns: position against the reference
(with the position limits), tracking error, and applied torque (with the
torque limits); a limit far from the data is written under the axis label
instead of drawn, so that it does not squash the data to a line.  The legend sits below the panels and the
title above them, so neither covers data or the other, for any number of
joints.  :func:`plot_bars` draws one group of bars per joint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PANELS = ("q", "e", "tau")
LIMIT_GID = "rfl-limit"  # the dashed limit lines (the legend's "limits" entry only when one is drawn)
_PANEL_TITLE = {"q": "position q and reference q_d", "e": "error e = q_d - q", "tau": "applied torque tau"}


@dataclass
class JointInfo:
    """What a figure needs to know about the joints: names, units, limits (None where there are none)."""

    names: list[str]
    prismatic: list[bool]
    position: list[tuple[float, float] | None]
    torque: list[tuple[float, float] | None]

    @classmethod
    def of(cls, robot=None, n: int | None = None) -> JointInfo:
        """From a :class:`~rfl_codegen.model.robot.Robot`, or ``q1..qn`` with no limits."""
        if robot is None:
            return cls([f"q{j + 1}" for j in range(n)], [False] * n, [None] * n, [None] * n)
        js = robot.spec.joints
        return cls([j.name for j in js], [j.type == "prismatic" for j in js], [j.limits.position for j in js],
                   [j.limits.torque for j in js])

    def unit(self, j: int, what: str) -> str:
        if what == "tau":
            return "N" if self.prismatic[j] else "N m"
        return "m" if self.prismatic[j] else "rad"


PLOTS_EXTRA = "pip install 'rfl_codegen[plots]'"  # matplotlib is an optional extra, imported only to draw


def require_matplotlib(what: str) -> None:
    """RflError naming ``what`` (e.g. ``"--plot"``) and the extra to install when matplotlib is not installed:
    the CLI calls it before any work, so a missing extra costs one line, not a run and a traceback."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        from ..errors import RflError

        raise RflError(f"{what} needs matplotlib, which is not installed: {PLOTS_EXTRA}") from None


def pyplot(what: str = "a figure"):
    require_matplotlib(what)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _limit_lines(ax, lim, data_lo: float, data_hi: float) -> str:
    """Dashed red lines at the limits near the data; the limits far off (they would squash the data
    to a line) are returned as text for the axis label instead."""
    if lim is None:
        return ""
    span = max(data_hi - data_lo, 1e-3 * max(abs(data_lo), abs(data_hi), 1e-9))
    off = []
    for v in lim:
        if data_lo - 1.0 * span <= v <= data_hi + 1.0 * span:
            ax.axhline(v, color="tab:red", ls="--", lw=0.9, alpha=0.8, gid=LIMIT_GID)
        else:
            off.append(v)
    if not off:
        return ""
    if len(off) == 2 and off[0] == -off[1]:
        return f"limits \u00b1{abs(off[0]):.4g} off scale"
    return "limit " + ", ".join(f"{v:.4g}" for v in off) + " off scale"


def plot_runs(path, runs, title: str, robot=None, joints=None, panels=PANELS, dpi: int = 110) -> None:
    """Write a PNG of one or more runs of the same robot on the same reference.

    Parameters
    ----------
    path : str or Path
        Output file.
    runs : sequence
        Objects with ``label`` and ``result`` (a :class:`~rfl_codegen.sim.simulate.SimResult`).
    title : str
        Figure title.
    robot : Robot, optional
        For joint names, units and limits; default the first run's ``result.plant``, else ``q1..qn``.
    joints : sequence of int, optional
        Which joints to draw (default all).
    panels : sequence of str
        Columns, from ``"q"``, ``"e"``, ``"tau"``.
    dpi : int
    """
    plt = pyplot()
    r0 = runs[0].result
    n = r0.q.shape[1]
    info = JointInfo.of(robot if robot is not None else getattr(r0, "plant", None), n)
    joints = list(range(n)) if joints is None else list(joints)
    panels = tuple(panels)
    ncol = len(panels)
    fig, axes = plt.subplots(len(joints), ncol, figsize=(4.2 * ncol + 0.6, 1.75 * len(joints) + 1.6),
                             sharex=True, squeeze=False)
    for row, j in enumerate(joints):
        for col, what in enumerate(panels):
            ax = axes[row, col]
            if what == "q":
                ax.plot(r0.t, r0.q_d[:, j], "k-", lw=1.6, label="reference q_d")
                for run in runs:
                    ax.plot(run.result.t, run.result.q[:, j], lw=0.9, label=run.label)
                seen = [r0.q_d[:, j]] + [r.result.q[:, j] for r in runs]
                lo, hi = min(float(np.min(v)) for v in seen), max(float(np.max(v)) for v in seen)
                note = _limit_lines(ax, info.position[j], lo, hi)
            elif what == "e":
                note = ""
                for run in runs:
                    ax.plot(run.result.t, run.result.e[:, j], lw=0.9)
                ax.axhline(0.0, color="k", lw=0.5)
            elif what == "tau":
                for run in runs:
                    ax.plot(run.result.t, run.result.tau[:, j], lw=0.9)
                lo = min(float(np.min(r.result.tau[:, j])) for r in runs)
                hi = max(float(np.max(r.result.tau[:, j])) for r in runs)
                note = _limit_lines(ax, info.torque[j], lo, hi)
            else:
                raise ValueError(f"unknown panel {what!r} (use {', '.join(PANELS)})")
            unit = f"[{info.unit(j, what)}]" + (f"\n{note}" if note else "")
            ax.set_ylabel(f"{info.names[j]}\n{unit}" if col == 0 else unit, fontsize=8 if not note else 7)
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
            if row == 0:
                ax.set_title(_PANEL_TITLE[what], fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]", fontsize=8)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    if "q" not in panels:  # the other panels have no reference line: label the runs there
        handles, labels = axes[0, 0].get_lines()[: len(runs)], [r.label for r in runs]  # not the zero/limit lines
    if any(ln.get_gid() == LIMIT_GID for ax in axes.flat for ln in ax.get_lines()):
        from matplotlib.lines import Line2D

        handles = list(handles) + [Line2D([], [], color="tab:red", ls="--", lw=0.9)]
        labels = list(labels) + ["limits"]
    fig.suptitle(title, fontsize=10)
    # legend in its own strip below the panels, title in its own strip above: no collisions for any n
    leg_rows = (len(labels) + 2) // 3
    bottom = (0.25 + 0.22 * leg_rows) / fig.get_figheight()
    fig.legend(handles, labels, loc="lower center", ncol=min(3, len(labels)), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, bottom, 1, 1 - 0.45 / fig.get_figheight()))
    from ..fsatomic import savefig  # atomic: a temporary file renamed over the figure

    savefig(fig, path, "write", dpi=dpi)
    plt.close(fig)


def plot_bars(path, labels, values, title: str, joint_names=None, ylabel: str = "mean |tau| [N m]",
              dpi: int = 110) -> None:
    """Write a PNG of one group of bars per joint, one bar per label.

    Parameters
    ----------
    path : str or Path
    labels : sequence of str
        One per row of ``values`` (e.g. controllers).
    values : array_like
        (len(labels), n).
    title : str
    joint_names : sequence of str, optional
        Tick labels (default ``joint 1..n``).
    ylabel : str
    dpi : int
    """
    plt = pyplot()
    values = np.asarray(values, dtype=float)
    n = values.shape[1]
    names = list(joint_names) if joint_names is not None else [f"joint {j + 1}" for j in range(n)]
    x = np.arange(n)
    w = 0.8 / len(labels)
    fig, ax = plt.subplots(figsize=(max(7.0, 1.1 * n + 2), 3.4 + 0.22 * ((len(labels) + 1) // 2)))
    for i, lab in enumerate(labels):
        ax.bar(x + i * w, values[i], w, label=lab)
    ax.set_xticks(x + 0.4 - w / 2, names, fontsize=8, rotation=20 if n > 5 else 0)
    ax.set_ylabel(ylabel)
    ax.grid(axis="y", alpha=0.3)
    ax.set_title(title, fontsize=10)  # one panel, legend below it: the title collides with nothing
    rows = (len(labels) + 1) // 2
    fig.legend(*ax.get_legend_handles_labels(), loc="lower center", ncol=2, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, (0.2 + 0.2 * rows) / fig.get_figheight(), 1, 1))
    from ..fsatomic import savefig  # atomic: a temporary file renamed over the figure

    savefig(fig, path, "write", dpi=dpi)
    plt.close(fig)


__all__ = ["PANELS", "PLOTS_EXTRA", "JointInfo", "plot_bars", "plot_runs", "pyplot", "require_matplotlib"]

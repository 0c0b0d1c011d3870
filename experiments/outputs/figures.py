"""``figure.png``: the paper's eight panels for one run (docs/outputs.md, "figure.png")."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from experiments.loop import COLUMNS, SimResult

#: At most this many samples per curve: the figure is about 500 px wide per panel, and
#: drawing every 1 kHz sample of a long run costs seconds for nothing visible.
MAX_POINTS = 4000


def plot_run(path: Path, result: SimResult, run: int = 0) -> None:
    """Write the eight-panel figure of one run to ``path`` (PNG)."""
    rec = result.records[run]
    col = {name: rec[:, i] for i, name in enumerate(COLUMNS)}
    s = result.scenario
    t = col["t"]
    events = s.selected_condition().event_times()

    # Headless: a bare Agg figure, no pyplot state, no window. A fixed grid layout (the panels
    # never change) instead of constrained layout, which costs more than the drawing.
    fig = Figure(figsize=(12, 13))
    FigureCanvasAgg(fig)
    axes = fig.subplots(4, 2)
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.04, top=0.935, hspace=0.42, wspace=0.22)
    fig.suptitle(f"{s.name}: controller {s.controller}, condition {s.condition}, seed "
                 f"{result.seeds[run]}", fontsize=13)
    ax = axes[0, 0]
    stride = max(len(t) // MAX_POINTS, 1)
    ax.plot(col["x_r"][::stride], col["y_r"][::stride], "k--", lw=1.2, label="reference")
    ax.plot(col["x"][::stride], col["y"][::stride], "C0", lw=1.2, label="robot")
    ax.plot(col["x"][0], col["y"][0], "o", color="C0", ms=5, label="robot start")
    ax.set(title="(a) trajectory", xlabel="x (m)", ylabel="y (m)", aspect="equal")
    ax.legend(loc="best", fontsize=8)

    def series(ax, title, ylabel, curves):
        for y, label, style in curves:
            ax.plot(*min_max_decimate(t, y, MAX_POINTS // 2), style, lw=1.0, label=label)
        for te in events:
            ax.axvline(te, color="grey", lw=0.8, ls=":")
        ax.set(title=title, xlabel="t (s)", ylabel=ylabel)
        ax.grid(alpha=0.3)
        if len(curves) > 1:
            ax.legend(loc="best", fontsize=8)

    series(axes[0, 1], "(b) x error", "x_r - x (m)", [(col["x_r"] - col["x"], "x error", "C0")])
    series(axes[1, 0], "(c) y error", "y_r - y (m)", [(col["y_r"] - col["y"], "y error", "C0")])
    series(axes[1, 1], "(d) heading error", "e3 (deg)",
           [(np.degrees(col["e3"]), "heading error", "C0")])
    series(axes[2, 0], "(e) linear velocity", "v (m/s)",
           [(col["v"], "v (robot)", "C0"), (col["v_c"], "v_c (command)", "C1--")])
    series(axes[2, 1], "(f) angular velocity", "omega (rad/s)",
           [(col["omega"], "omega (robot)", "C0"), (col["omega_c"], "omega_c (command)", "C1--")])
    series(axes[3, 0], "(g) adaptive gains", "c (nu' units)",
           [(col["c1"], "c1 (v channel)", "C0"), (col["c2"], "c2 (omega channel)", "C1")])
    series(axes[3, 1], "(h) control torques", "tau (N m)",
           [(col["tau_r"], "tau right", "C0"), (col["tau_l"], "tau left", "C1")])
    fig.savefig(path, dpi=100)


def min_max_decimate(t: np.ndarray, y: np.ndarray, blocks: int):
    """A curve reduced to at most 2 * blocks points keeping each block's minimum and maximum
    (in time order), so short peaks such as torque spikes stay visible. Returns (t, y)."""
    n = len(t)
    size = int(np.ceil(n / blocks))
    if size <= 2:
        return t, y
    m = (n // size) * size
    tb, yb = t[:m].reshape(-1, size), y[:m].reshape(-1, size)
    i_lo, i_hi = yb.argmin(axis=1), yb.argmax(axis=1)
    first, second = np.minimum(i_lo, i_hi), np.maximum(i_lo, i_hi)
    rows = np.arange(len(tb))
    t2 = np.column_stack([tb[rows, first], tb[rows, second]]).ravel()
    y2 = np.column_stack([yb[rows, first], yb[rows, second]]).ravel()
    return np.concatenate([t2, t[m:]]), np.concatenate([y2, y[m:]])

"""PNG of one trial: module and CoM paths in the arena, with the scenario's lines."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.patches import Circle, Rectangle

from kilotwin.twin.figure import (
    COM_RGB,
    EVENT_RGB,
    FINISH_RGB,
    MODULE_PATH_RGB,
    REFERENCE_RGB,
    START_RGB,
    new_figure,
    save,
)
from kilotwin.twin.scenario import Scenario


def plot_trial(
    traj: dict[str, np.ndarray], scenario: Scenario, path: Path, title: str = ""
) -> None:
    """Draw every module's path (thin), the CoM path (thick), start/end shapes and lines,
    in twin/figure.py's palette (the viewer's colours), every mark named in the legend."""
    size = scenario.arena.size_m
    fig, ax = new_figure(6, 6)
    ax.add_patch(Rectangle((0, 0), size, size, fill=False, lw=2, color="0.3"))
    x, y = traj["x_m"], traj["y_m"]
    for m in range(x.shape[1]):
        ax.plot(
            x[:, m], y[:, m], lw=0.4, color=MODULE_PATH_RGB, label=None if m else "module paths"
        )
    ax.plot(x.mean(axis=1), y.mean(axis=1), lw=2, color=COM_RGB, label="CoM")
    for k, style, word in ((0, "o", "modules at the start"), (-1, "s", "modules at the end")):
        if len(x):
            ax.plot(x[k], y[k], style, ms=3, color="k", ls="none", label=word)
    success = scenario.success
    if success.kind == "cross_x":
        ax.axvline(success.x_m, ls="--", color=FINISH_RGB, label="finish line")
        ax.axvline(scenario.start.com_xy_m[0], ls=":", color=START_RGB, label="start line")
        ax.plot(
            success.x_m,
            success.target_y_m,
            "+",
            ms=9,
            mew=2,
            color=REFERENCE_RGB,
            ls="none",
            label="target point",
        )
    path_cfg = scenario.overhead.path
    if path_cfg.kind == "circle":
        ax.add_patch(
            Circle(
                path_cfg.point_m,
                path_cfg.radius_m,
                fill=False,
                ls="--",
                color=REFERENCE_RGB,
                label="reference path",
            )
        )
    elif path_cfg.kind == "line":
        from kilotwin.twin.view.scene import path_polyline_m  # (MuJoCo: only for a line)

        pts = path_polyline_m(path_cfg, size)
        if len(pts):
            ax.plot(
                pts[:, 0], pts[:, 1], ls="--", color=REFERENCE_RGB, lw=0.8, label="reference path"
            )
    for k, event in enumerate(scenario.overhead.events):
        if event.quantity in ("front_x_m", "com_x_m"):
            ax.axvline(
                event.above,
                ls="-.",
                color=EVENT_RGB,
                lw=0.8,
                label="ARK trigger" if k == 0 else None,
            )
    ax.set_xlim(-0.05, size + 0.05)
    ax.set_ylim(-0.05, size + 0.05)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{scenario.name} {scenario.lattice.rows}x{scenario.lattice.cols}")
    ax.legend(loc="upper left", fontsize=7)
    save(fig, path)

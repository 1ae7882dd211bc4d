"""Figures of a reproduction from its records and trajectories (PNG and SVG, no pyplot).

Every figure is computed from the trials on disk; a figure whose data are missing (no
successful trial, say) is still drawn, with the gap stated in its title.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from kilotwin.analysis.reproduce import results
from kilotwin.analysis.reproduce.trials import PROTOCOLS
from kilotwin.twin.measures import com_path, windowed_speed_m_s
from kilotwin.twin.scenario import Scenario

FIGURES_DIR = "figures"
SUCCESS_COLOUR, FAILURE_COLOUR = "tab:green", "tab:red"


@dataclass(frozen=True)
class FigureFile:
    """One written figure: its name, a caption, and the PNG and SVG paths."""

    name: str
    caption: str
    png: Path
    svg: Path


def _save(fig: Figure, out_dir: Path, name: str, caption: str) -> FigureFile:
    folder = out_dir / FIGURES_DIR
    folder.mkdir(parents=True, exist_ok=True)
    png, svg = folder / f"{name}.png", folder / f"{name}.svg"
    fig.savefig(png, dpi=120)
    fig.savefig(svg)
    return FigureFile(name, caption, png, svg)


def _scenario(record: dict) -> Scenario:
    return PROTOCOLS[record["experiment"]].scenario(record["rows"], record["cols"])


def _arena(ax: Axes, scenario: Scenario) -> None:
    size = scenario.arena.size_m
    ax.add_patch(Rectangle((0, 0), size, size, fill=False, lw=1.5, color="0.3"))
    ax.set_xlim(-0.05, size + 0.05)
    ax.set_ylim(-0.05, size + 0.05)
    ax.set_aspect("equal")


def _sizes(records: Sequence[dict]) -> list[str]:
    return sorted({r["size"] for r in records}, key=lambda s: tuple(int(p) for p in s.split("x")))


def _colour(record: dict) -> str:
    return SUCCESS_COLOUR if record["success"] else FAILURE_COLOUR


def _legend_handles(ax: Axes) -> None:
    ax.plot([], [], color=SUCCESS_COLOUR, label="success")
    ax.plot([], [], color=FAILURE_COLOUR, label="failure")


def straight_figures(
    out_dir: Path, records: Sequence[dict], load: Callable[[str], dict]
) -> list[FigureFile]:
    """Spec 3.1: CoM paths by size, lateral deviation, speed and final distortion vs size."""
    sizes = _sizes(records)
    by_size = {s: [r for r in records if r["size"] == s] for s in sizes}
    out = [_straight_paths(out_dir, by_size, load)]
    xs = np.arange(len(sizes))
    rng = np.random.default_rng(0)  # horizontal jitter of the dots only

    def scatter(column: str, scale: float, ylabel: str, caption: str) -> FigureFile:
        fig = Figure(figsize=(6.5, 4))
        ax = fig.add_subplot()
        top = 0.0
        for x, size in zip(xs, sizes, strict=True):
            for r in by_size[size]:
                value = r[column]
                if value is None or (column == "lateral_deviation_m" and not r["success"]):
                    continue
                marker = "o" if r["success"] else "x"
                ax.plot(x + rng.uniform(-0.15, 0.15), scale * value, marker, color=_colour(r))
                top = max(top, scale * value)
            vals = [scale * r[column] for r in by_size[size] if r[column] is not None]
            if column == "lateral_deviation_m":
                vals = [scale * r[column] for r in by_size[size] if r["success"]]
            if vals:
                ax.hlines(np.mean(vals), x - 0.3, x + 0.3, color="k", lw=1.5)
        if column == "lateral_deviation_m":
            for x, size in zip(xs, sizes, strict=True):
                failed = sum(not r["success"] for r in by_size[size])
                ax.annotate(
                    f"{failed} failed",
                    (x, 1.0),
                    xycoords=("data", "axes fraction"),
                    xytext=(0, -12),
                    textcoords="offset points",
                    ha="center",
                    fontsize=8,
                    color=FAILURE_COLOUR if failed else "0.4",
                )
            ax.set_ylim(0, max(top * 1.25, 1.0))
        ax.plot([], [], "o", color=SUCCESS_COLOUR, label="success")
        if column != "lateral_deviation_m":
            ax.plot([], [], "x", color=FAILURE_COLOUR, label="failure")
        ax.plot([], [], "-", color="k", label="mean")
        ax.legend(fontsize=8, loc="lower right")
        ax.set_xticks(xs, sizes)
        ax.set_xlim(-0.5, len(sizes) - 0.5)
        ax.set_xlabel("robot size")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        return _save(fig, out_dir, f"straight_{column}", caption)

    out.append(
        scatter(
            "lateral_deviation_m",
            100.0,
            "lateral deviation at the finish line (cm)",
            "Lateral deviation of the CoM from the target point at the finish line, successful "
            "trials (dots, bar = mean); failed trials counted on top.",
        )
    )
    out.append(
        scatter(
            "speed_m_s",
            100.0,
            "mean speed (cm/s)",
            "Mean speed (sum of 1 s CoM displacements / trial duration) by size; "
            "o = success, x = failure.",
        )
    )
    out.append(
        scatter(
            "distortion_deg",
            1.0,
            "final distortion (deg)",
            "Shape distortion at the end of each trial (RMS deviation of the link angles "
            "from 90 deg); o = success, x = failure; a 1x1 robot has none.",
        )
    )
    return out


def _straight_paths(out_dir: Path, by_size: dict, load: Callable[[str], dict]) -> FigureFile:
    n = len(by_size)
    ncols = min(4, n)
    nrows = math.ceil(n / ncols)
    fig = Figure(figsize=(3.2 * ncols, 3.3 * nrows))
    for k, (size, recs) in enumerate(by_size.items()):
        ax = fig.add_subplot(nrows, ncols, k + 1)
        scenario = _scenario(recs[0])
        _arena(ax, scenario)
        start_x, finish_x = scenario.start.com_xy_m[0], scenario.success.x_m
        ax.axvline(start_x, ls=":", color="0.4", lw=1)
        ax.axvline(finish_x, ls="--", color="tab:blue", lw=1)
        ax.plot(finish_x, scenario.success.target_y_m, "+", color="tab:blue", ms=8)
        for r in recs:
            com = com_path(*(load(r["key"])[c] for c in ("x_m", "y_m")))
            ax.plot(com[:, 0], com[:, 1], lw=0.8, color=_colour(r))
        wins = sum(r["success"] for r in recs)
        ax.set_title(f"{size}: {wins}/{len(recs)} success", fontsize=9)
        ax.tick_params(labelsize=7)
    fig.axes[0].plot([], [], ":", color="0.4", label="start line")
    fig.axes[0].plot([], [], "--", color="tab:blue", label="finish line")
    _legend_handles(fig.axes[0])
    fig.axes[0].legend(fontsize=6, loc="upper left")
    fig.supxlabel("x (m)")
    fig.supylabel("y (m)")
    fig.tight_layout()
    return _save(
        fig,
        out_dir,
        "straight_paths",
        "CoM trajectories in the 2 x 2 m arena by size, start (dotted) and finish (dashed) "
        "lines, target point (+); green = crossed the finish line within T.",
    )


def circle_figures(
    out_dir: Path, records: Sequence[dict], load: Callable[[str], dict]
) -> list[FigureFile]:
    """Spec 3.2: CoM paths against the reference circle; speed over time in 10 s windows."""
    fig = Figure(figsize=(5.5, 5.5))
    ax = fig.add_subplot()
    scenario = _scenario(records[0])
    _arena(ax, scenario)
    path = scenario.overhead.path
    ax.add_patch(Circle(path.point_m, path.radius_m, fill=False, ls="--", color="tab:blue"))
    for r in records:
        com = com_path(*(load(r["key"])[c] for c in ("x_m", "y_m")))
        ax.plot(com[:, 0], com[:, 1], lw=0.8, color=_colour(r))
        ax.plot(com[0, 0], com[0, 1], "o", ms=3, color="k")
    ax.plot([], [], "--", color="tab:blue", label=f"reference (r = {100 * path.radius_m:.0f} cm)")
    _legend_handles(ax)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    wins = sum(r["success"] for r in records)
    ax.set_title(f"circle {records[0]['size']}: {wins}/{len(records)} revolutions")
    fig.tight_layout()
    out = [
        _save(
            fig,
            out_dir,
            "circle_paths",
            "CoM paths against the reference circle (dashed); dots mark the start; "
            "green = one revolution within twice the expected time.",
        )
    ]
    fig = Figure(figsize=(7, 3.8))
    ax = fig.add_subplot()
    for r in records:
        traj = load(r["key"])
        mid, speed = windowed_speed_m_s(traj["t_s"], com_path(traj["x_m"], traj["y_m"]), 10.0)
        ax.plot(mid, 100 * speed, lw=0.9, color=_colour(r), marker=".", ms=3)
    _legend_handles(ax)
    ax.legend(fontsize=8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("CoM speed, 10 s windows (cm/s)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out.append(_save(fig, out_dir, "circle_speed", "Linear CoM speed over time in 10 s windows."))
    return out


def deform_figures(
    out_dir: Path, records: Sequence[dict], load: Callable[[str], dict]
) -> list[FigureFile]:
    """Spec 3.3: distortion against the front module's x, trigger lines and alpha."""
    scenario = _scenario(records[0])
    fig = Figure(figsize=(7, 4))
    ax = fig.add_subplot()
    for r in records:
        traj = load(r["key"])
        series = results.distortion_series_deg(traj["x_m"], traj["y_m"], r["rows"], r["cols"])
        ax.plot(traj["x_m"][:, 0], series, lw=0.8, color=_colour(r))
    for event in scenario.overhead.events:
        word = "shrink" if event.message.get("deform") else "restore"
        ax.axvline(event.above, ls="--", color="tab:purple", lw=1)
        ax.annotate(
            f"{word} (x = {100 * event.above:.0f} cm)",
            (event.above, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(3, -12),
            textcoords="offset points",
            fontsize=8,
            color="tab:purple",
        )
    alpha = scenario.controller_params.get("alpha_deg")
    if alpha is not None:
        ax.axhline(alpha, ls=":", color="k", lw=1, label=f"alpha = {alpha:g} deg")
    _legend_handles(ax)
    ax.legend(fontsize=8, loc="center left")
    ax.set_xlim(0, scenario.arena.size_m)
    ax.set_xlabel("x of the front module P1 (m)")
    ax.set_ylabel("distortion (deg)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return [
        _save(
            fig,
            out_dir,
            "deform_distortion",
            "Distortion against the front module's x: the shrink and restore triggers "
            "(dashed) and the alpha the deformed shape approaches (dotted).",
        )
    ]


FIGURES: dict[str, Callable[[Path, Sequence[dict], Callable[[str], dict]], list[FigureFile]]] = {
    "straight": straight_figures,
    "circle": circle_figures,
    "deform": deform_figures,
}


def draw(out_dir: Path, experiment: str, records: Sequence[dict]) -> list[FigureFile]:
    """All figures of ``experiment`` from ``records`` (with trajectories in ``out_dir``)."""
    if not records:
        return []
    return FIGURES[experiment](out_dir, records, lambda key: results.load_trajectory(out_dir, key))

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

from kilotwin.analysis.stats import mean_ci95
from kilotwin.experiments.reproduce import results
from kilotwin.experiments.reproduce.trials import PROTOCOLS, sweep_order
from kilotwin.twin import figure as palette
from kilotwin.twin.figure import save
from kilotwin.twin.measures import com_path, distortion_series_deg, windowed_speed_m_s
from kilotwin.twin.scenario import Scenario

FIGURES_DIR = "figures"
# twin/figure.py's palette: one colour per meaning here, in trajectory.png and the viewer.
SUCCESS_COLOUR, FAILURE_COLOUR = palette.SUCCESS_RGB, palette.FAILURE_RGB
REFERENCE_COLOUR, FINISH_COLOUR = palette.REFERENCE_RGB, palette.FINISH_RGB
START_COLOUR, EVENT_COLOUR, MEAN_COLOUR = palette.START_RGB, palette.EVENT_RGB, palette.MEAN_RGB
CI_CAPTION = "error bar: 95 % t-interval of the mean (Student's t, n - 1 degrees of freedom)"


def figure_count(n: int) -> str:
    """'1 figure', '2 figures'."""
    return f"{n} figure" + ("" if n == 1 else "s")


@dataclass(frozen=True)
class FigureFile:
    """One written figure: its name, a caption, and the PNG and SVG paths."""

    name: str
    caption: str
    png: Path
    svg: Path


def _save(fig: Figure, out_dir: Path, name: str, caption: str) -> FigureFile:
    folder = out_dir / FIGURES_DIR
    png = save(fig, folder / f"{name}.png", tight=False)
    svg = save(fig, folder / f"{name}.svg", tight=False)
    return FigureFile(name, caption, png, svg)


def _scenario(out_dir: Path, record: dict) -> Scenario:
    return results.load_scenario(out_dir, record)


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

    def scatter(
        column: str,
        scale: float,
        ylabel: str,
        caption: str,
        name: str,
        success_only: bool = False,
    ) -> FigureFile:
        fig = Figure(figsize=(6.5, 4))
        ax = fig.add_subplot()
        top = 0.0
        for x, size in zip(xs, sizes, strict=True):
            high = _dots_and_mean(ax, x, by_size[size], column, scale, success_only, ci=True)
            vals = _values(by_size[size], column, scale, success_only)
            top = max([top, *vals, *(() if high is None else (high,))])
        if success_only:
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
        else:
            ax.set_ylim(bottom=0)  # speeds and distortions are magnitudes: the axis from zero
        ax.plot([], [], "o", color=SUCCESS_COLOUR, label="success")
        if not success_only:
            ax.plot([], [], "x", color=FAILURE_COLOUR, label="failure")
        ax.plot([], [], "-", color=MEAN_COLOUR, label="mean")
        ax.errorbar([], [], yerr=[], fmt="none", color=MEAN_COLOUR, capsize=4, label="95 % CI")
        ax.legend(fontsize=8, loc="best")
        ax.set_xticks(xs, sizes)
        ax.set_xlim(-0.5, len(sizes) - 0.5)
        ax.set_xlabel("robot size")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        return _save(fig, out_dir, name, caption)

    out.append(
        scatter(
            "lateral_deviation_m",
            100.0,
            "lateral deviation at the finish line (cm)",
            "Lateral deviation of the CoM from the target point at the finish line, successful "
            f"trials (dots, bar = mean; {CI_CAPTION}); failed trials counted on top.",
            "straight_lateral_deviation_cm",
            success_only=True,
        )
    )
    out.append(
        scatter(
            "speed_m_s",
            100.0,
            "mean speed (cm/s)",
            "Mean speed (sum of 1 s CoM displacements / trial duration) by size; "
            f"o = success, x = failure; bar = mean; {CI_CAPTION}.",
            "straight_speed_cm_per_s",
        )
    )
    out.append(
        scatter(
            "net_speed_m_s",
            100.0,
            "net speed, successful trials (cm/s)",
            "Net speed (10 s CoM samples, free of the vibration level's jitter) of the "
            "successful trials only, as the source reports its speeds (dots, bar = mean; "
            f"{CI_CAPTION}); failed trials counted on top.",
            "straight_net_speed_success_cm_per_s",
            success_only=True,
        )
    )
    out.append(
        scatter(
            "distortion_deg",
            1.0,
            "final distortion (deg)",
            "Shape distortion at the end of each trial (RMS deviation of the link angles "
            "from 90 deg); o = success, x = failure; bar = mean; "
            f"{CI_CAPTION}; a 1x1 robot has none.",
            "straight_distortion_deg",
        )
    )
    return out


def _straight_paths(
    out_dir: Path,
    by_size: dict,
    load: Callable[[str], dict],
    name: str = "straight_paths",
    caption: str = "CoM trajectories in the 2 x 2 m arena by size, start (dotted) and finish "
    "(dashed) lines, target point (+); green = crossed the finish line within T.",
) -> FigureFile:
    n = len(by_size)
    ncols = min(4, n)
    nrows = math.ceil(n / ncols)
    fig = Figure(figsize=(3.2 * ncols, 3.3 * nrows))
    for k, (size, recs) in enumerate(by_size.items()):
        ax = fig.add_subplot(nrows, ncols, k + 1)
        scenario = _scenario(out_dir, recs[0])
        _arena(ax, scenario)
        start_x, finish_x = scenario.start.com_xy_m[0], scenario.success.x_m
        ax.axvline(start_x, ls=":", color=START_COLOUR, lw=1)
        ax.axvline(finish_x, ls="--", color=FINISH_COLOUR, lw=1)
        ax.plot(finish_x, scenario.success.target_y_m, "+", color=REFERENCE_COLOUR, ms=8, mew=2)
        for r in recs:
            com = com_path(*(load(r["key"])[c] for c in ("x_m", "y_m")))
            ax.plot(com[:, 0], com[:, 1], lw=0.8, color=_colour(r))
        wins = sum(r["success"] for r in recs)
        ax.set_title(f"{size}: {wins}/{len(recs)} success", fontsize=9, pad=3)
        ax.tick_params(labelsize=7)
    fig.axes[0].plot([], [], ":", color=START_COLOUR, label="start line")
    fig.axes[0].plot([], [], "--", color=FINISH_COLOUR, label="finish line")
    fig.axes[0].plot([], [], "+", color=REFERENCE_COLOUR, ms=8, mew=2, label="target point")
    _legend_handles(fig.axes[0])
    fig.axes[0].legend(fontsize=6, loc="upper left")
    fig.supxlabel("x (m)")
    fig.supylabel("y (m)")
    fig.tight_layout()
    return _save(fig, out_dir, name, caption)


def circle_figures(
    out_dir: Path, records: Sequence[dict], load: Callable[[str], dict]
) -> list[FigureFile]:
    """Spec 3.2: CoM paths against the reference circle; speed over time in 10 s windows."""
    fig = Figure(figsize=(5.5, 5.5))
    ax = fig.add_subplot()
    scenario = _scenario(out_dir, records[0])
    _arena(ax, scenario)
    path = scenario.overhead.path
    ax.add_patch(Circle(path.point_m, path.radius_m, fill=False, ls="--", color=REFERENCE_COLOUR))
    for r in records:
        com = com_path(*(load(r["key"])[c] for c in ("x_m", "y_m")))
        ax.plot(com[:, 0], com[:, 1], lw=0.8, color=_colour(r))
        ax.plot(com[0, 0], com[0, 1], "o", ms=3, color="k")
    ax.plot(
        [], [], "--", color=REFERENCE_COLOUR, label=f"reference (r = {100 * path.radius_m:.0f} cm)"
    )
    ax.plot([], [], "o", ms=3, color="k", label="start")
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
    ax.plot([], [], color=SUCCESS_COLOUR, marker=".", ms=3, label="success (a 10 s window)")
    ax.plot([], [], color=FAILURE_COLOUR, marker=".", ms=3, label="failure (a 10 s window)")
    ax.legend(fontsize=8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("CoM speed, 10 s windows (cm/s)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out.append(
        _save(fig, out_dir, "circle_speed_cm_per_s", "Linear CoM speed over time in 10 s windows.")
    )
    return out


def deform_figures(
    out_dir: Path, records: Sequence[dict], load: Callable[[str], dict]
) -> list[FigureFile]:
    """Spec 3.3: distortion against the front module's x, trigger lines and alpha."""
    scenario = _scenario(out_dir, records[0])
    fig = Figure(figsize=(7, 4))
    ax = fig.add_subplot()
    for r in records:
        traj = load(r["key"])
        series = distortion_series_deg(traj["x_m"], traj["y_m"], r["rows"], r["cols"])
        ax.plot(traj["x_m"][:, 0], series, lw=0.8, color=_colour(r))
    for event in scenario.overhead.events:
        word = "shrink" if event.message.get("deform") else "restore"
        ax.axvline(event.above, ls="--", color=EVENT_COLOUR, lw=1)
        ax.annotate(
            f"{word} (x = {100 * event.above:.0f} cm)",
            (event.above, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(3, -12),
            textcoords="offset points",
            fontsize=8,
            color=EVENT_COLOUR,
        )
    alpha = scenario.controller_params.get("alpha_deg")
    if alpha is not None:
        ax.axhline(alpha, ls=":", color="k", lw=1, label=f"alpha = {alpha:g} deg")
    if scenario.overhead.events:
        ax.plot([], [], "--", color=EVENT_COLOUR, lw=1, label="ARK trigger")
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
            "deform_distortion_deg",
            "Distortion against the front module's x: the shrink and restore triggers "
            "(dashed) and the alpha the deformed shape approaches (dotted).",
        )
    ]


def by_variant(records: Sequence[dict]) -> dict[str, list[dict]]:
    """Records grouped by variant, in the protocol's variant order."""
    if not records:
        return {}
    variants = [r["variant"] for r in records]
    proto = PROTOCOLS.get(records[0]["experiment"])
    if proto is not None and proto.variants and not any("=" in v for v in variants):
        order = proto.sort_variants(variants)
    else:  # a --set sweep (KEY=VALUE, by value) or a scenario file's trials
        order = sorted(set(variants), key=sweep_order)
    return {v: [r for r in records if r["variant"] == v] for v in order}


def _values(recs: Sequence[dict], column: str, scale: float, success_only: bool) -> list[float]:
    return [
        scale * r[column]
        for r in results.measured(recs)
        if r.get(column) is not None and (r["success"] or not success_only)
    ]


def _dots_and_mean(
    ax: Axes,
    x: float,
    recs: Sequence[dict],
    column: str,
    scale: float,
    success_only: bool,
    colour: str | None = None,
    width: float = 0.15,
    log_x: bool = False,
    ci: bool = False,
) -> float | None:
    """Every trial's value as a dot (o success, x failure), the mean as a bar and, with
    ``ci``, its 95 % t-interval; the mean (with ``ci``: the interval's top, where drawn)."""
    rng = np.random.default_rng(0)
    for r in recs:
        if r.get(column) is None or (success_only and not r["success"]):
            continue  # (a record of an older version may lack a column: no dot)
        jitter = rng.uniform(-width, width)
        xj = x * 10**jitter if log_x else x + jitter
        ax.plot(xj, scale * r[column], "o" if r["success"] else "x", color=colour or _colour(r))
    vals = _values(recs, column, scale, success_only)
    if not vals:
        return None
    lo, hi = (
        (x * 10 ** (-2 * width), x * 10 ** (2 * width)) if log_x else (x - 2 * width, x + 2 * width)
    )
    ax.hlines(np.mean(vals), lo, hi, color="k" if colour is None else colour, lw=1.5)
    interval = mean_ci95(vals) if ci else None
    if interval is not None:  # about the bar's own mean: the same trials
        ax.errorbar(
            x, interval[0], yerr=interval[1], fmt="none", color=MEAN_COLOUR, capsize=5, zorder=3
        )
    return float(np.mean(vals)) if interval is None else interval[0] + interval[1]


def faults_figures(
    out_dir: Path, records: Sequence[dict], load: Callable[[str], dict]
) -> list[FigureFile]:
    """Success rate and final distortion against the number of failed modules, one line per
    controller and fault kind; the CoM paths of every variant."""
    from kilotwin.analysis.stats import wilson_interval
    from kilotwin.experiments.reproduce.trials import parse_fault_variant

    groups = by_variant(records)
    lines: dict[tuple[str, str], list[tuple[int, list[dict]]]] = {}
    for variant, recs in groups.items():
        controller, kind, n = parse_fault_variant(variant)
        lines.setdefault((controller, kind), []).append((n, recs))
    for (controller, kind), points in lines.items():  # no fault: every kind's n = 0
        baseline = [p for p in lines.get((controller, "motors"), []) if p[0] == 0]
        if kind != "motors" and baseline and all(n for n, _ in points):
            points.insert(0, baseline[0])
    colours = palette.SERIES_RGB
    styles = {key: (colours[k % len(colours)], k) for k, key in enumerate(lines)}
    size = records[0]["size"]

    fig = Figure(figsize=(6.5, 4))
    ax = fig.add_subplot()
    for (controller, kind), points in lines.items():
        colour, k = styles[(controller, kind)]
        shift = 0.2 * (k - (len(lines) - 1) / 2) / max(1, len(lines) - 1)
        ns = [n + shift for n, _ in points]
        rate = [100 * np.mean([r["success"] for r in recs]) for _, recs in points]
        ax.plot(ns, rate, "o-", color=colour, label=f"{controller}, {kind} off")
        for x, y, (_, recs) in zip(ns, rate, points, strict=True):
            lo, hi = wilson_interval(sum(bool(r["success"]) for r in recs), len(recs))
            ax.errorbar(x, y, yerr=[[y - 100 * lo], [100 * hi - y]], color=colour, capsize=3)
        for x, y, (_, recs) in zip(ns, rate, points, strict=True):
            ax.annotate(
                f"{sum(r['success'] for r in recs)}/{len(recs)}",
                (x, y),
                xytext=(4, 4),
                textcoords="offset points",
                fontsize=7,
                color=colour,
            )
    ax.set_ylim(-5, 105)
    ax.set_xlabel("failed modules (P1 always among them)")
    ax.set_ylabel("success rate (%)")
    ax.set_title(f"faults {size}: finish line x = 1.6 m within T")
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = [
        _save(
            fig,
            out_dir,
            "faults_success_percent",
            "Share of trials that crossed the finish line within T against the number of "
            "failed modules, per controller and fault kind (labels: successes / trials; "
            "error bars: 95 % Wilson intervals).",
        )
    ]

    fig = Figure(figsize=(6.5, 4))
    ax = fig.add_subplot()
    for (controller, kind), points in lines.items():
        colour, k = styles[(controller, kind)]
        shift = 0.3 * (k - (len(lines) - 1) / 2) / max(1, len(lines) - 1)
        means = [
            (
                n + shift,
                _dots_and_mean(
                    ax, n + shift, recs, "distortion_deg", 1.0, False, colour, width=0.05
                ),
            )
            for n, recs in points
        ]
        xs = [x for x, m in means if m is not None]
        ax.plot(
            xs,
            [m for _, m in means if m is not None],
            "-",
            color=colour,
            lw=1,
            label=f"{controller}, {kind} off (bar = mean)",
        )
    ax.plot([], [], "o", color="0.4", label="success")
    ax.plot([], [], "x", color="0.4", label="failure")
    ax.set_xlabel("failed modules (P1 always among them)")
    ax.set_ylabel("final distortion (deg)")
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    out.append(
        _save(
            fig,
            out_dir,
            "faults_distortion_deg",
            "Final shape distortion against the number of failed modules per controller: "
            "every trial (o success, x failure) and the mean (bar, line).",
        )
    )
    out.append(
        _straight_paths(
            out_dir,
            groups,
            load,
            "faults_paths",
            "CoM trajectories per variant (controller, m = motors off / i = IR off, number of "
            "failed modules), finish line (dashed) and target (+) on the reference line y = 1 m; "
            "green = crossed the finish line within T.",
        )
    )
    return out


def stiffness_figures(
    out_dir: Path, records: Sequence[dict], load: Callable[[str], dict]
) -> list[FigureFile]:
    """Success rate, speed, lateral deviation and distortion against the spring stiffness
    (log axis), rigid (welded) links as a separate point on the right."""
    from kilotwin.experiments.reproduce.trials import WELD, parse_stiffness_variant

    groups = by_variant(records)
    springs = [parse_stiffness_variant(v) for v in groups if v != WELD]
    top = max(springs) if springs else 1.0
    weld_x = top * 10**0.8
    xs = {v: (weld_x if v == WELD else parse_stiffness_variant(v)) for v in groups}
    size = records[0]["size"]

    fig = Figure(figsize=(10, 7))
    panels = [
        ("success", 1.0, False, "success rate (%)"),
        ("speed_m_s", 100.0, False, "mean speed (cm/s)"),
        ("lateral_deviation_m", 100.0, True, "lateral deviation at finish (cm), successes"),
        ("distortion_deg", 1.0, False, "final distortion (deg)"),
    ]
    for k, (column, scale, success_only, ylabel) in enumerate(panels):
        ax = fig.add_subplot(2, 2, k + 1)
        ax.set_xscale("log")
        if column == "success":
            rate = [100 * np.mean([r["success"] for r in groups[v]]) for v in groups]
            ax.plot(
                [xs[v] for v in groups if v != WELD],
                [p for v, p in zip(groups, rate, strict=True) if v != WELD],
                "o-",
                color="k",
            )
            for v, p in zip(groups, rate, strict=True):
                recs = groups[v]
                diverged = sum(r["status"] == "diverged" for r in recs)
                if v == WELD:
                    ax.plot(xs[v], p, "s", color="k", ms=8, label="weld (rigid links)")
                text = f"{sum(r['success'] for r in recs)}/{len(recs)}"
                text += f"\n{diverged} diverged" if diverged else ""
                ax.annotate(
                    text,
                    (xs[v], p),
                    xytext=(0, 6),
                    textcoords="offset points",
                    ha="center",
                    fontsize=7,
                )
            ax.set_ylim(-5, 115)
        else:
            means = {
                v: _dots_and_mean(
                    ax, xs[v], groups[v], column, scale, success_only, log_x=True, width=0.06
                )
                for v in groups
            }
            pts = [(xs[v], m) for v, m in means.items() if m is not None and v != WELD]
            if pts:
                ax.plot(*zip(*pts, strict=True), "-", color="k", lw=1)
            ax.set_ylim(bottom=0)  # magnitudes (speed, deviation, distortion) from zero
            if all(m is None for m in means.values()):
                ax.text(
                    0.5,
                    0.5,
                    "no " + ("successful " if success_only else "") + "trial",
                    transform=ax.transAxes,
                    ha="center",
                    color="0.4",
                )
        if WELD in groups:
            ax.axvline(top * 10**0.4, ls=":", color="0.5", lw=1)
        ticks = sorted(xs.values())
        ax.set_xticks(
            ticks, ["weld" if x == weld_x and WELD in groups else f"{x:g}" for x in ticks]
        )
        ax.minorticks_off()
        ax.set_xlim(min(ticks) / 10**0.3, max(ticks) * 10**0.3)
        ax.set_ylabel(ylabel, fontsize=9)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=8)
        if column == "success" and WELD in groups:
            ax.legend(fontsize=7, loc="lower left")
    fig.axes[1].plot([], [], "o", color=SUCCESS_COLOUR, label="success")
    fig.axes[1].plot([], [], "x", color=FAILURE_COLOUR, label="failure")
    fig.axes[1].plot([], [], "-", color="k", label="mean")
    fig.axes[1].legend(fontsize=7)
    fig.supxlabel("tendon spring stiffness (N/m, log); weld = rigid links")
    fig.suptitle(f"stiffness {size}: straight motion, no ARK feedback", fontsize=10)
    fig.tight_layout()
    out = [
        _save(
            fig,
            out_dir,
            "stiffness_measures",
            "Success rate (labels: successes / trials, divergences), mean speed, lateral "
            "deviation at the finish line (successful trials) and final distortion against "
            "the spring stiffness on a log axis; rigid welded links on the right of the dotted "
            "line; dots are trials (o success, x failure), bars and lines the means; a diverged "
            "trial's measures are those at its divergence.",
        )
    ]
    out.append(
        _straight_paths(
            out_dir,
            groups,
            load,
            "stiffness_paths",
            "CoM trajectories per link stiffness (kK: springs of K N/m; weld: rigid links), "
            "start and finish lines; green = crossed the finish line within T.",
        )
    )
    return out


FIGURES: dict[str, Callable[[Path, Sequence[dict], Callable[[str], dict]], list[FigureFile]]] = {
    "straight": straight_figures,
    "circle": circle_figures,
    "deform": deform_figures,
    "faults": faults_figures,
    "stiffness": stiffness_figures,
}


def sweep_figures(
    out_dir: Path, records: Sequence[dict], trajectory: Callable[[str], dict]
) -> list[FigureFile]:
    """Success rate (95 % Wilson interval) and speed (each trial, the mean and its 95 %
    t-interval) by the swept value, or for the trials of a scenario file by size.

    A numeric key (every value a number) is drawn on a numeric axis, at its values (log
    when all are positive and span a factor of 20 or more); others as categories."""
    from kilotwin.analysis.stats import wilson_interval

    swept = any(r["variant"] for r in records)
    groups = (
        by_variant(records)
        if swept
        else {s: [r for r in records if r["size"] == s] for s in _sizes(records)}
    )
    labels = [g.partition("=")[2] or g for g in groups]
    xlabel = next(iter(groups)).partition("=")[0] if swept else "size"
    values = _numbers(labels) if swept else None
    log_x = values is not None and min(values) > 0 and max(values) >= 20 * min(values)
    xs = values if values is not None else list(range(len(labels)))
    width = 0.15 if values is None else (0.03 if log_x else 0.03 * (max(xs) - min(xs) or 1.0))
    fig = Figure(figsize=(9, 3.8))
    rate_ax, speed_ax = fig.subplots(1, 2)
    for i, recs in zip(xs, groups.values(), strict=True):
        wins = sum(bool(r["success"]) for r in recs)
        lo, hi = wilson_interval(wins, len(recs))
        rate = wins / len(recs)
        rate_ax.errorbar(
            i,
            100 * rate,
            yerr=[[100 * (rate - lo)], [100 * (hi - rate)]],
            fmt="o",
            color="k",
            capsize=4,
        )
        _dots_and_mean(
            speed_ax, i, recs, "speed_m_s", 100.0, False, width=width, log_x=log_x, ci=True
        )
    for ax in (rate_ax, speed_ax):
        if log_x:
            ax.set_xscale("log")
            ax.minorticks_off()
        ax.set_xticks(xs, labels)
        if values is None:
            ax.set_xlim(-0.5, len(labels) - 0.5)
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    speed_ax.plot([], [], "o", color=SUCCESS_COLOUR, label="success")
    speed_ax.plot([], [], "x", color=FAILURE_COLOUR, label="failure")
    speed_ax.plot([], [], "-", color=MEAN_COLOUR, label="mean")
    speed_ax.errorbar([], [], yerr=[], fmt="none", color=MEAN_COLOUR, capsize=4, label="95 % CI")
    speed_ax.legend(fontsize=7)
    rate_ax.set_ylim(0, 105)
    rate_ax.set_ylabel("success rate (%)")
    speed_ax.set_ylim(bottom=0)
    speed_ax.set_ylabel("speed (cm/s)")
    fig.tight_layout()
    return [
        _save(
            fig,
            out_dir,
            "sweep_success_percent_speed_cm_per_s",
            f"Success rate with its 95 % Wilson interval (left) and speed (right: each trial, "
            f"o success, x failure; bar: mean; {CI_CAPTION}) by {xlabel}.",
        )
    ]


def _numbers(labels: Sequence[str]) -> list[float] | None:
    """Every label as a number, or None when one is not (a categorical key)."""
    try:
        out = [float(v) for v in labels]
    except ValueError:
        return None
    return out if all(math.isfinite(v) for v in out) else None


def draw(
    out_dir: Path, experiment: str, records: Sequence[dict], builtin: bool = True
) -> list[FigureFile]:
    """All figures of ``experiment`` from ``records`` (with trajectories in ``out_dir``);
    ``builtin`` False (a scenario file, a --set sweep): :func:`sweep_figures`."""
    if not records:
        return []
    draw_fn = FIGURES[experiment] if builtin and experiment in FIGURES else sweep_figures
    return draw_fn(out_dir, records, lambda key: results.load_trajectory(out_dir, key))

"""Zero-mode report of r x c lattices and the floppy-mode figure.

``python3 -m kilotwin.analysis.stiffness_report --size 3x3 --out docs/img`` prints the
counts for the rest, pre-stressed and deformed shapes with each subset of controlled
angles, and writes ``floppy_modes_3x3.png``.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from kilotwin.analysis.lattice_model import (
    ANGLE_SUBSETS,
    LatticeModel,
    bracing_shape_floppy_count,
    controlled_angles,
)
from kilotwin.analysis.plots import ModePanel, mode_panel, plot_modes
from kilotwin.twin.cli_types import size


def report_lines(
    model: LatticeModel, alpha_deg: float = 50.0, extra_spacing_m: float = 0.005
) -> list[str]:
    """Table rows: shape, controlled subset, floppy counts, lowest non-zero eigenvalues."""
    r, c, n = model.rows, model.cols, model.n_modules
    lines = [
        f"{r}x{c}: N={n} modules, {model.n_dofs} dofs, {len(model.links)} springs, "
        f"Maxwell 3N - S - 3 = {model.n_dofs - len(model.links) - 3}; "
        f"predicted at rest: shape r+c-3 = {r + c - 3}, spin N = {n}",
        f"{'shape':<12}{'angles':<7}{'floppy':>7}{'shape':>7}{'spin':>6}{'brace@rest':>11}"
        f"{'residual':>10}   lowest non-zero eigenvalues (N/m)",
    ]
    states = {
        "rest": (model.rest_state(), 0.0),
        "prestressed": (model.prestressed_state(extra_spacing_m), 0.0),
        f"rhombus{alpha_deg:g}": (model.rhombus_state(alpha_deg), alpha_deg),
    }
    for name, (q, alpha) in states.items():
        for which in ANGLE_SUBSETS:
            a = model.zero_modes(q, model.angle_springs(which, alpha_deg=alpha))
            brace = bracing_shape_floppy_count(r, c, controlled_angles(r, c, which))
            low = " ".join(f"{v:.4g}" for v in a.lowest_nonzero(4))
            lines.append(
                f"{name:<12}{which:<7}{a.n_floppy:>7}{a.n_shape:>7}{a.n_spin:>6}{brace:>11}"
                f"{a.rigid_residual_n_per_m:>10.2g}   {low}"
            )
    return lines


def figure_panels(model: LatticeModel, alpha_deg: float = 50.0) -> list[ModePanel]:
    """Rest shape modes, a rest spin mode, and the softest deformed-shape modes."""
    rest = model.rest_state()
    a_rest = model.zero_modes(rest)
    panels = [
        mode_panel(model, rest, a_rest, k, f"rest: shape floppy mode {k + 1}/{a_rest.n_shape}")
        for k in range(min(3, a_rest.n_shape))
    ]
    if a_rest.n_spin:
        k = a_rest.n_shape
        panels.append(mode_panel(model, rest, a_rest, k, f"rest: spin mode 1/{a_rest.n_spin}"))
    deformed = model.rhombus_state(alpha_deg)
    a_def = model.zero_modes(deformed)
    if a_def.n_floppy:
        title = f"rhombus {alpha_deg:g} deg: floppy mode 1/{a_def.n_floppy}"
        panels.append(mode_panel(model, deformed, a_def, 0, title))
    a_ctl = model.zero_modes(deformed, model.angle_springs("all", alpha_deg=alpha_deg))
    if a_ctl.n_floppy:
        title = f"rhombus, all angles held: mode 1/{a_ctl.n_floppy}"
        panels.append(mode_panel(model, deformed, a_ctl, 0, title))
    return panels


def main(argv: Sequence[str] | None = None) -> int:
    """Print the zero-mode tables and write floppy_modes_RxC.png for each size."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=size, action="append", default=None)
    parser.add_argument("--out", type=Path, default=Path("docs/img"))
    parser.add_argument("--alpha-deg", type=float, default=50.0)
    parser.add_argument("--extra-spacing-mm", type=float, default=5.0)
    parser.add_argument("--no-figure", action="store_true")
    args = parser.parse_args(argv)
    for rows, cols in args.size or [(3, 3)]:
        model = LatticeModel(rows, cols)
        print("\n".join(report_lines(model, args.alpha_deg, 1e-3 * args.extra_spacing_mm)))
        if not args.no_figure:
            panels = figure_panels(model, args.alpha_deg)
            if panels:
                path = plot_modes(
                    panels,
                    args.out / f"floppy_modes_{rows}x{cols}.png",
                    body_radius_m=model.params.body_radius_m,
                    suptitle=f"{rows}x{cols} lattice, floppy modes (blue: centre motion, "
                    "red: heading change; lattice frame, motion towards upper left)",
                )
                print(f"wrote {path}")
        print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Zero-mode report of r x c lattices and the floppy-mode figure.

``kilotwin analyze modes --size 3x3 --out docs/img`` prints the counts for the rest,
pre-stressed and deformed shapes with each subset of controlled angles, and writes
``floppy_modes_3x3.png``; ``kilotwin analyze stiffness`` prints :func:`stiffness_summary`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from kilotwin.analysis.lattice_model import (
    ANGLE_SUBSETS,
    LatticeModel,
    bracing_shape_floppy_count,
    controlled_angles,
)
from kilotwin.analysis.plots import ModePanel, mode_panel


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


def stiffness_summary(rows: int, cols: int, stiffness_n_per_m: float | None = None) -> dict:
    """Counts and spectrum of the rest shape (LatticeModel, no angular springs)."""
    from kilotwin.analysis.lattice_model import LatticeModel
    from kilotwin.models.kilobot import KilobotParams

    kb = KilobotParams()
    if stiffness_n_per_m is not None:
        kb = dataclasses.replace(
            kb, spring=dataclasses.replace(kb.spring, stiffness_n_per_m=stiffness_n_per_m)
        )
    model = LatticeModel(rows, cols, kb)
    q = model.rest_state()
    modes = model.zero_modes(q)
    rank = int(np.linalg.matrix_rank(model.rigidity_matrix(q)))
    eig = np.sort(np.concatenate([np.zeros(modes.n_rigid), modes.eigenvalues_n_per_m]))
    return {
        "size": f"{rows}x{cols}",
        "stiffness_n_per_m": kb.spring.stiffness_n_per_m,
        "n_modules": model.n_modules,
        "n_springs": len(model.links),
        "n_dofs": model.n_dofs,
        "rigidity_rank": rank,
        "n_zero_modes": modes.n_floppy + modes.n_rigid,
        "n_rigid_modes": modes.n_rigid,
        "n_floppy_modes": modes.n_floppy,
        "n_shape_modes": modes.n_shape,
        "n_spin_modes": modes.n_spin,
        "eigenvalues": [float(v) for v in eig],
    }

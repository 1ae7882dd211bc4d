"""One way to make and save every kilotwin figure: matplotlib's Agg canvas, without pyplot.

No module switches the caller's backend (a notebook or GUI keeps its own), figures are
never registered with pyplot (nothing to close, no leaks in long batches), and every
PNG is written at the same resolution.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

DPI = 120  # every PNG of the project


def new_figure(width_in: float, height_in: float, nrows: int = 1, ncols: int = 1, **kw: Any):
    """(figure, axes) on an Agg canvas; ``axes`` as ``Figure.subplots`` returns it (kw too)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in))
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, **kw)


def save(fig: Any, path: Path, dpi: int = DPI, tight: bool = True) -> Path:
    """Lay out and write ``fig`` to ``path`` (its format from the suffix), folders made."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if tight:
        fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    return path


# One colour per meaning, the same in every figure, trajectory.png and the viewer (RGB in
# 0..1; Okabe and Ito's colour-blind-safe set, legible on white paper and on the viewer's
# slate floor alike).
REFERENCE_RGB = (0.90, 0.62, 0.00)  # orange: ARK's reference path and the target point
FINISH_RGB = (0.00, 0.45, 0.70)  # blue: the finish line
START_RGB = (0.45, 0.45, 0.45)  # grey: the start line
SUCCESS_RGB = (0.00, 0.62, 0.45)  # bluish green: a trial that succeeded
FAILURE_RGB = (0.84, 0.37, 0.00)  # vermillion: a trial that did not
COM_RGB = (0.80, 0.47, 0.65)  # reddish purple: the CoM's path
MODULE_PATH_RGB = (0.62, 0.62, 0.62)  # light grey: each module's path
EVENT_RGB = (0.34, 0.71, 0.91)  # sky blue: an ARK event's trigger (deform, restore)
MEAN_RGB = (0.0, 0.0, 0.0)  # black: a mean and its interval
SERIES_RGB = (  # one line per controller or fault kind (none of the colours above)
    (0.35, 0.20, 0.60),
    (0.00, 0.35, 0.35),
    (0.55, 0.34, 0.16),
    (0.20, 0.20, 0.20),
)


def rgba(rgb: tuple[float, float, float], alpha: float = 1.0) -> tuple[float, ...]:
    """``rgb`` with an alpha channel (the viewer's geoms take RGBA)."""
    return (*rgb, alpha)

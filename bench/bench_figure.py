"""Finish and write a bench script's figure (imported by the scripts beside it)."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def save_figure(fig: Any, axes: Any, title: str, out: Path) -> None:
    """Grid on every axis, a legend on the first, ``title`` on top; written to ``out``."""
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle(title)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")

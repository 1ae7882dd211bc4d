"""Shape and motion measures of spec 3.4 from module positions (pure numpy).

Positions are (n, 2) arrays in module-ID order (row-major IDs, spec 2.1), in any
planar frame with the lattice drawn right-handed (x_lat towards E, y_lat towards N,
or any rotation of it). Angles are measured between centre-to-centre vectors, as
the modules' own IR distances see them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kilotwin.models import checks
from kilotwin.models.lattice import layout_problems

# (row, col) step towards each 4-neighbour (row 0 is N, spec 2.1).
NEIGHBOUR_STEP = {"E": (0, 1), "N": (-1, 0), "W": (0, -1), "S": (1, 0)}
# Adjacent link pairs at a module, each ordered so that turning counter-clockwise from
# the first link to the second sweeps the cell corner (90 deg in the rest lattice).
ADJACENT_LINK_PAIRS = (("E", "N"), ("N", "W"), ("W", "S"), ("S", "E"))


@dataclass(frozen=True)
class LinkAngle:
    """The angle at ``module_id`` from its ``first`` link to its ``second`` link (CCW)."""

    module_id: int
    first: str
    second: str

    def neighbour_ids(self, cols: int) -> tuple[int, int]:
        """IDs of the modules at the ends of the first and second links."""
        out = []
        for direction in (self.first, self.second):
            dr, dc = NEIGHBOUR_STEP[direction]
            out.append(self.module_id + dr * cols + dc)
        return out[0], out[1]

    def cell(self, cols: int) -> tuple[int, int]:
        """(row, col) of the lattice cell whose corner this angle is (its top-left module)."""
        r, c = divmod(self.module_id - 1, cols)
        steps = [NEIGHBOUR_STEP[d] for d in (self.first, self.second)]
        return r + min(0, *(s[0] for s in steps)), c + min(0, *(s[1] for s in steps))

    @property
    def along_motion_axis(self) -> bool:
        """True for the corners bisected by the motion axis (S-E faces back, N-W faces front)."""
        return (self.first, self.second) in (("S", "E"), ("N", "W"))


def _check_size(rows: object, cols: object) -> None:
    checks.raise_if(layout_problems(rows, cols), "lattice size")


def link_angles(rows: int, cols: int) -> list[LinkAngle]:
    """Every angle between adjacent links at every module (corner 1, edge 2, interior 4)."""
    _check_size(rows, cols)
    out = []
    for module_id in range(1, rows * cols + 1):
        r, c = divmod(module_id - 1, cols)
        for first, second in ADJACENT_LINK_PAIRS:
            ok = all(
                0 <= r + NEIGHBOUR_STEP[d][0] < rows and 0 <= c + NEIGHBOUR_STEP[d][1] < cols
                for d in (first, second)
            )
            if ok:
                out.append(LinkAngle(module_id, first, second))
    return out


def _positions(xy: object, rows: int, cols: int) -> np.ndarray:
    _check_size(rows, cols)
    arr = np.asarray(xy, dtype=float)
    if arr.shape != (rows * cols, 2):
        raise checks.ParameterError(
            [
                f"xy: expected shape ({rows * cols}, 2) for a {rows} x {cols} lattice, "
                f"got {arr.shape}"
            ],
            "positions",
        )
    if not np.all(np.isfinite(arr)):
        raise checks.ParameterError(["xy: positions must be finite"], "positions")
    return arr


def _angles_deg(pos: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """(..., n_angles) unsigned link angles (deg) of positions (..., n, 2), link_angles order."""
    angles = link_angles(rows, cols)
    if not angles:
        return np.zeros((*pos.shape[:-2], 0))
    centre = np.array([a.module_id - 1 for a in angles])
    ends = np.array([a.neighbour_ids(cols) for a in angles]) - 1
    v1 = pos[..., ends[:, 0], :] - pos[..., centre, :]
    v2 = pos[..., ends[:, 1], :] - pos[..., centre, :]
    cross = v1[..., 0] * v2[..., 1] - v1[..., 1] * v2[..., 0]
    dot = (v1 * v2).sum(axis=-1)
    return np.degrees(np.arctan2(np.abs(cross), dot))


def link_angles_deg(xy: object, rows: int, cols: int) -> np.ndarray:
    """Unsigned angles (deg) between adjacent centre-to-centre links, in ``link_angles`` order."""
    return _angles_deg(_positions(xy, rows, cols), rows, cols)


def distortion_deg(xy: object, rows: int, cols: int) -> float:
    """Distortion coefficient of spec 3.4: RMS deviation (deg) of all link angles from 90 deg.

    A 1 x 1 robot has no links, so no angles: the coefficient is undefined and NaN
    is returned (aggregate with ``np.nanmean``). Chains are rejected as in spec 2.1.
    """
    angles = link_angles_deg(xy, rows, cols)
    if angles.size == 0:
        return math.nan
    return float(np.sqrt(np.mean((angles - 90.0) ** 2)))


def distortion_series_deg(x_m: np.ndarray, y_m: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """:func:`distortion_deg` at every sample of a trajectory, (T,) (NaN for a 1 x 1 robot)."""
    if rows * cols == 1:
        return np.full(len(x_m), np.nan)
    deg = _angles_deg(np.stack([x_m, y_m], axis=-1), rows, cols)  # (T, n_angles)
    return np.sqrt(np.mean((deg - 90.0) ** 2, axis=-1))


def centre_of_mass(xy: object) -> np.ndarray:
    """CoM of the robot as in spec 2.5: the mean of all module positions, shape (2,)."""
    arr = np.asarray(xy, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] == 0:
        raise checks.ParameterError([f"xy: expected shape (n, 2) with n >= 1, got {arr.shape}"])
    return arr.mean(axis=0)


def lateral_deviation_m(
    point_xy: object, start_xy: tuple[float, float], direction_rad: float
) -> float:
    """Signed distance of ``point_xy`` from the line through ``start_xy`` along ``direction_rad``.

    Positive to the left of the direction of travel. At the finish line this is the
    lateral deviation of the CoM from the target point (spec 3.1).
    """
    p = np.asarray(point_xy, dtype=float)
    if p.shape != (2,):
        raise checks.ParameterError([f"point_xy: expected shape (2,), got {p.shape}"])
    d = p - np.asarray(start_xy, dtype=float)
    return float(math.cos(direction_rad) * d[1] - math.sin(direction_rad) * d[0])

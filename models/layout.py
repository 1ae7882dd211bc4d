"""Where the modules of an r x c robot sit and which pairs are linked (no MuJoCo).

IDs 1..r*c row-major (spec 2.1); the lattice diagonal NW is the motion direction. A
scenario may give the modules other kilo_uids (``[lattice] first_id``, ``ids``): the
numbering stays row-major (module k at row (k - 1) // cols, column (k - 1) % cols).
Light on purpose: the controllers and the analysis use it without loading MuJoCo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kilotwin.models import portable_math as pm

# Lattice NW (the motion direction) is at 135 deg in the lattice frame.
_LATTICE_MOTION_ANGLE_RAD = 0.75 * math.pi
KILO_UID_MAX = 0xFFFF  # kilo_uid is a 16-bit unsigned integer (kilolib.h)


@dataclass(frozen=True)
class LatticeLayout:
    """Where each module of an r x c robot sits and which pairs are linked."""

    rows: int
    cols: int
    spacing_m: float
    heading_rad: float
    centre_xy_m: tuple[float, float]
    linked: bool = True  # False: free modules, no link between any two
    positions_xy_m: tuple[tuple[float, float], ...] = ()  # per module (arena); (): the grid
    headings_rad: tuple[float, ...] = ()  # per module; (): heading_rad for every module

    @property
    def n_modules(self) -> int:
        return self.rows * self.cols

    def module_ids(self) -> list[int]:
        return list(range(1, self.n_modules + 1))

    def row_col(self, module_id: int) -> tuple[int, int]:
        return divmod(module_id - 1, self.cols)

    def links(self) -> list[tuple[int, int, str]]:
        """(id_a, id_b, direction of b seen from a) for every 4-neighbour pair, E then S
        (none for free modules)."""
        out = []
        if not self.linked:
            return out
        for i in self.module_ids():
            r, c = self.row_col(i)
            if c + 1 < self.cols:
                out.append((i, i + 1, "E"))
            if r + 1 < self.rows:
                out.append((i, i + self.cols, "S"))
        return out

    def lattice_xy_m(self) -> np.ndarray:
        """(n, 2) positions in the lattice frame (x towards E, y towards N), centred."""
        rc = np.array([self.row_col(i) for i in self.module_ids()], dtype=float)
        xy = np.column_stack([rc[:, 1], -rc[:, 0]]) * self.spacing_m
        return xy - xy.mean(axis=0)

    def rotation_rad(self) -> float:
        """Rotation from the lattice frame to the arena frame."""
        return self.heading_rad - _LATTICE_MOTION_ANGLE_RAD

    def arena_xy_m(self) -> np.ndarray:
        """(n, 2) module centres in the arena frame, in module-ID order."""
        if self.positions_xy_m:
            return np.array(self.positions_xy_m, dtype=float).reshape(-1, 2)
        return rotated_xy_m(self.lattice_xy_m(), self.rotation_rad()) + np.asarray(self.centre_xy_m)

    def module_headings_rad(self) -> list[float]:
        """Each module's heading at the start, in module-ID order."""
        return list(self.headings_rad) if self.headings_rad else [self.heading_rad] * self.n_modules


def corner_xy_m(layout: LatticeLayout) -> np.ndarray:
    """(4, 2) arena positions of the four corner modules: the lattice's convex hull, so
    a size is checked against the arena without placing every module."""
    r, c, s = layout.rows - 1, layout.cols - 1, layout.spacing_m
    rc = np.array([(0, 0), (0, c), (r, 0), (r, c)], dtype=float)
    xy = np.column_stack([rc[:, 1] - 0.5 * c, 0.5 * r - rc[:, 0]]) * s
    return rotated_xy_m(xy, layout.rotation_rad()) + np.asarray(layout.centre_xy_m)


def rotated_xy_m(xy_m: np.ndarray, angle_rad: float) -> np.ndarray:
    """(n, 2) points turned by ``angle_rad`` about the origin, element by element (no BLAS
    matrix product, whose kernel is picked by CPU)."""
    s, c = pm.sin_cos(angle_rad)
    x, y = xy_m[:, 0], xy_m[:, 1]
    return np.column_stack([c * x - s * y, s * x + c * y])


def arena_fit_problems(layout: LatticeLayout, arena_m: float, radius_m: float) -> list[str]:
    """Problems when a module of ``layout`` (holders of ``radius_m``) would start on or
    past a wall of the square arena [0, arena_m]^2: named by size, pose and arena."""
    if layout.positions_xy_m:  # modules placed one by one: each checked, by index
        return [
            f"start.positions_m[{k}]: a module at ({x:g}, {y:g}) m would start on or past a "
            f"wall of the {arena_m:g} m arena (its holder's radius is {radius_m:g} m)"
            for k, (x, y) in enumerate(layout.positions_xy_m)
            if not (radius_m <= x <= arena_m - radius_m and radius_m <= y <= arena_m - radius_m)
        ]
    cx, cy = layout.centre_xy_m
    largest = max_side(arena_m, layout.spacing_m, radius_m)
    diagonal = (math.sqrt(2.0) * arena_m - 2.0 * radius_m) / layout.spacing_m + 1
    longest, shortest = max(layout.rows, layout.cols), min(layout.rows, layout.cols)
    if shortest > largest or longest > diagonal:  # no pose fits; no float of a huge size
        return [
            f"lattice: a {layout.rows}x{layout.cols} robot does not fit the {arena_m:g} m "
            f"arena in any pose (at most {largest} modules on its shorter side, "
            f"{int(diagonal)} on its longer)"
        ]
    xy = corner_xy_m(layout)
    if ((xy >= radius_m) & (xy <= arena_m - radius_m)).all():
        return []
    span_m = float(np.ptp(xy, axis=0).max()) + 2 * radius_m
    return [
        f"lattice: a {layout.rows}x{layout.cols} robot ({span_m:.2f} m across at heading "
        f"{math.degrees(layout.heading_rad):g} deg, centred at ({cx:g}, {cy:g}) m) does not "
        f"fit the {arena_m:g} m arena: a module would start on or past a wall"
    ]


def max_side(arena_m: float, spacing_m: float, radius_m: float) -> int:
    """The largest N for which some N x N lattice pose can fit the arena: a lattice whose
    side spans (N - 1) spacings is at least that wide in every orientation."""
    return max(1, int((arena_m - 2.0 * radius_m) / spacing_m) + 1)


def layout_problems(rows: object, cols: object, linked: bool = True) -> list[str]:
    """Problems with a lattice size: at least 1 x 1, and no linked chains (spec 2.1; free
    modules may stand in any r x c grid, 1 x N included)."""
    problems = []
    for name, v in (("rows", rows), ("cols", cols)):
        if not isinstance(v, int) or isinstance(v, bool):
            problems.append(f"{name}: expected an integer, got {v!r}")
        elif v < 1:
            problems.append(f"{name}: must be >= 1, got {v}")
    if not problems and linked and (rows == 1) != (cols == 1):
        problems.append(
            f"rows, cols: a {rows} x {cols} chain has no position classes in the source "
            "algorithms (spec 2.1); use 1 x 1 or at least 2 x 2, or free modules "
            '(lattice.links = "none")'
        )
    return problems


def module_id_problems(first_id: object, ids: object, n: int, table: str = "lattice") -> list[str]:
    """Problems with ``lattice.first_id`` and ``lattice.ids`` for ``n`` modules: kilo_uids
    0..65535, one per module, none twice, and not both keys."""
    probs = []
    if not isinstance(first_id, int) or isinstance(first_id, bool):
        probs.append(f"{table}.first_id: expected an integer, got {first_id!r}")
    elif not 0 <= first_id <= KILO_UID_MAX - (n - 1):
        probs.append(
            f"{table}.first_id: expected 0..{KILO_UID_MAX - (n - 1)} (kilo_uid is 16 bits: "
            f"{n} modules from it), got {first_id}"
        )
    if isinstance(ids, (str, bytes)) or not isinstance(ids, (list, tuple)):
        return [*probs, f"{table}.ids: expected a list of {n} integers, got {ids!r}"]
    if not ids:
        return probs
    if first_id != 1:
        probs.append(f"{table}.first_id, {table}.ids: give one (ids names every module's)")
    if len(ids) != n:
        probs.append(f"{table}.ids: expected {n} IDs (one per module, row-major), got {len(ids)}")
    seen: dict[int, int] = {}
    for k, uid in enumerate(ids):
        if not isinstance(uid, int) or isinstance(uid, bool) or not 0 <= uid <= KILO_UID_MAX:
            probs.append(f"{table}.ids[{k}]: expected an integer 0..{KILO_UID_MAX}, got {uid!r}")
        elif uid in seen:
            probs.append(f"{table}.ids[{k}]: {uid} is also {table}.ids[{seen[uid]}]")
        else:
            seen[uid] = k
    return probs

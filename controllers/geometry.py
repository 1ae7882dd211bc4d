"""Lattice geometry seen by one module: position class, neighbours, what it measures.

Everything here follows spec 2.1: IDs 1..r*c row-major, N is the row above,
the robot moves towards lattice NW, right of the motion axis is NE and left is
SW. A module knows its class and its neighbours' IDs from (uid, rows, cols)
alone, before any message.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Literal

from kilotwin.models import checks
from kilotwin.models.layout import layout_problems

# The 8 compass directions in the fixed order of message bytes 1..8 (spec 2.2).
COMPASS: tuple[str, ...] = ("N", "NE", "E", "SE", "S", "SW", "W", "NW")
# (d_row, d_col) of each direction: N is the row above, E the next column.
OFFSETS: dict[str, tuple[int, int]] = {
    "N": (-1, 0),
    "NE": (-1, 1),
    "E": (0, 1),
    "SE": (1, 1),
    "S": (1, 0),
    "SW": (1, -1),
    "W": (0, -1),
    "NW": (-1, -1),
}
# The 3 x 3 neighbourhood in matrix order: index 0 is the module itself, 1..8 follow COMPASS.
NEIGHBOURHOOD: tuple[str, ...] = ("self", *COMPASS)
_INDEX_OF_OFFSET: dict[tuple[int, int], int] = {
    (0, 0): 0,
    **{OFFSETS[name]: k + 1 for k, name in enumerate(COMPASS)},
}

Side = Literal["right", "left", "centre"]
Colour = Literal["white", "blue"]


class PositionClass(enum.Enum):
    """The nine position classes of a 3 x 3 numpad (spec 2.1)."""

    P1 = 1
    P2 = 2
    P3 = 3
    P4 = 4
    P5 = 5
    P6 = 6
    P7 = 7
    P8 = 8
    P9 = 9


@dataclass(frozen=True)
class ClassGeometry:
    """What a module of one class measures: its angle(s) and distances d_i,1..d_i,3.

    ``angles`` lists, for a_i,1 (and a_i,2 for P5), the two neighbours between
    which the angle at the module is taken. ``distances`` names the neighbour of
    d_i,1, d_i,2, d_i,3; None where the class has no such distance.
    """

    cls: PositionClass
    colour: Colour
    side: Side
    angles: tuple[tuple[str, str], ...]
    distances: tuple[str | None, str | None, str | None]

    @property
    def is_white(self) -> bool:
        return self.colour == "white"


# Spec 2.1 table. Whites: d1 right of the motion axis, d2 left. Blues: d1 the
# cell diagonal towards the centre line, d2 (and d3 for P6, P8) the front
# lattice neighbours: the single one for P2, P3, P4, P7; N then W for P6, P8.
GEOMETRY: dict[PositionClass, ClassGeometry] = {
    g.cls: g
    for g in (
        ClassGeometry(PositionClass.P1, "white", "centre", (("E", "S"),), ("E", "S", None)),
        ClassGeometry(PositionClass.P2, "blue", "right", (("W", "S"),), ("SW", "W", None)),
        ClassGeometry(PositionClass.P3, "blue", "right", (("W", "S"),), ("SW", "W", None)),
        ClassGeometry(PositionClass.P4, "blue", "left", (("N", "E"),), ("NE", "N", None)),
        ClassGeometry(
            PositionClass.P5, "white", "centre", (("N", "W"), ("S", "E")), ("NE", "SW", None)
        ),
        ClassGeometry(PositionClass.P6, "blue", "right", (("W", "S"),), ("SW", "N", "W")),
        ClassGeometry(PositionClass.P7, "blue", "left", (("N", "E"),), ("NE", "N", None)),
        ClassGeometry(PositionClass.P8, "blue", "left", (("N", "E"),), ("NE", "N", "W")),
        ClassGeometry(PositionClass.P9, "white", "centre", (("N", "W"),), ("N", "W", None)),
    )
}


def size_problems(rows: object, cols: object) -> list[str]:
    """Problems with a lattice size for the rule controllers: >= 1 x 1 and no chains."""
    return layout_problems(rows, cols)


def _check(uid: int, rows: int, cols: int) -> None:
    problems = size_problems(rows, cols)
    if not problems and (not isinstance(uid, int) or not 1 <= uid <= rows * cols):
        problems.append(f"uid: must be an integer in 1..{rows * cols}, got {uid!r}")
    checks.raise_if(problems, "lattice geometry")


def row_col(uid: int, cols: int) -> tuple[int, int]:
    """(row, column) of module ``uid``: row-major, IDs from 1 (spec 2.1)."""
    return divmod(uid - 1, cols)


def position_class(uid: int, rows: int, cols: int) -> PositionClass | None:
    """The class of module ``uid`` in an r x c robot; None for a 1 x 1 robot.

    Raises ParameterError for chains (1 x c, r x 1) and out-of-range IDs.
    """
    _check(uid, rows, cols)
    if rows == 1 and cols == 1:
        return None
    r, c = row_col(uid, cols)
    return class_from_neighbours(r > 0, r < rows - 1, c > 0, c < cols - 1)


def class_from_neighbours(north: bool, south: bool, west: bool, east: bool) -> PositionClass:
    """The class of a module with these 4-neighbours (numpad layout: P1 has no N and no W)."""
    band_r = 0 if not north else (2 if not south else 1)
    band_c = 0 if not west else (2 if not east else 1)
    return PositionClass(3 * band_r + band_c + 1)


def class_geometry(uid: int, rows: int, cols: int) -> ClassGeometry | None:
    """The measurement table of module ``uid``'s class; None for a 1 x 1 robot."""
    cls = position_class(uid, rows, cols)
    return None if cls is None else GEOMETRY[cls]


def neighbour_ids(uid: int, rows: int, cols: int) -> tuple[int | None, ...]:
    """IDs of the 8 neighbours in COMPASS order (N..NW); None where off the lattice."""
    _check(uid, rows, cols)
    r, c = row_col(uid, cols)
    out: list[int | None] = []
    for name in COMPASS:
        dr, dc = OFFSETS[name]
        rr, cc = r + dr, c + dc
        out.append(rr * cols + cc + 1 if 0 <= rr < rows and 0 <= cc < cols else None)
    return tuple(out)


def neighbourhood_index(offset: tuple[int, int]) -> int | None:
    """Index 0..8 of an offset in the 3 x 3 neighbourhood (0 = self); None outside it."""
    return _INDEX_OF_OFFSET.get(offset)


def compose(first: str, second: str) -> int | None:
    """Neighbourhood index of the module at offset ``first`` + ``second``; None outside.

    Used by localisation: the neighbour at ``first`` reports its distance to its
    own neighbour at ``second``.
    """
    a, b = OFFSETS[first], OFFSETS[second]
    return neighbourhood_index((a[0] + b[0], a[1] + b[1]))


def transpose_direction(name: str) -> str:
    """The direction after swapping the roles of rows and columns (N <-> W, E <-> S, ...).

    Transposing the lattice keeps the motion axis (NW) and swaps right and left.
    """
    dr, dc = OFFSETS[name]
    return NEIGHBOURHOOD[_INDEX_OF_OFFSET[(dc, dr)]]


# The left-right mirror of each class under transposition (P2 <-> P4, P3 <-> P7, P6 <-> P8).
MIRROR: dict[PositionClass, PositionClass] = {
    PositionClass.P1: PositionClass.P1,
    PositionClass.P2: PositionClass.P4,
    PositionClass.P3: PositionClass.P7,
    PositionClass.P4: PositionClass.P2,
    PositionClass.P5: PositionClass.P5,
    PositionClass.P6: PositionClass.P8,
    PositionClass.P7: PositionClass.P3,
    PositionClass.P8: PositionClass.P6,
    PositionClass.P9: PositionClass.P9,
}

"""Position classes, neighbour IDs and the measurement table against the spec 2.1 geometry."""

import math
from collections import Counter

import pytest

from kilotwin.controllers.geometry import (
    COMPASS,
    GEOMETRY,
    MIRROR,
    NEIGHBOURHOOD,
    OFFSETS,
    PositionClass,
    class_geometry,
    compose,
    neighbour_ids,
    position_class,
    row_col,
    transpose_direction,
)
from kilotwin.models.checks import ParameterError

P = PositionClass
SIZES = [(2, 2), (3, 3), (2, 5), (4, 3), (5, 6), (7, 7)]
MOTION = (-1 / math.sqrt(2), 1 / math.sqrt(2))  # lattice NW in the lattice frame (x E, y N)


def _xy(direction: str) -> tuple[float, float]:
    """Unit vector of a compass direction in the lattice frame (x towards E, y towards N)."""
    dr, dc = OFFSETS[direction]
    n = math.hypot(dr, dc)
    return dc / n, -dr / n


def _cross(a, b) -> float:
    return a[0] * b[1] - a[1] * b[0]


def test_3x3_is_the_numpad():
    assert [position_class(i, 3, 3) for i in range(1, 10)] == list(PositionClass)


def test_2x2_has_only_the_corners():
    assert [position_class(i, 2, 2) for i in range(1, 5)] == [P.P1, P.P3, P.P7, P.P9]


@pytest.mark.parametrize("rows,cols", SIZES)
def test_class_counts(rows, cols):
    counts = Counter(position_class(i, rows, cols) for i in range(1, rows * cols + 1))
    assert counts[P.P1] == counts[P.P3] == counts[P.P7] == counts[P.P9] == 1
    assert counts[P.P2] == counts[P.P8] == cols - 2
    assert counts[P.P4] == counts[P.P6] == rows - 2
    assert counts[P.P5] == (rows - 2) * (cols - 2)


def test_1x1_has_no_class():
    assert position_class(1, 1, 1) is None
    assert class_geometry(1, 1, 1) is None
    assert neighbour_ids(1, 1, 1) == (None,) * 8


@pytest.mark.parametrize("rows,cols", [(1, 2), (1, 7), (3, 1)])
def test_chains_rejected_naming_rows_cols(rows, cols):
    with pytest.raises(ParameterError) as err:
        position_class(1, rows, cols)
    assert any(p.startswith("rows, cols:") for p in err.value.problems)


@pytest.mark.parametrize("uid", [0, 10, -1])
def test_uid_out_of_range_rejected(uid):
    with pytest.raises(ParameterError, match="uid"):
        neighbour_ids(uid, 3, 3)


@pytest.mark.parametrize("rows,cols", SIZES)
def test_neighbour_ids_follow_the_spec_formulas(rows, cols):
    c = cols
    formula = {
        "N": -c,
        "S": c,
        "E": 1,
        "W": -1,
        "NE": -c + 1,
        "NW": -c - 1,
        "SE": c + 1,
        "SW": c - 1,
    }
    for i in range(1, rows * cols + 1):
        r, col = row_col(i, cols)
        for name, got in zip(COMPASS, neighbour_ids(i, rows, cols), strict=True):
            dr, dc = OFFSETS[name]
            inside = 0 <= r + dr < rows and 0 <= col + dc < cols
            assert got == (i + formula[name] if inside else None), (i, name)


@pytest.mark.parametrize("rows,cols", SIZES)
def test_every_named_neighbour_exists(rows, cols):
    """The table only names neighbours that every module of that class has."""
    for i in range(1, rows * cols + 1):
        g = class_geometry(i, rows, cols)
        present = {n for n, j in zip(COMPASS, neighbour_ids(i, rows, cols), strict=True) if j}
        used = {n for pair in g.angles for n in pair} | {n for n in g.distances if n}
        assert used <= present, (i, g.cls, used - present)


def test_white_angles_along_the_axis_blue_across():
    for g in GEOMETRY.values():
        for j, k in g.angles:
            a, b = _xy(j), _xy(k)
            bisector = (a[0] + b[0], a[1] + b[1])
            along = abs(_cross(bisector, MOTION)) < 1e-12
            across = abs(bisector[0] * MOTION[0] + bisector[1] * MOTION[1]) < 1e-12
            assert (along, across) == ((True, False) if g.is_white else (False, True)), g.cls
            assert math.isclose(abs(_cross(a, b)), 1.0)  # 90 deg between lattice links


def test_distances_match_the_spec_roles():
    for g in GEOMETRY.values():
        d1, d2, d3 = g.distances
        if g.is_white:
            # d1 right of the motion axis, d2 left (right = clockwise from the motion).
            assert _cross(MOTION, _xy(d1)) < 0 < _cross(MOTION, _xy(d2)), g.cls
            assert d3 is None
        else:
            assert d1 == ("SW" if g.side == "right" else "NE")  # cell diagonal to the centre
            towards_left = _cross(MOTION, _xy(d1)) > 0
            assert towards_left == (g.side == "right")
            fronts = [n for n in (d2, d3) if n]
            assert all(_xy(n)[0] * MOTION[0] + _xy(n)[1] * MOTION[1] > 0 for n in fronts)
            assert len(fronts) == (2 if g.cls in (P.P6, P.P8) else 1)


def test_sides_and_colours():
    assert {c for c, g in GEOMETRY.items() if g.side == "right"} == {P.P2, P.P3, P.P6}
    assert {c for c, g in GEOMETRY.items() if g.side == "left"} == {P.P4, P.P7, P.P8}
    assert {c for c, g in GEOMETRY.items() if g.colour == "white"} == {P.P1, P.P5, P.P9}


def test_compose_offsets():
    assert compose("N", "S") == 0
    assert NEIGHBOURHOOD[compose("N", "E")] == "NE"
    assert NEIGHBOURHOOD[compose("SE", "W")] == "S"
    assert compose("E", "E") is None
    assert compose("NW", "SE") == 0


@pytest.mark.parametrize("rows,cols", SIZES)
def test_transpose_mirrors_classes_and_tables(rows, cols):
    """Swapping the roles of rows and columns swaps right and left (P2 <-> P4, ...)."""
    for i in range(1, rows * cols + 1):
        r, c = row_col(i, cols)
        j = c * rows + r + 1  # the same module in the transposed (cols x rows) robot
        cls = position_class(i, rows, cols)
        assert position_class(j, cols, rows) is MIRROR[cls]
        ids = dict(zip(COMPASS, neighbour_ids(i, rows, cols), strict=True))
        ids_t = dict(zip(COMPASS, neighbour_ids(j, cols, rows), strict=True))
        for name in COMPASS:
            k = ids[name]
            kt = ids_t[transpose_direction(name)]
            assert (k is None) == (kt is None)
            if k is not None:
                rk, ck = row_col(k, cols)
                assert kt == ck * rows + rk + 1
    for cls, g in GEOMETRY.items():
        m = GEOMETRY[MIRROR[cls]]
        assert m.colour == g.colour
        assert {"right": "left", "left": "right", "centre": "centre"}[g.side] == m.side
        assert [{transpose_direction(n) for n in pair} for pair in g.angles] == [
            set(pair) for pair in m.angles
        ]
        assert {transpose_direction(n) for n in g.distances if n} == {n for n in m.distances if n}

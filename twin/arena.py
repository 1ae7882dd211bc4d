"""The 200 x 200 cm arena (spec 1.3): floor and walls in the model, wall-touch test."""

from __future__ import annotations

import mujoco
import numpy as np

from kilotwin.models import names

WALL_HEIGHT_M = 0.05
WALL_THICKNESS_M = 0.01


def add_arena(spec: mujoco.MjSpec, size_m: float) -> None:
    """Centre the floor on the arena and add its four walls (visual: the twin tests touches)."""
    floor = spec.geom(names.FLOOR)
    floor.pos = [0.5 * size_m, 0.5 * size_m, 0.0]
    floor.size = [0.5 * size_m + WALL_THICKNESS_M, 0.5 * size_m + WALL_THICKNESS_M, 0.01]
    half, t = 0.5 * size_m, 0.5 * WALL_THICKNESS_M
    for name, pos, size in (
        ("wall_south", [half, -t, 0], [half + 2 * t, t, WALL_HEIGHT_M / 2]),
        ("wall_north", [half, size_m + t, 0], [half + 2 * t, t, WALL_HEIGHT_M / 2]),
        ("wall_west", [-t, half, 0], [t, half, WALL_HEIGHT_M / 2]),
        ("wall_east", [size_m + t, half, 0], [t, half, WALL_HEIGHT_M / 2]),
    ):
        pos[2] = WALL_HEIGHT_M / 2
        spec.worldbody.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=pos,
            size=size,
            rgba=[0.6, 0.6, 0.65, 1.0],
            contype=0,
            conaffinity=0,
        )


def touching_wall(xy_m: np.ndarray, size_m: float, radius_m: float) -> int | None:
    """Index of the first module whose holder touches a wall, or None."""
    inside = (xy_m >= radius_m) & (xy_m <= size_m - radius_m)
    bad = np.flatnonzero(~inside.all(axis=1))
    return int(bad[0]) if bad.size else None

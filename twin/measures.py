"""The measures of spec 3.4 and the success rules, from module positions (pure numpy).

One module for every user: the twin's summary, the FMU outputs, the reproduce tables
and figures, the tuning objective and the analysis. Positions are (n, 2) arrays (or
(T, n) x and y series) in module-ID order (row-major IDs, spec 2.1), in any planar
frame with the lattice drawn right-handed; angles are measured between
centre-to-centre vectors, as the modules' own IR distances see them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from kilotwin.models import checks
from kilotwin.models import portable_math as pm
from kilotwin.models.layout import layout_problems

if TYPE_CHECKING:
    from kilotwin.twin.scenario import SuccessConfig

# --- shape: link angles and the distortion coefficient ----------------------------------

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
    return np.degrees(pm.atan2_array(np.abs(cross), dot))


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
    sin_d, cos_d = pm.sin_cos(direction_rad)
    return float(cos_d * d[1] - sin_d * d[0])


# --- motion and the success rules (spec 3.1-3.3) --------------------------------------------


def com_path(x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
    """(T, 2) CoM (mean of module positions) at every sample."""
    return np.column_stack([x_m.mean(axis=1), y_m.mean(axis=1)])


class SuccessRule:
    """A scenario's success rule, decided sample by sample on the CoM: the trial stops on it
    (online, twin/trial.py) and :func:`trial_measures` reads a recorded path with it
    (offline), so the two cannot disagree. Its state is :attr:`state` (saved with a trial)."""

    def __init__(self, success: SuccessConfig):
        self.success = success
        self.state: tuple[float | None, float] = (None, 0.0)  # revolution: last angle, swept

    def reached(self, com_x_m: float, com_y_m: float) -> bool:
        """Fold one CoM sample in; True from the first sample at which the rule holds."""
        success = self.success
        if success.kind == "cross_x":
            return com_x_m >= success.x_m
        if success.kind != "revolution":
            return False
        cx, cy = success.centre_m
        angle = pm.atan2(com_y_m - cy, com_x_m - cx)
        last, swept = self.state
        if last is not None:
            swept += float(wrapped_step_rad(angle - last))
        self.state = (angle, swept)
        return abs(swept) >= 2 * math.pi


def first_success_sample(com: np.ndarray, success: SuccessConfig) -> int | None:
    """Index of the first CoM sample at which ``success`` holds (:class:`SuccessRule`)."""
    rule = SuccessRule(success)
    for k, (x, y) in enumerate(com.tolist()):
        if rule.reached(x, y):
            return k
    return None


def crossing_at(t_s: np.ndarray, com: np.ndarray, k: int, x_line_m: float) -> tuple[float, float]:
    """(time, y) where the CoM crosses x = x_line_m between samples k - 1 and k, linearly
    interpolated (sample k itself if it is the first)."""
    if k == 0:
        return float(t_s[0]), float(com[0, 1])
    x0, x1 = com[k - 1, 0], com[k, 0]
    w = (x_line_m - x0) / (x1 - x0) if x1 != x0 else 1.0
    return (
        float(t_s[k - 1] + w * (t_s[k] - t_s[k - 1])),
        float(com[k - 1, 1] + w * (com[k, 1] - com[k - 1, 1])),
    )


def wrapped_step_rad(step_rad: float | np.ndarray) -> float | np.ndarray:
    """An angle step wrapped to [-pi, pi): the turn between two samples of a path."""
    return (step_rad + math.pi) % (2 * math.pi) - math.pi


def mean_speed_m_s(
    t_s: np.ndarray, com: np.ndarray, duration_s: float, sample_s: float = 1.0
) -> float:
    """Spec 3.1: sum of CoM displacements sampled every second, over the trial duration."""
    if duration_s <= 0 or len(t_s) < 2:
        return 0.0
    grid = np.arange(t_s[0], t_s[-1] + 1e-9, sample_s)
    xs = np.interp(grid, t_s, com[:, 0])
    ys = np.interp(grid, t_s, com[:, 1])
    return float(pm.hypot_array(np.diff(xs), np.diff(ys)).sum() / duration_s)


def windowed_speed_m_s(
    t_s: np.ndarray, com: np.ndarray, window_s: float = 10.0
) -> tuple[np.ndarray, np.ndarray]:
    """Spec 3.2: linear speed over consecutive windows: (window mid-times, speeds)."""
    edges = np.arange(t_s[0], t_s[-1] + 1e-9, window_s)
    if edges.size < 2:
        return np.empty(0), np.empty(0)
    xs, ys = np.interp(edges, t_s, com[:, 0]), np.interp(edges, t_s, com[:, 1])
    return 0.5 * (edges[1:] + edges[:-1]), pm.hypot_array(np.diff(xs), np.diff(ys)) / window_s


NET_SPEED_WINDOW_S = 10.0  # spec 3.2's window: 6 cm at 0.6 cm/s, far above the jitter


def net_speed_m_s(t_s: np.ndarray, com: np.ndarray, window_s: float = NET_SPEED_WINDOW_S) -> float:
    """Spec 3.1's speed free of the vibration level's jitter: the CoM's path sampled every
    ``window_s`` instead of every second, i.e. the mean of spec 3.2's windowed speeds.

    A jitter of amplitude a between samples adds about a^2 / d to each sampled step d, so
    a 10 s step (d = 6 cm at 0.6 cm/s) keeps a few-mm jitter below 1 % where a 1 s step
    does not; on the 70 cm circle a 6 cm chord is shorter than its arc by 3e-4 only. A
    trial shorter than one window: its net displacement over its length.
    """
    _, speeds = windowed_speed_m_s(t_s, com, window_s)
    if speeds.size:
        return float(speeds.mean())
    if len(t_s) < 2 or t_s[-1] <= t_s[0]:
        return 0.0
    return pm.hypot(*(float(v) for v in com[-1] - com[0])) / float(t_s[-1] - t_s[0])


def trial_measures(
    traj: dict[str, np.ndarray],
    rows: int,
    cols: int,
    success: SuccessConfig,
    stopped_early: bool,
    linked: bool = True,
) -> dict:
    """success, its time, lateral deviation (None unless success), speed, final distortion
    (None for a lone module and for free modules: no lattice to distort)."""
    t, x, y = traj["t_s"], traj["x_m"], traj["y_m"]
    com = com_path(x, y)
    duration = float(t[-1] - t[0]) if len(t) else 0.0
    out: dict = {"success": False, "success_time_s": None, "lateral_deviation_m": None}
    k = None if stopped_early else first_success_sample(com, success)
    if k is not None and success.kind == "cross_x":
        when, y_m = crossing_at(t, com, k, success.x_m)
        out.update(
            success=True, success_time_s=when, lateral_deviation_m=abs(y_m - success.target_y_m)
        )
    elif k is not None:  # a revolution: at the sample that completes it
        out.update(success=True, success_time_s=float(t[k]))
    if out["success"]:
        duration = out["success_time_s"] - float(t[0])
        keep = t <= out["success_time_s"] + 1e-9
        t, com = t[keep], com[keep]
    out["duration_s"] = duration
    out["speed_m_s"] = mean_speed_m_s(t, com, duration)
    out["net_speed_m_s"] = net_speed_m_s(t, com)
    last = np.column_stack([x[-1], y[-1]]) if len(x) else np.zeros((rows * cols, 2))
    lattice = linked and rows * cols > 1
    out["distortion_deg"] = float(distortion_deg(last, rows, cols)) if lattice else None
    return out


# --- reference paths ----------------------------------------------------------------------


def radius_error_m(
    x_m: np.ndarray, y_m: np.ndarray, centre_m: tuple[float, float], radius_m: float
) -> float | None:
    """RMS distance of the CoM path from a reference circle (None for an empty path)."""
    if len(x_m) == 0:
        return None
    com = com_path(x_m, y_m)
    r = pm.hypot_array(com[:, 0] - centre_m[0], com[:, 1] - centre_m[1])
    return float(np.sqrt(np.mean((r - radius_m) ** 2)))


def windowed_distortion_deg(
    x_m: np.ndarray, y_m: np.ndarray, rows: int, cols: int, front_x_range_m: tuple[float, float]
) -> float | None:
    """Mean distortion while module 1 (the front) is strictly between two x lines, or None."""
    front_x = x_m[:, 0]
    keep = (front_x > front_x_range_m[0]) & (front_x < front_x_range_m[1])
    if not keep.any():
        return None
    return float(np.mean(distortion_series_deg(x_m[keep], y_m[keep], rows, cols)))


# --- where the time goes: slots and the CoM's lost progress (issue 15) -------------------

SLOT_KINDS = ("move", "turn", "stop")  # as controllers/slots.py; codes 0, 1, 2 below


def slot_summary(counts: list[dict[str, int]], classes: list[str]) -> dict:
    """Slots summed over modules and per class: ``{"move", "turn", "stop", "by_class"}``.

    ``counts[m]`` is module ``m``'s slots by kind, ``classes[m]`` its position class
    (``"P1"``..``"P9"``; ``"alone"`` for a 1 x 1 robot).
    """
    if len(counts) != len(classes):
        raise ValueError(f"slot_summary: {len(counts)} counts for {len(classes)} classes")
    total = dict.fromkeys(SLOT_KINDS, 0)
    by_class: dict[str, dict[str, int]] = {}
    for c, cls in zip(counts, classes, strict=True):
        row = by_class.setdefault(cls, dict.fromkeys(SLOT_KINDS, 0))
        for kind in SLOT_KINDS:
            total[kind] += int(c[kind])
            row[kind] += int(c[kind])
    return {**total, "by_class": dict(sorted(by_class.items()))}


def pace_breakdown(
    t_s: np.ndarray,
    x_m: np.ndarray,
    y_m: np.ndarray,
    heading_rad: np.ndarray,
    kind: np.ndarray,
    free_speed_m_s: float,
    direction_rad: float = 0.0,
    along_force_n: np.ndarray | None = None,
) -> dict:
    """Where the CoM's progress along ``direction_rad`` is lost, against every module
    running free at ``free_speed_m_s`` for the whole time.

    ``kind`` (T-1, n) is each module's slot kind over each sample interval (0 move,
    1 corrective turn, 2 stop). Per module and interval the ideal advance is
    v0 dt; what it falls short by is booked to its slot kind: a stop slot loses v0 dt
    less what neighbours drag it forward; a turn slot v0 dt less its advance; a move
    slot v0 dt (1 - cos heading error) to misalignment and the rest (v0 dt cos - dx:
    springs holding it back, spin-up, drive response) to coupling. The losses add up
    to ideal - CoM progress exactly (the CoM advance is the mean module advance).
    ``along_force_n`` (T-1, n), optional: the spring force on each module along the
    direction; its mean per kind shows who pulls whom. Lengths in m, forces in N.
    """
    t = np.asarray(t_s, dtype=float)
    x, y, h = (np.asarray(a, dtype=float) for a in (x_m, y_m, heading_rad))
    k = np.asarray(kind)
    n_int, n = len(t) - 1, x.shape[1] if x.ndim == 2 else 0
    if n_int < 1 or x.shape != (n_int + 1, n) or y.shape != x.shape or h.shape != x.shape:
        raise ValueError("pace_breakdown: t_s (T,) and x_m, y_m, heading_rad (T, n), T >= 2")
    if k.shape != (n_int, n) or not np.isin(k, (0, 1, 2)).all():
        raise ValueError("pace_breakdown: kind must be (T-1, n) codes 0 move, 1 turn, 2 stop")
    if not free_speed_m_s > 0:
        raise ValueError(f"pace_breakdown: free_speed_m_s must be > 0, got {free_speed_m_s}")
    e = np.array(pm.sin_cos(direction_rad)[::-1])
    dt = np.diff(t)[:, None] * np.ones((1, n))
    dx = np.diff(x, axis=0) * e[0] + np.diff(y, axis=0) * e[1]  # (T-1, n) advance
    ideal = free_speed_m_s * dt
    cos_err = pm.sin_cos_array(h[:-1] - direction_rad)[1]
    move, turn, stop = (k == 0), (k == 1), (k == 2)
    losses = {
        "stop": float(((ideal - dx) * stop).sum() / n),
        "turn": float(((ideal - dx) * turn).sum() / n),
        "move_heading": float((ideal * (1.0 - cos_err) * move).sum() / n),
        "move_coupling": float(((ideal * cos_err - dx) * move).sum() / n),
    }
    total_t = float(dt.sum())
    out = {
        "free_speed_m_s": float(free_speed_m_s),
        "duration_s": float(t[-1] - t[0]),
        "ideal_m": float(ideal.sum() / n),
        "progress_m": float(dx.sum() / n),
        "losses_m": losses,
        "time_share": {
            name: float((dt * mask).sum() / total_t)
            for name, mask in zip(SLOT_KINDS, (move, turn, stop), strict=True)
        },
        "advance_m": {  # what modules gained while in each kind (CoM share)
            name: float((dx * mask).sum() / n)
            for name, mask in zip(SLOT_KINDS, (move, turn, stop), strict=True)
        },
    }
    if along_force_n is not None:
        f = np.asarray(along_force_n, dtype=float)
        if f.shape != k.shape:
            raise ValueError("pace_breakdown: along_force_n must be (T-1, n) like kind")
        out["mean_along_force_n"] = {
            name: float(f[mask].mean()) if mask.any() else None
            for name, mask in zip(SLOT_KINDS, (move, turn, stop), strict=True)
        }
    return out

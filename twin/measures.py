"""The measures of spec 3.4 computed from a tracked trajectory."""

from __future__ import annotations

import math

import numpy as np

from kilotwin.analysis.metrics import distortion_deg
from kilotwin.twin.scenario import SuccessConfig


def com_path(x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
    """(T, 2) CoM (mean of module positions) at every sample."""
    return np.column_stack([x_m.mean(axis=1), y_m.mean(axis=1)])


def crossing(t_s: np.ndarray, com: np.ndarray, x_line_m: float) -> tuple[float, float] | None:
    """(time, y) where the CoM first reaches x >= x_line_m, linearly interpolated."""
    idx = np.flatnonzero(com[:, 0] >= x_line_m)
    if idx.size == 0:
        return None
    k = int(idx[0])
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


def revolution_time(
    t_s: np.ndarray, com: np.ndarray, centre_m: tuple[float, float]
) -> float | None:
    """Time when the CoM has swept a full turn about ``centre_m`` (either sense), or None.

    The swept angle is the running sum of the wrapped steps between samples, the same
    sum the twin accumulates sample by sample to stop a trial (twin.run.Trial).
    """
    if len(t_s) < 2:
        return None
    angle = np.arctan2(com[:, 1] - centre_m[1], com[:, 0] - centre_m[0])
    swept = np.abs(np.cumsum(wrapped_step_rad(np.diff(angle))))
    idx = np.flatnonzero(swept >= 2 * math.pi)
    return float(t_s[idx[0] + 1]) if idx.size else None


def mean_speed_m_s(
    t_s: np.ndarray, com: np.ndarray, duration_s: float, sample_s: float = 1.0
) -> float:
    """Spec 3.1: sum of CoM displacements sampled every second, over the trial duration."""
    if duration_s <= 0 or len(t_s) < 2:
        return 0.0
    grid = np.arange(t_s[0], t_s[-1] + 1e-9, sample_s)
    xs = np.interp(grid, t_s, com[:, 0])
    ys = np.interp(grid, t_s, com[:, 1])
    return float(np.hypot(np.diff(xs), np.diff(ys)).sum() / duration_s)


def windowed_speed_m_s(
    t_s: np.ndarray, com: np.ndarray, window_s: float = 10.0
) -> tuple[np.ndarray, np.ndarray]:
    """Spec 3.2: linear speed over consecutive windows: (window mid-times, speeds)."""
    edges = np.arange(t_s[0], t_s[-1] + 1e-9, window_s)
    if edges.size < 2:
        return np.empty(0), np.empty(0)
    xs, ys = np.interp(edges, t_s, com[:, 0]), np.interp(edges, t_s, com[:, 1])
    return 0.5 * (edges[1:] + edges[:-1]), np.hypot(np.diff(xs), np.diff(ys)) / window_s


def trial_measures(
    traj: dict[str, np.ndarray], rows: int, cols: int, success: SuccessConfig, stopped_early: bool
) -> dict:
    """success, its time, lateral deviation (None unless success), speed, final distortion."""
    t, x, y = traj["t_s"], traj["x_m"], traj["y_m"]
    com = com_path(x, y)
    duration = float(t[-1] - t[0]) if len(t) else 0.0
    out: dict = {"success": False, "success_time_s": None, "lateral_deviation_m": None}
    if success.kind == "cross_x":
        hit = crossing(t, com, success.x_m)
        if hit is not None and not stopped_early:
            out.update(
                success=True,
                success_time_s=hit[0],
                lateral_deviation_m=abs(hit[1] - success.target_y_m),
            )
    elif success.kind == "revolution":
        when = revolution_time(t, com, success.centre_m)
        if when is not None and not stopped_early:
            out.update(success=True, success_time_s=when)
    if out["success"]:
        duration = out["success_time_s"] - float(t[0])
        keep = t <= out["success_time_s"] + 1e-9
        t, com = t[keep], com[keep]
    out["duration_s"] = duration
    out["speed_m_s"] = mean_speed_m_s(t, com, duration)
    last = np.column_stack([x[-1], y[-1]]) if len(x) else np.zeros((rows * cols, 2))
    out["distortion_deg"] = float(distortion_deg(last, rows, cols)) if rows * cols > 1 else None
    return out

"""The overhead system: a tracker that samples every module's pose, and ARK, which
sends addressed messages (the trajectory bit) and broadcasts commands on events.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kilotwin.twin.scenario import OverheadConfig, PathConfig


def robot_heading_rad(headings_rad: np.ndarray) -> float:
    """Circular mean of the module headings: the robot's direction of travel."""
    return math.atan2(float(np.sin(headings_rad).sum()), float(np.cos(headings_rad).sum()))


def nearest_path_point(path: PathConfig, xy_m: np.ndarray) -> np.ndarray:
    """The point of the reference path closest to ``xy_m``."""
    p = np.asarray(path.point_m, dtype=float)
    if path.kind == "line":
        d = np.array(
            [math.cos(math.radians(path.direction_deg)), math.sin(math.radians(path.direction_deg))]
        )
        return p + d * float((xy_m - p) @ d)
    if path.kind == "circle":
        offset = xy_m - p
        norm = float(np.linalg.norm(offset))
        if norm < 1e-12:
            return p + np.array([path.radius_m, 0.0])
        return p + offset * (path.radius_m / norm)
    raise ValueError(f"path.kind: no reference path ({path.kind!r})")


def path_side(path: PathConfig, com_xy_m: np.ndarray, heading_rad: float) -> str:
    """'left' or 'right': where the reference path lies seen from the CoM (spec 2.5)."""
    q = nearest_path_point(path, com_xy_m) - com_xy_m
    cross = math.cos(heading_rad) * q[1] - math.sin(heading_rad) * q[0]
    return "left" if cross >= 0.0 else "right"


@dataclass
class ArkMessage:
    """One overhead message: when, to whom (None = broadcast), what."""

    t_s: float
    module_index: int | None
    message: dict[str, Any]


@dataclass
class Ark:
    """The ARK programme of a scenario: the periodic trajectory bit and one-shot events."""

    config: OverheadConfig
    n_modules: int
    _next_feedback_s: float = 0.0
    _fired: list[bool] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._fired = [False] * len(self.config.events)

    def update(self, t_s: float, xy_m: np.ndarray, headings_rad: np.ndarray) -> list[ArkMessage]:
        """Messages due at ``t_s`` given the tracked poses."""
        out: list[ArkMessage] = []
        cfg = self.config
        if cfg.path.kind != "none" and t_s >= self._next_feedback_s - 1e-9:
            self._next_feedback_s += cfg.feedback_period_s
            side = path_side(cfg.path, xy_m.mean(axis=0), robot_heading_rad(headings_rad))
            targets = [0] if cfg.feedback_to == "front" else list(range(self.n_modules))
            out += [ArkMessage(t_s, m, {"target": side}) for m in targets]
        if cfg.broadcast_state:  # oracle controllers only (central-mpc): not on a real ARK
            tracked = {"t_s": t_s, "xy_m": xy_m.copy(), "heading_rad": headings_rad.copy()}
            out.append(ArkMessage(t_s, None, {"tracked": tracked}))
        for k, event in enumerate(cfg.events):
            if self._fired[k]:
                continue
            value = {
                "front_x_m": float(xy_m[0, 0]),
                "com_x_m": float(xy_m[:, 0].mean()),
                "time_s": t_s,
            }[event.quantity]
            if value > event.above:
                self._fired[k] = True
                out.append(ArkMessage(t_s, None, dict(event.message)))
        return out

    def get_state(self) -> dict:
        return {"next_feedback_s": self._next_feedback_s, "fired": list(self._fired)}

    def set_state(self, state: dict) -> None:
        self._next_feedback_s = state["next_feedback_s"]
        self._fired = list(state["fired"])

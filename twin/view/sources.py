"""Where the viewer's frames come from: a trial running now, or one recorded by ``run``.

Both give the display model, the scenario, and ``frame()``: module poses and colours at
the current time plus what ARK tells the robot. The live source steps its own ``Trial``
(the one stepping call every user shares), so what is watched is the trial ``run``
would produce with the same scenario and seed.
"""

from __future__ import annotations

import contextlib
import json
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from kilotwin.models.kilobot import KilobotParams
from kilotwin.twin.overhead import path_side
from kilotwin.twin.scenario import Scenario, file_relative, scenario_from_mapping
from kilotwin.twin.trial import StopReason, Trial
from kilotwin.twin.view.scene import (
    class_rgba,
    display_model,
    led_rgba,
    set_poses,
    view_extent_m,
)
from kilotwin.twin.world import Divergence


@dataclass(frozen=True)
class Frame:
    """What is shown at one instant."""

    t_s: float
    xy_m: np.ndarray  # (n, 2)
    heading_rad: np.ndarray  # (n,)
    rgba: np.ndarray  # (n, 4) module colours
    ark_side: str | None  # where ARK says the path lies ('left'/'right'), None: no path
    status: str  # 'running', or how the trial ended


def ark_side(scenario: Scenario, xy_m: np.ndarray) -> str | None:
    """The trajectory bit ARK sends for these positions (None when the scenario has no path)."""
    path = scenario.overhead.path
    if path.kind == "none":
        return None
    return path_side(path, xy_m.mean(axis=0))


class LiveSource:
    """A trial stepped on demand; colours are the modules' LEDs."""

    colour_meaning = "LED"

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.trial = Trial(scenario)
        world = self.trial.world
        self.model = display_model(
            world.model, world.com_xy_m(), view_extent_m(world.n_modules, world.layout.spacing_m)
        )
        self.data = mujoco.MjData(self.model)
        self.status = "running"
        self.start_s = 0.0
        self.end_s = scenario.duration_s
        self._sync_display()

    @property
    def time_s(self) -> float:
        return self.trial.world.time_s

    @property
    def finished(self) -> bool:
        return self.status != "running"

    def advance(self, until_s: float) -> None:
        """Step the trial to ``until_s`` (capped at its time limit), noting how it ends."""
        if self.finished:
            return
        until_s = min(until_s, self.scenario.duration_s)
        try:
            reason = self.trial.advance(until_s)
        except Divergence as err:
            reason, self.trial.stop_message = StopReason.DIVERGED, str(err)
        if reason is None and self.trial.steps_until(self.scenario.duration_s) == 0:
            reason, self.trial.stop_message = StopReason.TIMEOUT, "time limit reached"
        if reason is not None:
            self.status = f"{reason.value}: {self.trial.stop_message}"
            self.end_s = self.time_s
        self._sync_display()

    def _sync_display(self) -> None:
        world = self.trial.world
        self.data.qpos[:] = world.data.qpos
        self.data.time = world.data.time
        mujoco.mj_forward(self.model, self.data)  # kinematics and spring (tendon) paths

    def frame(self) -> Frame:
        world = self.trial.world
        xy, heading = world.module_xy_m(), world.module_heading_rad()
        return Frame(
            self.time_s,
            xy,
            heading,
            led_rgba(self.trial.runtime.colors()),
            ark_side(self.scenario, xy),
            self.status,
        )


@contextlib.contextmanager
def _naming(path: Path, what: str):
    """Any error reading ``path`` (a truncated .npz, bad JSON, XML) as one ParameterError
    naming the file (np.load alone raises zipfile, pickle, EOF and key errors)."""
    from kilotwin.models.checks import ParameterError

    try:
        yield
    except ParameterError:
        raise
    except Exception as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else ""
        raise ParameterError(
            [f"{path}: {what} ({type(err).__name__}: {first})"], "run folder"
        ) from err


class RecordedSource:
    """A run folder replayed at any time in its record; colours are the recorded LEDs
    (``led_rgb``), or the position classes for a record whose LEDs were never lit."""

    def __init__(self, run_dir: Path):
        run_dir = Path(run_dir)
        missing = [
            f
            for f in ("model.xml", "trajectory.npz", "scenario.json")
            if not (run_dir / f).is_file()
        ]
        if missing:
            raise FileNotFoundError(
                f"{run_dir} has no {', '.join(missing)} (not a folder written by `kilotwin run`?)"
            )
        with _naming(run_dir / "scenario.json", "not a scenario"):
            data = json.loads((run_dir / "scenario.json").read_text())
        data = file_relative(data, run_dir)  # the run's copies of its inputs, beside it
        self.scenario = scenario_from_mapping(data, str(run_dir / "scenario.json"))
        with (
            _naming(run_dir / "trajectory.npz", "not a trajectory"),
            np.load(run_dir / "trajectory.npz") as traj,
        ):
            self.t_s = traj["t_s"]
            self.x_m, self.y_m = traj["x_m"], traj["y_m"]
            heading = traj["heading_rad"]
            if self.t_s.size == 0 or not self.x_m.shape == self.y_m.shape == heading.shape:
                raise ValueError("no samples, or arrays of different shapes")
            self.heading_rad = np.unwrap(heading, axis=0)
            led = traj["led_rgb"] if "led_rgb" in traj.files else None
            summary = run_dir / "summary.json"
        with _naming(summary, "not a run summary"):
            self.status = (
                json.loads(summary.read_text()).get("status", "recorded")
                if summary.is_file()
                else "recorded"
            )
        with _naming(run_dir / "model.xml", "not a model"):
            model = mujoco.MjModel.from_xml_path(str(run_dir / "model.xml"))
        lat = self.scenario.lattice
        start_xy = np.array([self.x_m[0].mean(), self.y_m[0].mean()])
        self.model = display_model(
            model, start_xy, view_extent_m(lat.rows * lat.cols, KilobotParams().rest_spacing_m)
        )
        self.data = mujoco.MjData(self.model)
        lat = self.scenario.lattice
        self._led = led if led is not None and led.any() else None  # never lit: classes
        self.colour_meaning = "LED" if self._led is not None else "position class"
        self._rgba = class_rgba(lat.rows, lat.cols)
        self.start_s, self.end_s = float(self.t_s[0]), float(self.t_s[-1])
        self.time_s = self.start_s
        self.seek(self.start_s)

    def poses(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Module positions (n, 2) and headings (n,) at ``t_s``, linearly interpolated."""
        n = self.x_m.shape[1]
        xy = np.column_stack(
            [
                [np.interp(t_s, self.t_s, self.x_m[:, m]) for m in range(n)],
                [np.interp(t_s, self.t_s, self.y_m[:, m]) for m in range(n)],
            ]
        )
        heading = np.array([np.interp(t_s, self.t_s, self.heading_rad[:, m]) for m in range(n)])
        return xy, heading

    def seek(self, t_s: float) -> None:
        """Show the record at ``t_s`` (clamped to the recorded span)."""
        self.time_s = float(np.clip(t_s, self.start_s, self.end_s))
        xy, heading = self.poses(self.time_s)
        set_poses(self.model, self.data, xy, heading)
        self.data.time = self.time_s
        mujoco.mj_forward(self.model, self.data)  # kinematics and spring (tendon) paths

    def frame(self) -> Frame:
        xy, heading = self.poses(self.time_s)
        status = self.status if self.time_s >= self.end_s else "replay"
        rgba = self._rgba
        if self._led is not None:  # the LED of the last sample at or before now
            k = max(0, int(np.searchsorted(self.t_s, self.time_s, "right")) - 1)
            rgba = led_rgba(self._led[k])
        return Frame(self.time_s, xy, heading, rgba, ark_side(self.scenario, xy), status)


def disc_radius_m() -> float:
    """Radius of the coloured disc drawn on each module (most of its holder plate)."""
    return 0.8 * KilobotParams().holder_radius_m

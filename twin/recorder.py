"""Writes the tracked trajectory as it is produced, so an interrupted or diverged run
keeps what it recorded: rows are appended to ``trajectory.partial`` (float64) and
turned into ``trajectory.npz`` when the run ends, or by ``recover`` afterwards.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

PARTIAL = "trajectory.partial"
FINAL = "trajectory.npz"
EVENTS = "events.jsonl"
META = "trajectory.meta.json"


class Recorder:
    """In-memory trajectory of n modules, mirrored to disk when ``out_dir`` is given."""

    def __init__(self, n_modules: int, out_dir: Path | None = None, flush_every: int = 20):
        self.n = n_modules
        self.out_dir = out_dir
        self._rows: list[np.ndarray] = []
        self._led: list[np.ndarray] = []  # (n, 3) LED colours (0..3) at each sample, if given
        self._flush_every = flush_every
        self._unflushed = 0
        self._file = None
        self._events = None
        self._arrays: tuple[int, dict] | None = None  # (rows, arrays) built last
        self.files: tuple[str, ...] = ()  # what it writes in out_dir (truncated when opened)
        if out_dir is not None:
            self.files = (PARTIAL, EVENTS, META)
            out_dir.mkdir(parents=True, exist_ok=True)
            self._file = open(out_dir / PARTIAL, "wb")  # noqa: SIM115 (closed in close())
            self._events = open(out_dir / EVENTS, "w")  # noqa: SIM115
            (out_dir / META).write_text(json.dumps({"n_modules": n_modules}))

    def sample(
        self,
        t_s: float,
        xy_m: np.ndarray,
        heading_rad: np.ndarray,
        led_rgb: np.ndarray | None = None,
    ) -> None:
        """One tracker sample; ``led_rgb`` (n, 3) the LED colours then (kept in memory only)."""
        row = np.concatenate([[t_s], xy_m[:, 0], xy_m[:, 1], heading_rad])
        self._rows.append(row)
        if led_rgb is not None:
            self._led.append(np.asarray(led_rgb, dtype=np.uint8))
        if self._file is not None:
            self._file.write(row.astype(np.float64).tobytes())
            self._unflushed += 1
            if self._unflushed >= self._flush_every:
                self._file.flush()
                self._unflushed = 0

    def event(self, t_s: float, kind: str, **details: Any) -> None:
        if self._events is not None:
            self._events.write(json.dumps({"t_s": t_s, "kind": kind, **details}) + "\n")
            self._events.flush()

    def arrays(self) -> dict[str, np.ndarray]:
        """The trajectory; ``led_rgb`` (T, n, 3) too when every sample gave the LEDs.
        Built once for the rows so far (close() writes what the caller then gets)."""
        if self._arrays is not None and self._arrays[0] == len(self._rows):
            return dict(self._arrays[1])
        out = rows_to_arrays(np.array(self._rows).reshape(-1, 1 + 3 * self.n), self.n)
        if self._led and len(self._led) == len(self._rows):
            out["led_rgb"] = np.stack(self._led)
        self._arrays = (len(self._rows), out)
        return dict(out)

    def close(self) -> None:
        """Write trajectory.npz and remove the partial file."""
        if self._file is None:
            return
        self._file.close()
        self._events.close()
        staged = self.out_dir / f".{FINAL}.{os.getpid()}.tmp"
        with open(staged, "wb") as fh:  # a file object: savez adds no .npz to the name
            np.savez(fh, **self.arrays())
        os.replace(staged, self.out_dir / FINAL)  # whole, or not there
        (self.out_dir / PARTIAL).unlink(missing_ok=True)
        self._file = None


def rows_to_arrays(rows: np.ndarray, n: int) -> dict[str, np.ndarray]:
    return {
        "t_s": rows[:, 0].copy(),
        "x_m": rows[:, 1 : 1 + n].copy(),
        "y_m": rows[:, 1 + n : 1 + 2 * n].copy(),
        "heading_rad": rows[:, 1 + 2 * n :].copy(),
    }


def recover(out_dir: Path) -> dict[str, np.ndarray]:
    """Trajectory of an interrupted run from its partial file (whole rows only)."""
    n = json.loads((out_dir / META).read_text())["n_modules"]
    raw = np.frombuffer((out_dir / PARTIAL).read_bytes(), dtype=np.float64)
    width = 1 + 3 * n
    rows = raw[: raw.size // width * width].reshape(-1, width)
    return rows_to_arrays(rows, n)

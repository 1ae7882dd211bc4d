"""Cross-level validation: the same scenario and seeds at each fidelity level, compared.

Per level: mean speed (spec 3.1, and its net form over 10 s samples, over all seeds and
over the successful ones), final distortion and heading drift (means over seeds), and the
RMS separation of its CoM path from the highest level's path on the same seed (the
highest level named, in the order of ``FIDELITIES``: vibration, contact, planar).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kilotwin.models import checks
from kilotwin.models import portable_math as pm
from kilotwin.models.fidelity import FIDELITIES, fidelity_problems
from kilotwin.twin.run import run
from kilotwin.twin.scenario import BUILTIN, builtin

RESULT_FILE = "compare_levels.json"
FIGURE_FILE = "com_paths.png"


@dataclass(frozen=True)
class CompareConfig:
    """Which scenario, lattice, seeds, duration and levels to compare."""

    rows: int
    cols: int
    seeds: int = 3
    duration_s: float = 30.0
    levels: tuple[str, ...] = tuple(FIDELITIES)
    scenario: str = "straight"
    base_seed: int = 0

    def problems(self) -> list[str]:
        probs = checks.positive(
            {"rows": self.rows, "cols": self.cols, "seeds": self.seeds}
        ) + checks.positive({"duration_s": self.duration_s})
        if self.scenario not in BUILTIN:
            probs.append(
                f"scenario: unknown built-in {self.scenario!r}; known: {', '.join(BUILTIN)}"
            )
        if not self.levels:
            probs.append("levels: name at least one level")
        for name in self.levels:
            probs += fidelity_problems(name)
        if len(set(self.levels)) != len(self.levels):
            probs.append(f"levels: a level is named twice in {list(self.levels)}")
        if not probs:  # each level's scenario (arena fit, duration), before any trial runs
            for level in self.levels:
                sc = builtin(self.scenario, self.rows, self.cols)
                found = sc.replace(fidelity=level, duration_s=self.duration_s).problems()
                probs += [p for p in found if p not in probs]
        return probs

    def validate(self) -> CompareConfig:
        checks.raise_if(self.problems(), "compare-levels")
        return self

    @property
    def reference(self) -> str:
        """The highest level named: the one the others' paths are compared with."""
        return min(self.levels, key=list(FIDELITIES).index)

    def ordered_levels(self) -> list[str]:
        return sorted(self.levels, key=list(FIDELITIES).index)


def _com(traj: dict[str, np.ndarray]) -> np.ndarray:
    """(T, 2) centre of mass of equal modules at the tracker samples."""
    return np.stack([traj["x_m"].mean(axis=1), traj["y_m"].mean(axis=1)], axis=1)


def _mean_heading_rad(headings_rad: np.ndarray) -> float:
    sin_h, cos_h = pm.sin_cos_array(headings_rad)
    return pm.atan2(float(sin_h.mean()), float(cos_h.mean()))


def heading_drift_deg(traj: dict[str, np.ndarray]) -> float:
    """Change of the lattice's mean heading (circular mean of the modules'), start to end."""
    h = traj["heading_rad"]
    start, end = (
        pm.atan2(*(float(v.mean()) for v in pm.sin_cos_array(row))) for row in (h[0], h[-1])
    )
    return math.degrees(math.remainder(end - start, 2 * math.pi))


def path_rms_m(com: np.ndarray, reference: np.ndarray) -> float:
    """RMS distance between two CoM paths sampled at the same times (shorter length)."""
    n = min(len(com), len(reference))
    return float(np.sqrt(np.mean(np.sum((com[:n] - reference[:n]) ** 2, axis=1))))


def compare_levels(config: CompareConfig, out_dir: str | Path | None = None) -> dict:
    """Run the same scenario and seeds at each fidelity level and compare them.

    Per level: mean speed (spec 3.1, and its net form over 10 s samples, over all seeds
    and the successful ones), final distortion, heading drift and the RMS separation of
    the CoM path from the highest level's (same seed), with each seed's figures, as a
    dict; with ``out_dir``, written to ``compare_levels.json`` and ``com_paths.png``.
    """
    config.validate()
    seeds = [config.base_seed + k for k in range(config.seeds)]
    base = builtin(config.scenario, config.rows, config.cols).replace(duration_s=config.duration_s)
    paths: dict[str, list[np.ndarray]] = {}
    per_seed: dict[str, list[dict]] = {}
    for level in config.ordered_levels():
        paths[level], per_seed[level] = [], []
        for seed in seeds:
            result = run(base.replace(fidelity=level, seed=seed))
            s = result.summary
            paths[level].append(_com(result.trajectory))
            per_seed[level].append(
                {
                    "seed": seed,
                    "status": s["status"],
                    "speed_m_s": s["speed_m_s"],
                    "net_speed_m_s": s["net_speed_m_s"],
                    "success": bool(s["success"]),
                    "distortion_deg": s["distortion_deg"],
                    "heading_drift_deg": heading_drift_deg(result.trajectory),
                    "wall_s": s["wall_s"],
                }
            )
    ref = config.reference
    levels = {}
    for level in config.ordered_levels():
        for k, row in enumerate(per_seed[level]):
            row["path_rms_m"] = path_rms_m(paths[level][k], paths[ref][k])
        rows = per_seed[level]
        levels[level] = {
            key: _mean([r[key] for r in rows])
            for key in (
                "speed_m_s",
                "net_speed_m_s",
                "distortion_deg",
                "heading_drift_deg",
                "path_rms_m",
            )
        }
        levels[level]["net_speed_success_m_s"] = _mean(
            [r["net_speed_m_s"] for r in rows if r["success"]]
        )
        levels[level]["per_seed"] = rows
    out = {
        "scenario": config.scenario,
        "size": f"{config.rows}x{config.cols}",
        "duration_s": config.duration_s,
        "seeds": seeds,
        "reference": ref,
        "levels": levels,
    }
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / RESULT_FILE).write_text(json.dumps(out, indent=2) + "\n")
        plot_paths(paths, seeds, out_dir / FIGURE_FILE, title=f"{out['size']} {config.scenario}")
    return out


def _mean(values: list[float | None]) -> float | None:
    valid = [v for v in values if v is not None]
    return float(np.mean(valid)) if valid else None


def brief(result: dict) -> dict:
    """The ``--json`` form: per level, speed, final distortion and path separation."""
    keys = ("speed_m_s", "net_speed_m_s", "net_speed_success_m_s", "distortion_deg", "path_rms_m")
    return {"levels": {lv: {k: v[k] for k in keys} for lv, v in result["levels"].items()}}


def table(result: dict) -> str:
    """A Markdown table of the per-level means."""
    lines = [
        "| level | speed cm/s | net speed cm/s | net speed, successes cm/s | distortion deg "
        "| heading drift deg | CoM path RMS cm |",
        "|---|---|---|---|---|---|---|",
    ]
    for level, v in result["levels"].items():
        dist = "n/a" if v["distortion_deg"] is None else f"{v['distortion_deg']:.1f}"
        wins = v.get("net_speed_success_m_s")
        net_wins = "n/a" if wins is None else f"{100 * wins:.3f}"
        lines.append(
            f"| {level} | {100 * v['speed_m_s']:.3f} | {100 * v['net_speed_m_s']:.3f} | "
            f"{net_wins} | {dist} | "
            f"{v['heading_drift_deg']:+.1f} | {100 * v['path_rms_m']:.2f} |"
        )
    return "\n".join(lines)


def plot_paths(
    paths: dict[str, list[np.ndarray]], seeds: list[int], path: Path, title: str
) -> None:
    """CoM paths of every level (colour) and seed (line style), relative to the start."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    styles = ["-", "--", ":", "-."]
    fig, ax = plt.subplots(figsize=(7, 4))
    for c, (level, coms) in enumerate(paths.items()):
        for k, com in enumerate(coms):
            rel = 100 * (com - com[0])
            label = level if k == 0 else None
            ax.plot(rel[:, 0], rel[:, 1], styles[k % 4], color=f"C{c}", lw=1.2, label=label)
    ax.set_xlabel("x from start (cm)")
    ax.set_ylabel("y from start (cm)")
    ax.set_title(f"{title}: CoM paths, seeds {seeds[0]}-{seeds[-1]} (line style = seed)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)

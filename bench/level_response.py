"""A single module's response to what a lattice does to it, at every fidelity level.

Two curves per level (noise off, seed 0, settle 1 s, window 4 s, as
calibration.measure_motion): the turn rate against a left/right duty imbalance
(left = d (1 + x / 2), right = d (1 - x / 2), d the calibrated duty), and the
forward and lateral speed (and the turn rate) against a constant external force along and across the
heading (a stretched spring pulls with a few mN). Prints a table and draws the
figure of docs/models.md.

    python3 bench/level_response.py [--out docs/img/level_response.png]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from bench_figure import save_figure  # noqa: E402

from kilotwin.models.calibration import ModuleSetup, measure_motion  # noqa: E402
from kilotwin.models.fidelity import FIDELITIES  # noqa: E402

IMBALANCES = (-0.04, -0.02, -0.01, 0.0, 0.01, 0.02, 0.04)  # (left - right) / duty
FORCES_N = (-0.004, -0.002, 0.0, 0.002, 0.004)  # body frame


def curves(level: str) -> dict[str, list[tuple[float, float]]]:
    """(x, response) points: turn vs imbalance, forward vs Fx, lateral and turn vs Fy."""
    setup = ModuleSetup(level)
    d = setup.calibrated_duty()
    turn = []
    for x in IMBALANCES:
        m = measure_motion(setup, (d * (1 + x / 2), d * (1 - x / 2)))
        turn.append((x, m.turn_rate_deg_s))
    along, across, yaw = [], [], []
    for f in FORCES_N:
        m = measure_motion(setup, (d, d), body_wrench=(f, 0.0, 0.0))
        along.append((f, m.forward_speed_m_s))
        m = measure_motion(setup, (d, d), body_wrench=(0.0, f, 0.0))
        across.append((f, m.lateral_speed_m_s))
        yaw.append((f, m.turn_rate_deg_s))
    return {"turn": turn, "along": along, "across": across, "yaw": yaw}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/img/level_response.png"))
    args = parser.parse_args()
    results = {level: curves(level) for level in FIDELITIES}
    print(
        "| level | turn deg/s at imbalance "
        + " / ".join(f"{x:+.0%}" for x in IMBALANCES)
        + " | forward cm/s at Fx "
        + " / ".join(f"{1e3 * f:+g}" for f in FORCES_N)
        + " mN | lateral cm/s at Fy (same) | turn deg/s at Fy (same) |"
    )
    print("|---|---|---|---|---|")
    for level, r in results.items():
        print(
            f"| {level} | "
            + " / ".join(f"{t:.2f}" for _, t in r["turn"])
            + " | "
            + " / ".join(f"{100 * v:.3f}" for _, v in r["along"])
            + " | "
            + " / ".join(f"{100 * v:.3f}" for _, v in r["across"])
            + " | "
            + " / ".join(f"{v:.2f}" for _, v in r["yaw"])
            + " |",
            flush=True,
        )
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.6))
    for c, (level, r) in enumerate(results.items()):
        style = {"color": f"C{c}", "marker": "o", "label": level}
        axes[0].plot([100 * x for x, _ in r["turn"]], [t for _, t in r["turn"]], **style)
        axes[1].plot([1e3 * f for f, _ in r["along"]], [100 * v for _, v in r["along"]], **style)
        axes[2].plot([1e3 * f for f, _ in r["across"]], [100 * v for _, v in r["across"]], **style)
        axes[3].plot([1e3 * f for f, _ in r["yaw"]], [v for _, v in r["yaw"]], **style)
    axes[0].set(xlabel="duty imbalance (left - right) / duty, %", ylabel="turn rate, deg/s")
    axes[1].set(xlabel="force along the heading, mN", ylabel="forward speed, cm/s")
    axes[2].set(xlabel="force across the heading (to the left), mN", ylabel="lateral speed, cm/s")
    axes[3].set(xlabel="force across the heading (to the left), mN", ylabel="turn rate, deg/s")
    title = "One module, both motors at the calibrated duty, noise off (bench/level_response.py)"
    save_figure(fig, axes, title, args.out)


if __name__ == "__main__":
    main()

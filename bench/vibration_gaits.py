"""The vibration level's two straight gaits, and its imbalance response in each.

A noise-free module with both motors at one duty starts in a fast, symmetric gait
(the one the calibration measures: settle 1 s, window 4 s); a slow yaw/lateral
oscillation then grows out of it and, after 5-15 s, the module settles into a
second, slower gait (the rotors stay anti-phase locked throughout). This script
prints (1) forward speed, turn rate and rotor phase difference in 1 s windows
after spin-up, for a few seeds and duties, and (2) the turn rate and forward
speed against a left/right duty imbalance, measured in the fast gait (settle 1 s,
window 4 s) and in the slow one (settle 20 s, window 10 s). It draws both into
one figure (docs/img/vibration_gaits.png). ``--drag`` prints instead the drive
measurements of the fit (models/drive_fit.py: free speed, pivots, drags) in each gait.

    python3 bench/vibration_gaits.py [--seeds 4] [--duration 30] [--duties 158 205]
    python3 bench/vibration_gaits.py --drag [--timestep 2.5e-5]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import mujoco  # noqa: E402
from bench_figure import save_figure  # noqa: E402

from kilotwin.models.calibration import ModuleSetup, SingleModule, measure_motion  # noqa: E402
from kilotwin.models.drive_fit import measure_drive  # noqa: E402
from kilotwin.models.noise import NoiseParams  # noqa: E402

IMBALANCES = (-0.04, -0.02, -0.01, -0.005, 0.0, 0.005, 0.01, 0.02, 0.04)
REGIMES = {
    "fast gait (settle 1 s, window 4 s)": (1.0, 4.0),
    "slow gait (settle 20 s, window 10 s)": (20.0, 10.0),
}


def time_resolved(
    duty: float, seed: int, duration_s: float
) -> list[tuple[float, float, float, float]]:
    """(t_s, forward cm/s, turn deg/s, rotor phase difference deg) in 1 s windows."""
    module = SingleModule(ModuleSetup("vibration"), NoiseParams.off(), seed)
    model = module.model
    hinges = [
        model.jnt_qposadr[j]
        for j in range(model.njnt)
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
    ]
    rows = []
    module.run((duty, duty), 0.0)  # nothing yet: spin-up happens in the first window
    first = True
    while module.t_s < duration_s - 1e-9:
        p0, h0 = module.pose()
        module.run((duty, duty), 1.0, spinup=first)
        first = False
        p1, h1 = module.pose()
        dx, dy = p1 - p0
        forward = dx * math.cos(h0) + dy * math.sin(h0)
        phase = (module.data.qpos[hinges[0]] - module.data.qpos[hinges[1]]) % (2 * math.pi)
        rows.append(
            (
                module.t_s,
                100 * forward,
                math.degrees(math.remainder(h1 - h0, 2 * math.pi)),
                math.degrees(phase),
            )
        )
    return rows


def imbalance_curve(
    duty: float, settle_s: float, window_s: float
) -> list[tuple[float, float, float]]:
    """(imbalance, turn deg/s, forward cm/s); left = d (1 + x/2), right = d (1 - x/2)."""
    setup = ModuleSetup("vibration")
    out = []
    for x in IMBALANCES:
        m = measure_motion(
            setup, (duty * (1 + x / 2), duty * (1 - x / 2)), settle_s=settle_s, window_s=window_s
        )
        out.append((x, m.turn_rate_deg_s, 100 * m.forward_speed_m_s))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--duties", type=float, nargs="+", default=[158.0, 205.0])
    parser.add_argument("--out", type=Path, default=Path("docs/img/vibration_gaits.png"))
    parser.add_argument("--drag", action="store_true", help="drive measurements per gait")
    parser.add_argument("--timestep", type=float, help="physics step, s (--drag; default: 5e-5)")
    args = parser.parse_args()
    if args.drag:
        for name, (settle, window) in REGIMES.items():
            setup = ModuleSetup("vibration", timestep_s=args.timestep)
            m = measure_drive(setup, settle_s=settle, window_s=window)
            print(
                f"{name}: forward {100 * m['forward_speed_m_s']:.3f} cm/s, drag forward "
                f"{m['drag_forward_n_s_per_m']:.3f} lateral {m['drag_lateral_n_s_per_m']:.3f} "
                f"N s/m, yaw {m['drag_yaw_n_m_s_per_rad']:.2e} N m s/rad, pivot "
                f"{math.degrees(m['pivot_rate_rad_s']):.2f} deg/s",
                flush=True,
            )
        return
    fig, axes = plt.subplots(1, 3, figsize=(15, 3.8))
    for c, duty in enumerate(args.duties):
        for seed in range(args.seeds):
            rows = time_resolved(duty, seed, args.duration)
            print(
                f"duty {duty:g} seed {seed}: forward cm/s / turn deg/s / phase deg per 1 s window"
            )
            print("  " + "  ".join(f"{f:.2f}/{t:+.1f}/{p:.0f}" for _, f, t, p in rows), flush=True)
            axes[0].plot(
                [r[0] for r in rows],
                [r[1] for r in rows],
                color=f"C{c}",
                alpha=0.7,
                label=f"duty {duty:g}" if seed == 0 else None,
            )
    axes[0].set(xlabel="time after spin-up, s", ylabel="forward speed (1 s windows), cm/s")
    duty = args.duties[0]
    print(f"\n| regime (duty {duty:g}) | " + " / ".join(f"{x:+.1%}" for x in IMBALANCES) + " |")
    print("|---|---|")
    for c, (name, (settle, window)) in enumerate(REGIMES.items()):
        curve = imbalance_curve(duty, settle, window)
        print(f"| {name}: turn deg/s | " + " / ".join(f"{t:.2f}" for _, t, _ in curve) + " |")
        print(
            f"| {name}: forward cm/s | " + " / ".join(f"{v:.3f}" for _, _, v in curve) + " |",
            flush=True,
        )
        axes[1].plot(
            [100 * x for x, _, _ in curve],
            [t for _, t, _ in curve],
            "o-",
            color=f"C{c}",
            label=name,
        )
        axes[2].plot([100 * x for x, _, _ in curve], [v for _, _, v in curve], "o-", color=f"C{c}")
    axes[1].set(
        xlabel=f"duty imbalance (left - right) / duty, % (duty {duty:g})", ylabel="turn rate, deg/s"
    )
    axes[2].set(xlabel=f"duty imbalance, % (duty {duty:g})", ylabel="forward speed, cm/s")
    axes[1].legend(fontsize=8)
    save_figure(
        fig, axes, "vibration level, one module, noise off (bench/vibration_gaits.py)", args.out
    )


if __name__ == "__main__":
    main()

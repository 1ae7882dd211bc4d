"""Success rate of the 1 x 1 straight protocol (spec 3.1) over a grid of noise values.

The one single-module data point of the source: 2 of 10 trials reached the line
in 400 s. This prints the rate over N seeds for each (motor_gain_std,
actuation_noise_std) pair, to choose NoiseParams defaults (docs/models.md).

    python3 bench/noise_sweep.py --trials 100 --gain 0.02 0.03 --cycle 0.03 0.05
"""

from __future__ import annotations

import argparse
import itertools
import time

from kilotwin.models.calibration import ModuleSetup, straight_success_rate
from kilotwin.models.noise import NoiseParams


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=100)
    parser.add_argument("--gain", type=float, nargs="+", default=[0.02, 0.03])
    parser.add_argument("--cycle", type=float, nargs="+", default=[0.03, 0.05])
    parser.add_argument("--fidelity", default="planar")
    args = parser.parse_args()
    setup = ModuleSetup(args.fidelity)
    print(f"{'motor_gain_std':>14} {'actuation_noise_std':>19} {'success':>8} {'wall s':>7}")
    for gain, cycle in itertools.product(args.gain, args.cycle):
        noise = NoiseParams(motor_gain_std=gain, actuation_noise_std=cycle)
        t0 = time.perf_counter()
        rate = straight_success_rate(setup, noise, args.trials)
        print(f"{gain:14.3f} {cycle:19.3f} {rate:8.2f} {time.perf_counter() - t0:7.0f}", flush=True)


if __name__ == "__main__":
    main()

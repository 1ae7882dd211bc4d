"""The golden trajectory: a short 2 x 2 planar open-loop trial with noise.

Regenerate (only after an intended change of physics or runtime, and say so in
the commit) with ``python3 tests/twin/golden.py``.
"""

from pathlib import Path

import numpy as np

from kilotwin.twin.run import run
from kilotwin.twin.scenario import builtin

GOLDEN_PATH = Path(__file__).parent / "data" / "golden_2x2_planar.npz"


def golden_scenario():
    return builtin("straight", 2, 2).replace(controller="open-loop", duration_s=20.0, seed=11)


def golden_trajectory() -> dict[str, np.ndarray]:
    return run(golden_scenario()).trajectory


if __name__ == "__main__":
    GOLDEN_PATH.parent.mkdir(exist_ok=True)
    np.savez(GOLDEN_PATH, **golden_trajectory())
    print(f"wrote {GOLDEN_PATH}")

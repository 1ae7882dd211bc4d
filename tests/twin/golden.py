"""The golden trajectories: short planar trials whose outputs must not change silently.

- ``golden_2x2_planar.npz``: 2 x 2, open-loop, with motor noise (physics, drive, noise).
- ``golden_3x3_rule.npz``: 3 x 3, rule controller (firmware runtime, IR channel, ARK,
  Algorithms 1 and 2), with the channel's counters.

Regenerate (only after an intended change of physics, runtime, channel or controller,
and say so in the commit) with ``python3 tests/twin/golden.py``.
"""

from pathlib import Path

import numpy as np

from kilotwin.twin.run import run
from kilotwin.twin.scenario import builtin

DATA = Path(__file__).parent / "data"
GOLDEN_PATH = DATA / "golden_2x2_planar.npz"
GOLDEN_RULE_PATH = DATA / "golden_3x3_rule.npz"
CHANNEL_COUNTERS = ("offered", "backoffs", "sent", "reached", "collided", "lost", "delivered")


def golden_scenario():
    return builtin("straight", 2, 2).replace(controller="open-loop", duration_s=20.0, seed=11)


def golden_rule_scenario():
    return builtin("straight", 3, 3).replace(controller="rule", duration_s=20.0, seed=13)


def golden_trajectory() -> dict[str, np.ndarray]:
    return run(golden_scenario()).trajectory


def golden_rule_outputs() -> dict[str, np.ndarray]:
    """The rule trial's trajectory plus its channel counters (as int arrays)."""
    result = run(golden_rule_scenario())
    channel = result.summary["channel"]
    counters = {f"channel_{k}": np.array(channel[k]) for k in CHANNEL_COUNTERS}
    return {**result.trajectory, **counters}


if __name__ == "__main__":
    DATA.mkdir(exist_ok=True)
    np.savez(GOLDEN_PATH, **golden_trajectory())
    np.savez(GOLDEN_RULE_PATH, **golden_rule_outputs())
    print(f"wrote {GOLDEN_PATH} and {GOLDEN_RULE_PATH}")

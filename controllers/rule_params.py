"""Thresholds and timing of the rule controller (spec 2.3, 2.4), in the source's units.

Fields are in cm and degrees, as the source states them; :attr:`RuleParams.si`
is the one place where they become metres and radians.

Deformation-mode distance references (thesis 3.2.3 gives no numbers; derived here).
The target shape is :mod:`controllers.target_shape`'s: rhombi with every spring at rest
and every module facing the motion axis, angles 90 - alpha on the axis (white) and
90 + alpha across it (blue); at alpha = 50 its side is 6.22 cm (7.1 cm in the lattice),
the across-axis diagonal a blue module measures 4.26 cm and the along-axis one 11.70 cm.

- Link references ("the minimum ... side distances are lowered", Italian summary of
  chapter 2): every 7 cm link threshold is scaled by side(alpha) / side(0), 7 cm -> 6.14
  cm at alpha = 50 (:func:`deformed_link_cm`; applied in ``rule_model.mode_thresholds``,
  so a file's lattice thresholds scale the same way). In the lattice the thresholds sit
  just under the rest link (7 vs 7.1 cm); in deformed mode they sit just under 6.22 cm.
- Diagonal band ("the minimum diagonal distance is lowered"; "the blue module would move
  to minimize the respective diagonal"): the lattice band [10, 11] cm is the blue-angle
  band [78.5, 90.5] deg; shifting that angular slack by alpha and mapping it back onto
  the deformed side gives [4.21, 5.41] cm (:func:`equivalent_diagonal_band_cm`), rounded
  to [4.2, 5.4]. The target's 4.26 cm lies inside, 0.06 cm above the low edge, as the
  lattice's 10.04 cm lies 0.04 cm above 10. The low edge stays above the 4 cm holder
  diameter (closer centres collide); :meth:`RuleParams.problems` rejects one below it.
- The white side band (1 cm) stays: it compares two distances whose target difference
  is 0 in either shape.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

from kilotwin.controllers.keyword_params import read_flat_file
from kilotwin.controllers.target_shape import deformed_cell, link_scale, rhombus_side
from kilotwin.models import checks
from kilotwin.models import portable_math as pm

# Spec 1.1: ring holder outer diameter; module centres closer than this collide.
HOLDER_DIAMETER_CM = 4.0
IR_RANGE_CM = 15.0  # spec 1.1: the IR signal reaches about 15 cm on average


def si_fields(values: Mapping[str, Any]) -> dict[str, Any]:
    """``*_cm`` -> ``*_m`` and ``*_deg`` -> ``*_rad`` of ``values`` (the only cm/deg -> SI
    conversion; numbers or CasADi symbols); other fields are left out."""
    out = {}
    for name, v in values.items():
        if name.endswith("_cm"):
            out[name[:-3] + "_m"] = v * 0.01
        elif name.endswith("_deg"):
            out[name[:-4] + "_rad"] = v * (math.pi / 180.0)  # as math.radians
    return out


@dataclass(frozen=True)
class RuleThresholds:
    """The rule thresholds in SI (metres, radians, seconds), as the rule model uses them."""

    white_side_band_m: float
    angle_low_rad: float
    angle_high_rad: float
    white_front_link_m: float
    white_rear_link_m: float
    blue_diagonal_low_m: float
    blue_diagonal_high_m: float
    blue_front_link_m: float
    alpha_rad: float
    deform_diagonal_low_m: float
    deform_diagonal_high_m: float
    action_period_s: float
    reset_period_ticks: int


@dataclass(frozen=True)
class RuleParams:
    """Every threshold of the rule controller, in cm and degrees as in the source."""

    # Spec 2.3, white modules (P1, P5, P9).
    white_side_band_cm: float = 1.0  # |d_i,1 - d_i,2| above this: corrective turn
    angle_low_deg: float = 85.0  # lattice band around 90 deg
    angle_high_deg: float = 95.0
    white_front_link_cm: float = 7.0  # P1 stops if a1 < low and both links longer
    white_rear_link_cm: float = 7.0  # P9 stops if a9 > high and both links shorter
    # Spec 2.3, blue modules (P2, P3, P4, P6, P7, P8).
    blue_diagonal_low_cm: float = 10.0  # d_i,1 below: turn away from the centre
    blue_diagonal_high_cm: float = 11.0  # d_i,1 above: turn towards the centre
    blue_front_link_cm: float = 7.0  # stop if a front link is shorter
    # Spec 2.4, deformation mode (the diagonal band derived from the target shape, see
    # the module docstring; the link thresholds above are scaled in deformed mode).
    alpha_deg: float = 50.0
    deform_diagonal_low_cm: float = 4.2
    deform_diagonal_high_cm: float = 5.4
    # Timing (spec 2.2, 2.3).
    action_period_s: float = 0.5  # one corrective-turn or move/stop slot
    reset_period_ticks: int = 64  # A is cleared this often (2 s at ~32 ticks/s)

    @cached_property
    def si(self) -> RuleThresholds:
        """The thresholds converted to metres and radians (spec units in, SI out)."""
        values = self.as_dict()
        return RuleThresholds(
            **si_fields(values),
            action_period_s=values["action_period_s"],
            reset_period_ticks=values["reset_period_ticks"],
        )

    def problems(self) -> list[str]:
        """Every invalid field, named (empty when the set is valid)."""
        values = self.as_dict()
        floats = {k: v for k, v in values.items() if k not in ("alpha_deg", "reset_period_ticks")}
        problems = checks.positive(floats) + checks.non_negative({"alpha_deg": self.alpha_deg})
        ticks = self.reset_period_ticks
        if not isinstance(ticks, int) or isinstance(ticks, bool) or ticks < 1:
            problems.append(f"reset_period_ticks: expected an integer >= 1, got {ticks!r}")
        if problems:
            return problems
        for low, high in (
            ("angle_low_deg", "angle_high_deg"),
            ("blue_diagonal_low_cm", "blue_diagonal_high_cm"),
            ("deform_diagonal_low_cm", "deform_diagonal_high_cm"),
        ):
            if values[low] >= values[high]:
                problems.append(f"{low}: must be < {high} ({values[low]} >= {values[high]})")
        if not self.angle_low_deg <= 90.0 <= self.angle_high_deg:
            problems.append(
                f"angle_low_deg, angle_high_deg: the band [{self.angle_low_deg}, "
                f"{self.angle_high_deg}] deg must contain the 90 deg lattice reference"
            )
        if self.alpha_deg >= 90.0:
            problems.append(f"alpha_deg: must be < 90, got {self.alpha_deg}")
        else:
            white_low = self.angle_low_deg - self.alpha_deg
            blue_high = self.angle_high_deg + self.alpha_deg
            if white_low <= 0 or blue_high >= 180:
                problems.append(
                    f"alpha_deg: the deformed bands start at {white_low} deg (white) and end "
                    f"at {blue_high} deg (blue); both must stay inside (0, 180)"
                )
        for name in ("blue_diagonal_low_cm", "deform_diagonal_low_cm"):
            if values[name] < HOLDER_DIAMETER_CM:
                problems.append(
                    f"{name}: must be >= {HOLDER_DIAMETER_CM} cm (holder diameter: modules "
                    f"closer than that collide), got {values[name]}"
                )
        return problems

    def validate(self) -> RuleParams:
        """Self, or a ParameterError listing every problem."""
        checks.raise_if(self.problems(), "RuleParams")
        return self

    def as_dict(self) -> dict[str, Any]:
        """Field name -> value, in declaration order."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any], context: str = "RuleParams") -> RuleParams:
        """Validated params from a mapping; unknown keys and bad values all reported at once."""
        known = [f.name for f in dataclasses.fields(cls)]
        problems = [
            f"{key}: unknown parameter{checks.suggest(key, known)}"
            for key in values
            if key not in known
        ]
        params = cls(**{k: v for k, v in values.items() if k in known})
        checks.raise_if(problems + params.problems(), context)
        return params

    def replace(self, **overrides: Any) -> RuleParams:
        """A validated copy with some fields changed (unknown names reported with a suggestion)."""
        return RuleParams.from_dict({**self.as_dict(), **overrides})

    @classmethod
    def from_file(cls, path: str | Path) -> RuleParams:
        """Validated params from a flat TOML or JSON file of field = value; omitted ones default."""
        return cls.from_dict(cls.values_from_file(path), context=f"RuleParams in {path}")

    @classmethod
    def values_from_file(cls, path: str | Path) -> dict[str, Any]:
        """The fields a flat TOML or JSON file sets (checked: unknown keys, bad values)."""
        values = read_flat_file(path, "RuleParams")
        cls.from_dict(values, context=f"RuleParams in {path}")  # every problem named
        return values

    def to_file(self, path: str | Path) -> Path:
        """Write every field to a flat TOML (.toml) or JSON (.json) file; returns the path."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix == ".toml":
            lines = ["# kilotwin rule controller parameters (cm, deg, s, ticks)"]
            lines += [f"{k} = {_toml_value(v)}" for k, v in self.as_dict().items()]
            path.write_text("\n".join(lines) + "\n")
        elif suffix == ".json":
            path.write_text(json.dumps(self.as_dict(), indent=2) + "\n")
        else:
            raise checks.ParameterError(
                [f"{path}: unknown file type {suffix!r}; use .toml or .json"], "RuleParams"
            )
        return path


def _toml_value(v: object) -> str:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"cannot write {v!r} as a TOML number")
    return repr(v)


def rhombus_cell_cm(alpha_deg: float) -> tuple[float, float]:
    """(across-axis, along-axis) cell diagonals of the deformed target shape, cm
    (:func:`target_shape.deformed_cell`; alpha = 0 gives the square cell, both 10.04 cm)."""
    cell = deformed_cell(alpha_deg)
    return cell.across_cm, cell.along_cm


def deformed_link_cm(link_cm: float, alpha_deg: float) -> float:
    """A lattice link threshold as it applies in deformed mode (scaled with the side)."""
    return link_cm * link_scale(math.radians(alpha_deg))


def equivalent_diagonal_band_cm(
    low_cm: float, high_cm: float, alpha_deg: float
) -> tuple[float, float]:
    """The deformed-mode diagonal band with the same angular slack as the lattice band.

    Each lattice threshold d maps to the blue angle theta = 2 acos(d / 2 s0) on the lattice
    side s0; adding alpha to that angle and mapping back on the deformed side s gives the
    deformed threshold 2 s cos(theta / 2).
    """
    s0 = rhombus_side(0.0)
    s = rhombus_side(math.radians(alpha_deg))
    a = math.radians(alpha_deg)

    def shifted(d: float) -> float:
        theta = 2.0 * pm.acos(d / (2.0 * s0))
        return 2.0 * s * pm.cos((theta + a) / 2.0)

    return shifted(low_cm), shifted(high_cm)

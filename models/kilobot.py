"""Parameters of one Kilobot module with its ring holder, and its MJCF body.

The hand-written part ``xml/kilobot.xml`` gives structure and default classes;
every number is set here from :class:`KilobotParams`, the one parameter set
shared by all fidelity levels, the lattice builder and the CasADi analysis.
Sources of every default are in docs/models.md.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from kilotwin.models import checks
from kilotwin.models import portable_math as pm

if TYPE_CHECKING:  # the parameters load without MuJoCo; only module_spec needs it
    import mujoco

XML_PATH = Path(__file__).parent / "xml" / "kilobot.xml"
ANCHOR_ANGLES_DEG = (45.0, 135.0, 225.0, 315.0)
TICK_PERIOD_S = 0.0328  # kilolib timer-0 interrupt period, the firmware tick (spec 1.4)
ANCHOR_SITE_NAMES = tuple(f"anchor_{int(a):03d}" for a in ANCHOR_ANGLES_DEG)
LEG_TIP_NAMES = ("leg_front", "leg_rear_left", "leg_rear_right")
# Module-module contact geoms (collision bit 2: other modules' bumpers only, never the floor).
BUMPER_NAMES = ("body_bumper", "ring_bumper")
BUMPER_BIT = 2
# Module-module contact time constant, in timesteps of the level: the stiffest contact the
# step resolves (PITFALLS: solref >= 2 timesteps); a printed ring is stiffer than any level.
BUMPER_SOLREF_TIMESTEPS = 2.0
BUMPER_DAMPING_RATIO = 1.0  # critically damped: rings do not bounce apart (ASSUMPTION)


@dataclass(frozen=True)
class SpringParams:
    """One lattice link: a helical strip spring between two holders (spec 1.2). Its field
    names are the scenario's ``[lattice]`` keys and the FMU's parameters (one name each)."""

    stiffness_n_per_m: float = 0.6  # spec 1.2, unit read as N/m
    damping_n_s_per_m: float = 0.01  # authors' softrobot simulation
    rest_length_m: float = 0.031  # spec 1.2

    def problems(self) -> list[str]:
        """Every invalid field, named (empty when the set is valid)."""
        problems = checks.non_negative(
            {
                "stiffness_n_per_m": self.stiffness_n_per_m,
                "damping_n_s_per_m": self.damping_n_s_per_m,
            }
        )
        return problems + checks.positive({"rest_length_m": self.rest_length_m})


@dataclass(frozen=True)
class KilobotParams:
    """Geometry, masses, springs, floor and module-module friction of one module (SI)."""

    body_radius_m: float = 0.0165  # spec 1.1: diameter 3.3 cm
    body_height_m: float = 0.0127  # ARGoS kilobot_measures.h
    leg_height_m: float = 0.0217  # ARGoS pin height; body + legs = 3.44 cm (spec: 3.4 cm)
    leg_radius_m: float = 0.0007  # ARGoS pin radius
    rear_leg_spacing_m: float = 0.025  # ARGoS inter-pin distance
    front_leg_offset_m: float = 0.025  # ARGoS front pin distance (from the rear axle)
    rear_axle_offset_m: float = 0.0092  # ARGoS eccentricity: body centre ahead of rear axle
    module_mass_kg: float = 0.0172  # spec 1.1
    holder_mass_kg: float = 0.0014  # spec 1.1
    holder_radius_m: float = 0.020  # spec 1.1: outer diameter 4 cm
    holder_thickness_m: float = 0.002  # ASSUMPTION: thesis 3.1 gives diameter and mass only
    anchor_radius_m: float = 0.020  # spec 1.2: anchor holes on the holder rim
    spring: SpringParams = SpringParams()  # each lattice link (a scenario's [lattice] keys)
    floor_friction: float = 0.21  # steel pin on acrylic; fitted in 0.2-0.3 (docs/vibration.md)
    # Ring on ring (printed plastic): PLA on PLA static friction 0.12-0.38 (Santana, Alves,
    # Sabino Netto 2020, doi:10.1177/1464420720978997); the midpoint. ASSUMPTION: PLA rings.
    module_friction: float = 0.25

    @property
    def rest_spacing_m(self) -> float:
        """Centre-to-centre distance of two linked modules with the spring at rest."""
        return self.spring.rest_length_m + 2.0 * self.anchor_radius_m

    @property
    def total_mass_kg(self) -> float:
        return self.module_mass_kg + self.holder_mass_kg

    @property
    def holder_z_m(self) -> float:
        return self.leg_height_m + self.body_height_m

    @property
    def contact_distance_m(self) -> float:
        """Centre distance at which two upright modules touch: ring on ring."""
        return 2.0 * max(self.holder_radius_m, self.body_radius_m)

    def leg_positions_m(self) -> dict[str, tuple[float, float]]:
        """Leg tip (x, y) in the module frame (x forward, y left)."""
        x_rear = -self.rear_axle_offset_m
        half = 0.5 * self.rear_leg_spacing_m
        return {
            "leg_front": (x_rear + self.front_leg_offset_m, 0.0),
            "leg_rear_left": (x_rear, half),
            "leg_rear_right": (x_rear, -half),
        }

    def anchor_positions_m(self) -> dict[str, tuple[float, float]]:
        """Spring anchor (x, y) in the module frame, keyed by site name."""
        return {
            name: (
                self.anchor_radius_m * pm.cos(math.radians(a)),
                self.anchor_radius_m * pm.sin(math.radians(a)),
            )
            for name, a in zip(ANCHOR_SITE_NAMES, ANCHOR_ANGLES_DEG, strict=True)
        }

    def problems(self) -> list[str]:
        """Every invalid field, named (empty when the set is valid)."""
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        spring = fields.pop("spring")
        non_neg = {"floor_friction", "module_friction"}
        problems = checks.positive({k: v for k, v in fields.items() if k not in non_neg})
        problems += checks.non_negative({k: fields[k] for k in non_neg})
        problems += [f"spring.{p}" for p in spring.problems()]
        if not problems:
            for name, (x, y) in self.leg_positions_m().items():
                if pm.hypot(x, y) > self.body_radius_m:
                    problems.append(f"{name}: leg at {pm.hypot(x, y):.4f} m lies outside the body")
            if self.anchor_radius_m > self.holder_radius_m:
                problems.append("anchor_radius_m: must not exceed holder_radius_m")
        return problems

    def validate(self) -> KilobotParams:
        checks.raise_if(self.problems(), "KilobotParams")
        return self


def module_spec(params: KilobotParams) -> mujoco.MjSpec:
    """The MjSpec of one module, without joints, with every number set from ``params``."""
    import mujoco

    params.validate()
    spec = mujoco.MjSpec.from_file(str(XML_PATH))
    body = spec.body("kilobot")
    shell_z = params.leg_height_m + 0.5 * params.body_height_m
    shell = spec.geom("shell")
    shell.size[:2] = [params.body_radius_m, 0.5 * params.body_height_m]
    shell.pos = [0.0, 0.0, shell_z]
    shell.mass = params.module_mass_kg
    holder = spec.geom("holder")
    holder.size[:2] = [params.holder_radius_m, 0.5 * params.holder_thickness_m]
    holder.pos = [0.0, 0.0, params.holder_z_m]
    holder.mass = params.holder_mass_kg
    body_bumper = spec.geom("body_bumper")
    body_bumper.size[:2] = [params.body_radius_m, 0.5 * params.body_height_m]
    body_bumper.pos = [0.0, 0.0, shell_z]
    ring_bumper = spec.geom("ring_bumper")
    ring_bumper.size[0] = params.holder_radius_m
    ring_bumper.pos = [0.0, 0.0, params.holder_z_m]
    for bumper in (body_bumper, ring_bumper):
        bumper.friction[0] = params.module_friction
        bumper.contype = bumper.conaffinity = BUMPER_BIT
    spec.geom("led").pos = [0.5 * params.body_radius_m, 0.0, params.holder_z_m - 0.001]
    for name, (x, y) in params.leg_positions_m().items():
        tip = spec.geom(name)
        tip.size[0] = params.leg_radius_m
        tip.pos = [x, y, params.leg_radius_m]
        tip.friction[0] = params.floor_friction
        visual = spec.geom(name + "_visual")
        visual.size[0] = params.leg_radius_m
        visual.fromto = [x, y, params.leg_radius_m, x, y, params.leg_height_m]
    for name, (x, y) in params.anchor_positions_m().items():
        spec.site(name).pos = [x, y, params.holder_z_m]
    spec.site("centre").pos = [0.0, 0.0, params.holder_z_m]
    spec.site("drive").pos = [0.0, 0.0, params.leg_radius_m]
    assert body is not None
    return spec

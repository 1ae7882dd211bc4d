"""RuleParams: defaults, SI conversion, file round trips, problems named, deformation bands."""

import json
import math

import pytest

from kilotwin.controllers.rule_params import (
    HOLDER_DIAMETER_CM,
    RuleParams,
    deformed_link_cm,
    equivalent_diagonal_band_cm,
    rhombus_cell_cm,
)
from kilotwin.controllers.target_shape import (
    ANCHOR_RADIUS_CM,
    SPRING_REST_CM,
    deformed_cell,
    rhombus_side,
)
from kilotwin.models.checks import ParameterError
from kilotwin.models.kilobot import KilobotParams

CHANGED = {
    "white_side_band_cm": 1.5,
    "angle_low_deg": 80.0,
    "angle_high_deg": 97.5,
    "alpha_deg": 45.0,
    "deform_diagonal_low_cm": 5.0,
    "reset_period_ticks": 96,
    "action_period_s": 0.25,
}


def test_defaults_are_the_spec_values_and_valid():
    p = RuleParams()
    assert p.problems() == []
    assert (p.white_side_band_cm, p.angle_low_deg, p.angle_high_deg) == (1.0, 85.0, 95.0)
    assert (p.blue_diagonal_low_cm, p.blue_diagonal_high_cm, p.blue_front_link_cm) == (10, 11, 7)
    assert (p.white_front_link_cm, p.white_rear_link_cm) == (7.0, 7.0)
    assert (p.alpha_deg, p.action_period_s, p.reset_period_ticks) == (50.0, 0.5, 64)


def test_si_conversion():
    si = RuleParams().si
    assert si.white_side_band_m == pytest.approx(0.01)
    assert si.blue_diagonal_high_m == pytest.approx(0.11)
    assert si.angle_low_rad == pytest.approx(math.radians(85))
    assert si.alpha_rad == pytest.approx(math.radians(50))
    assert si.deform_diagonal_low_m == pytest.approx(0.042)
    assert si.reset_period_ticks == 64


@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_file_round_trip(tmp_path, suffix):
    p = RuleParams().replace(**CHANGED)
    path = p.to_file(tmp_path / f"rule{suffix}")
    back = RuleParams.from_file(path)
    assert back == p
    assert isinstance(back.reset_period_ticks, int)


def test_partial_toml_fills_defaults(tmp_path):
    path = tmp_path / "rule.toml"
    path.write_text("alpha_deg = 40.0\n")
    assert RuleParams.from_file(path) == RuleParams(alpha_deg=40.0)


def test_unknown_keys_named_with_suggestion(tmp_path):
    path = tmp_path / "rule.json"
    path.write_text(json.dumps({"angle_lo_deg": 80, "alpha_deg": 40, "zzz": 1}))
    with pytest.raises(ParameterError) as err:
        RuleParams.from_file(path)
    problems = err.value.problems
    assert len(problems) == 2
    assert "angle_lo_deg" in problems[0] and "did you mean 'angle_low_deg'" in problems[0]
    assert problems[1].startswith("zzz: unknown parameter") and "did you mean" not in problems[1]


def test_bad_values_each_named():
    bad = RuleParams(
        white_side_band_cm=-1.0,
        angle_high_deg=float("nan"),
        blue_front_link_cm="7",
        reset_period_ticks=0,
    )
    named = sorted(p.split(":")[0] for p in bad.problems())
    assert named == [
        "angle_high_deg",
        "blue_front_link_cm",
        "reset_period_ticks",
        "white_side_band_cm",
    ]
    with pytest.raises(ParameterError, match="white_side_band_cm"):
        bad.validate()


@pytest.mark.parametrize(
    "changes,field",
    [
        ({"blue_diagonal_low_cm": 11.5}, "blue_diagonal_low_cm"),
        ({"deform_diagonal_low_cm": 3.5}, "deform_diagonal_low_cm"),
        ({"deform_diagonal_high_cm": 4.1}, "deform_diagonal_low_cm"),
        ({"alpha_deg": 90.0}, "alpha_deg"),
        ({"alpha_deg": 86.0}, "alpha_deg"),
        ({"angle_low_deg": 91.0}, "angle_low_deg, angle_high_deg"),
        ({"angle_low_deg": 96.0}, "angle_low_deg"),
        ({"reset_period_ticks": 64.0}, "reset_period_ticks"),
        ({"reset_period_ticks": True}, "reset_period_ticks"),
    ],
)
def test_inconsistent_values_named(changes, field):
    problems = RuleParams(**changes).problems()
    assert field in [p.split(":")[0] for p in problems], problems


def test_replace_reports_unknown_override():
    with pytest.raises(ParameterError, match="did you mean 'alpha_deg'"):
        RuleParams().replace(alpah_deg=40)


def test_unknown_file_type(tmp_path):
    with pytest.raises(ParameterError, match="unknown file type"):
        RuleParams().to_file(tmp_path / "rule.yaml")


def test_deformation_defaults_follow_the_target_shape():
    """The deformed band is the lattice band's angular slack shifted by alpha, on the
    target shape's side (controllers.target_shape)."""
    p = RuleParams()
    low, high = equivalent_diagonal_band_cm(
        p.blue_diagonal_low_cm, p.blue_diagonal_high_cm, p.alpha_deg
    )
    assert (round(low, 1), round(high, 1)) == (p.deform_diagonal_low_cm, p.deform_diagonal_high_cm)
    across, along = rhombus_cell_cm(p.alpha_deg)
    assert across == pytest.approx(4.257, abs=1e-3) and along == pytest.approx(11.697, abs=1e-3)
    assert p.deform_diagonal_low_cm < across < p.deform_diagonal_high_cm  # shape is in band
    assert across > p.deform_diagonal_low_cm >= HOLDER_DIAMETER_CM  # no collision
    assert along < 15.0  # the long diagonal stays inside the IR range
    assert deformed_link_cm(p.blue_front_link_cm, p.alpha_deg) == pytest.approx(6.136, abs=1e-3)
    assert deformed_link_cm(7.1, p.alpha_deg) == pytest.approx(deformed_cell(50.0).side_cm)


def test_target_shape_is_the_spring_rest_rhombus():
    """Side from the anchor geometry: every spring at rest with modules facing the axis."""
    k = KilobotParams()
    assert (ANCHOR_RADIUS_CM, SPRING_REST_CM) == (
        k.anchor_radius_m * 100,
        k.spring.rest_length_m * 100,
    )
    assert rhombus_side(0.0) == pytest.approx(k.rest_spacing_m * 100)
    cell = deformed_cell(50.0)
    # anchors 2 a cos 25 along the link, 2 a sin 25 across it, spring 3.1 cm between them
    half = math.radians(25.0)
    lateral, along = 4.0 * math.sin(half), cell.side_cm - 4.0 * math.cos(half)
    assert math.hypot(lateral, along) == pytest.approx(3.1, rel=1e-12)
    assert cell.side_cm == pytest.approx(6.224, abs=1e-3)
    with pytest.raises(ValueError, match="no rest-length rhombus"):
        rhombus_side(math.radians(120.0))


def test_rhombus_cell_at_alpha_zero_is_the_square():
    across, along = rhombus_cell_cm(0.0)
    assert across == pytest.approx(7.1 * math.sqrt(2)) and along == pytest.approx(across)
    assert equivalent_diagonal_band_cm(10.0, 11.0, 0.0) == pytest.approx((10.0, 11.0))

"""The Wilson interval against published values and its limits."""

import pytest

from kilotwin.analysis.stats import t975, wilson_interval


def test_known_values():
    # Brown, Cai & DasGupta (2001) / any reference: 0 of 10 -> [0, 0.2775]; 5 of 10 ->
    # [0.2366, 0.7634]; 10 of 10 -> [0.7225, 1]
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.27753), abs=1e-4)
    assert wilson_interval(5, 10) == pytest.approx((0.23659, 0.76341), abs=1e-4)
    assert wilson_interval(10, 10) == pytest.approx((0.72247, 1.0), abs=1e-4)


def test_bad_counts_are_refused():
    for k, n in ((1, 0), (-1, 3), (4, 3)):
        with pytest.raises(ValueError):
            wilson_interval(k, n)


def test_t975_is_students_quantile():
    stats = pytest.importorskip("scipy.stats")
    for df in (1, 2, 5, 10, 29, 30, 31, 50, 200):
        assert t975(df) == pytest.approx(stats.t.ppf(0.975, df), abs=2e-4)

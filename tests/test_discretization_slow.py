"""The sources' large-n rows of the discretization table (slow: dense eigenvalues)."""

import pytest

from moldosc.analysis import discretization_study


@pytest.mark.slow
def test_large_n_rows(testbed):
    fd = discretization_study(testbed, [300], "fd")
    colloc = discretization_study(testbed, [300], "fd-collocated")
    assert fd.rows[0].stable and not colloc.rows[0].stable
    assert abs(fd.rows[0].normalized_resonance - 1) < 5e-6
    assert abs(fd.rows[0].normalized_damped_natural - 1) < 5e-6
    # The collocated scheme converges from above, more slowly.
    assert 0 < colloc.rows[0].normalized_resonance - 1 < 1e-3


def test_small_n_rows(testbed):
    study = discretization_study(testbed, [16, 32], "fd")
    assert study.unstable_n == []
    e16, e32 = (abs(r.normalized_damped_natural - 1) for r in study.rows)
    assert e16 / e32 == pytest.approx(4.0, rel=0.1)

import pytest

from moldosc.config import load_preset


@pytest.fixture(scope="session")
def testbed():
    """The nucor-testbed preset (SPEC §2.3, γ_m calibrated)."""
    return load_preset("nucor-testbed")


@pytest.fixture(scope="session")
def testbed_case(testbed):
    """The SPEC §1 testbed case, with and without the filter (default duration)."""
    from moldosc.case import run_filter_case

    return run_filter_case(testbed)
